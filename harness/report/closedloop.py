"""Reports of closed-loop evaluations: the round robin (Figs. 4b-c, 5b, S13, S14) and the
simulated human-AI evaluation (Fig. 4a). Terminal table, Markdown, CSV, JSON and one
self-contained HTML page with the figures; every output carries its disclaimer."""

from __future__ import annotations

import csv
import html
import io
import json
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from harness.report.html import _CSS, _img
from harness.stats.closedloop import (
    JointMatrix,
    PolicyScores,
    SelfPlay,
    WelchTest,
    adjacent_tests,
    joint_matrix,
    policy_scores,
    self_play,
    without_self_play,
)

#: Which ranking the paper's figures are (docs/closedloop.md): Figs. 4b and S13 rank the
#: strategies over the games of each *pair* ("each pair of strategies played 1,000 complete
#: games under both role assignments", Supp. Note 7.3.2); self-play is Fig. 5b's own figure.
PAPER_RANKING_NOTE = ("the ranking without self-play is the one the paper's Figs. 4b and S13 "
                      "show (games between different policies); the ranking with self-play "
                      "counts each self-play game once per role")


@dataclass
class ClosedLoopReport:
    """What a closed-loop report shows.

    Attributes:
        title: the heading.
        disclaimer: what the figures come from (synthetic participants, synthetic data).
        settings: key -> value lines (games, seed, conditions, ...).
        ranking: policies by mean self-score.
        tests: Welch's t-tests between adjacent policies.
        joint: the joint-score matrix (tournaments).
        self_play: self-play scores (tournaments).
        baseline: a reference row shown beside the ranking (``Hum.`` of Fig. 4a).
        ranking_pairwise, tests_pairwise: the ranking and its tests over the games between
            different policies only (Figs. 4b, S13); empty when no self-play game was played
            (the main ranking is then already pairwise).
    """

    title: str
    disclaimer: str
    settings: dict[str, Any]
    ranking: list[PolicyScores]
    tests: list[WelchTest]
    joint: JointMatrix | None = None
    self_play: list[SelfPlay] = field(default_factory=list)
    baseline: PolicyScores | None = None
    ranking_pairwise: list[PolicyScores] = field(default_factory=list)
    tests_pairwise: list[WelchTest] = field(default_factory=list)


def synthetic_note(pols) -> str:
    """Which policies come from synthetic data: the synthetic participants (``proxy:``) and
    every policy whose metadata says ``"synthetic": true`` (students, RL agents)."""
    synth = []
    for p in pols:
        meta = getattr(p, "metadata", None)
        if meta is None and getattr(p, "model", None) is not None:
            meta = getattr(p.model, "metadata", None)
        if p.name.startswith("proxy:") or (isinstance(meta, dict) and meta.get("synthetic")):
            synth.append(p.name)
    if not synth:
        return "No policy here declares synthetic training data."
    return ("SYNTHETIC: " + ", ".join(synth) + (" is" if len(synth) == 1 else " are")
            + " built on synthetic data (simulated participants, or trained on them); "
            "the figures describe the simulation, not people.")


def build_report(title: str, disclaimer: str, settings: dict[str, Any], names, ped, veh,
                 ped_score, veh_score, outcome, *, tournament: bool = True,
                 baseline: PolicyScores | None = None) -> ClosedLoopReport:
    """Rank, test and tabulate games given as columns (one row per game)."""
    ranking = policy_scores(names, ped, veh, ped_score, veh_score, outcome)
    rows = list(ranking)
    tests = adjacent_tests(rows, ped, veh, ped_score, veh_score, outcome)
    jm = joint_matrix(names, ped, veh, ped_score, veh_score) if tournament else None
    selfplay = self_play(names, ped, veh, ped_score, veh_score) if tournament else []
    pw_rank, pw_tests = [], []
    if tournament and (np.asarray(ped) == np.asarray(veh)).any():
        cols = without_self_play(ped, veh, ped_score, veh_score, outcome)
        pw_rank = policy_scores(names, *cols)
        pw_tests = adjacent_tests(pw_rank, *cols)
        settings = {**settings, "rankings": PAPER_RANKING_NOTE}
    return ClosedLoopReport(title, disclaimer, settings, ranking, tests, jm, selfplay, baseline,
                            pw_rank, pw_tests)


def _test_marks(tests) -> dict[tuple[str, str], str]:
    """(policy, metric) -> the mark of its test against the next policy of the ranking."""
    return {(t.left, t.metric): t.stars for t in tests}


def _ranking_rows(ranking, tests, baseline) -> list[str]:
    out = ["| # | policy | n | self-score | vs next | total score | vs next | collisions | "
           "timeouts |", "|---|---|---|---|---|---|---|---|---|"]
    marks = {(t.left, t.metric): t.stars for t in tests}
    for i, r in enumerate(ranking, 1):
        out.append(f"| {i} | {r.name} | {r.n} | {r.self_mean:.2f} ± {r.self_sd:.2f} | "
                   f"{marks.get((r.name, 'self'), '')} | {r.total_mean:.2f} ± "
                   f"{r.total_sd:.2f} | {marks.get((r.name, 'total'), '')} | "
                   f"{100 * r.collision_share:.1f}% | {100 * r.timeout_share:.1f}% |")
    if baseline is not None:
        b = baseline
        out.append(f"| – | {b.name} (baseline) | {b.n} | {b.self_mean:.2f} ± {b.self_sd:.2f} | "
                   f"| {b.total_mean:.2f} ± {b.total_sd:.2f} | | "
                   f"{100 * b.collision_share:.1f}% | {100 * b.timeout_share:.1f}% |")
    return out


def to_markdown(rep: ClosedLoopReport, disclaimer: bool = True) -> str:
    """Markdown: settings, ranking with the adjacent tests, joint matrix, self-play.

    Args:
        rep: the report.
        disclaimer: open and close with the disclaimer (:func:`to_html` shows it once
            itself).
    """
    out = [f"# {rep.title}", ""] + ([f"> **{rep.disclaimer}**", ""] if disclaimer else [])
    out += [f"- {k}: {v}" for k, v in rep.settings.items()]
    heading = "## Ranking (mean self-score; Welch's t-test against the next row)"
    if rep.ranking_pairwise:
        out += ["", heading.replace("## Ranking", "## Ranking without self-play (Figs. 4b, "
                                    "S13)"), ""]
        out += _ranking_rows(rep.ranking_pairwise, rep.tests_pairwise, None)
        heading = heading.replace("## Ranking", "## Ranking with self-play (one observation "
                                  "per role)")
    out += ["", heading, ""] + _ranking_rows(rep.ranking, rep.tests, rep.baseline)
    if rep.joint is not None:
        jm = rep.joint
        out += ["", "## Joint scores (pedestrian / vehicle mean; rows: pedestrian policy, "
                "columns: vehicle policy)", "",
                "| ped \\ veh | " + " | ".join(jm.names) + " |",
                "|---|" + "---|" * len(jm.names)]
        for i, a in enumerate(jm.names):
            cells = [("–" if jm.n[i, j] == 0 else
                      f"{jm.ped_mean[i, j]:.1f} / {jm.veh_mean[i, j]:.1f}")
                     for j in range(len(jm.names))]
            out.append(f"| {a} | " + " | ".join(cells) + " |")
    if rep.self_play:
        out += ["", "## Self-play (Fig. 5b; increasing total score)", "",
                "| policy | pedestrian | vehicle | total | n |", "|---|---|---|---|---|"]
        out += [f"| {s.name} | {s.ped_mean:.2f} | {s.veh_mean:.2f} | {s.total_mean:.2f} | "
                f"{s.n} |" for s in rep.self_play]
    if disclaimer:
        out += ["", f"_{rep.disclaimer}_", ""]
    return "\n".join(out)


def to_csv(rep: ClosedLoopReport) -> str:
    """One row per policy of the ranking (and the baseline)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["# " + rep.disclaimer])
    w.writerow(["rank", "policy", "n", "self_mean", "self_sd", "self_vs_next", "total_mean",
                "total_sd", "total_vs_next", "collision_share", "timeout_share",
                "rank_without_self_play", "self_mean_without_self_play",
                "total_mean_without_self_play"])
    marks = _test_marks(rep.tests)
    pairwise = {r.name: (i, r) for i, r in enumerate(rep.ranking_pairwise, 1)}
    rows = [(str(i), r) for i, r in enumerate(rep.ranking, 1)]
    if rep.baseline is not None:
        rows.append(("baseline", rep.baseline))
    for rank, r in rows:
        pw = pairwise.get(r.name) if rank != "baseline" else None
        w.writerow([rank, r.name, r.n, f"{r.self_mean:.6g}", f"{r.self_sd:.6g}",
                    marks.get((r.name, "self"), ""), f"{r.total_mean:.6g}", f"{r.total_sd:.6g}",
                    marks.get((r.name, "total"), ""), f"{r.collision_share:.6g}",
                    f"{r.timeout_share:.6g}", "" if pw is None else pw[0],
                    "" if pw is None else f"{pw[1].self_mean:.6g}",
                    "" if pw is None else f"{pw[1].total_mean:.6g}"])
    return buf.getvalue()


def _nan_none(v: Any) -> Any:
    if isinstance(v, float) and np.isnan(v):
        return None
    if isinstance(v, np.ndarray):
        return [[_nan_none(float(x)) for x in row] for row in v.tolist()] if v.ndim == 2 \
            else [_nan_none(x) for x in v.tolist()]
    return v


def to_json(rep: ClosedLoopReport) -> str:
    """Everything, machine-readable (NaN as null)."""
    d: dict[str, Any] = {
        "title": rep.title, "disclaimer": rep.disclaimer, "settings": rep.settings,
        "ranking": [{k: _nan_none(v) for k, v in asdict(r).items()} for r in rep.ranking],
        "tests": [{**{k: _nan_none(v) for k, v in asdict(t).items()}, "stars": t.stars}
                  for t in rep.tests],
        "baseline": None if rep.baseline is None else
        {k: _nan_none(v) for k, v in asdict(rep.baseline).items()},
        "self_play": [asdict(s) | {"total_mean": s.total_mean} for s in rep.self_play],
        "ranking_without_self_play": [{k: _nan_none(v) for k, v in asdict(r).items()}
                                      for r in rep.ranking_pairwise],
        "tests_without_self_play": [{**{k: _nan_none(v) for k, v in asdict(t).items()},
                                     "stars": t.stars} for t in rep.tests_pairwise],
    }
    if rep.joint is not None:
        jm = rep.joint
        d["joint"] = {"names": list(jm.names), "ped_mean": _nan_none(jm.ped_mean),
                      "veh_mean": _nan_none(jm.veh_mean), "n": jm.n.tolist()}
    return json.dumps(d, indent=2)


def to_rich_table(rep: ClosedLoopReport, pairwise: bool = False):
    """A rich Table of the ranking (``pairwise``: the one without self-play)."""
    from rich.table import Table

    title = rep.title + (" — without self-play (Figs. 4b, S13)" if pairwise else
                         " — with self-play" if rep.ranking_pairwise else "")
    t = Table(title=title, caption=rep.disclaimer, title_justify="left")
    for col in ("#", "policy", "n", "self-score", "vs next", "total", "vs next", "coll.",
                "timeout"):
        t.add_column(col)
    ranking, tests = ((rep.ranking_pairwise, rep.tests_pairwise) if pairwise
                      else (rep.ranking, rep.tests))
    marks = {(x.left, x.metric): x.stars for x in tests}
    rows = [(str(i), r) for i, r in enumerate(ranking, 1)]
    if rep.baseline is not None and not pairwise:
        rows.append(("base", rep.baseline))
    for rank, r in rows:
        t.add_row(rank, r.name, str(r.n), f"{r.self_mean:.2f}", marks.get((r.name, "self"), ""),
                  f"{r.total_mean:.2f}", marks.get((r.name, "total"), ""),
                  f"{100 * r.collision_share:.1f}%", f"{100 * r.timeout_share:.1f}%")
    return t


# -- figures ---------------------------------------------------------------------------------
# Legible at a normal zoom like the open-loop report's (harness/report/figures.py): at most
# MAX_WIDTH_IN wide, no text under MIN_FONT_PT, the disclaimer wrapped under the figure.

_DISCLAIMER_COLOR = "#8a6d00"


def _png(fig) -> bytes:
    from harness.report.figures import _png as png

    return png(fig)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finish(fig, ax, title: str, disclaimer: str) -> None:
    from harness.report.figures import FONT_PT, add_caption

    ax.set_title(title, fontsize=FONT_PT["title"], pad=10)
    ax.tick_params(labelsize=FONT_PT["tick"])
    fig.tight_layout()
    add_caption(fig, disclaimer, color=_DISCLAIMER_COLOR)


def _width(n: int, per: float, extra: float, least: float) -> float:
    from harness.report.figures import MAX_WIDTH_IN

    return min(MAX_WIDTH_IN, max(least, per * n + extra))


def bars_plot(rep: ClosedLoopReport, pairwise: bool = False):
    """The matplotlib figure of :func:`bars_figure` (``pairwise``: the ranking without
    self-play, the one of Figs. 4b and S13)."""
    from harness.report.figures import FONT_PT, wrap_label

    plt = _plt()
    ranking, tests = ((rep.ranking_pairwise, rep.tests_pairwise) if pairwise
                      else (rep.ranking, rep.tests))
    rows = list(ranking) + ([rep.baseline] if rep.baseline is not None else [])
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(_width(len(rows), 1.0, 2.0, 6.0), 4.4))
    ax.bar(x, [r.total_mean for r in rows], 0.7, color="#a6c8e8", label="mean total score")
    ax.bar(x, [r.self_mean for r in rows], 0.45, color="#1f4e79", label="mean self-score")
    marks = _test_marks(tests)
    values = [v for r in rows for v in (r.total_mean, r.self_mean, 0.0)]
    lo, hi = min(values), max(values)
    span = max(hi - lo, 1.0)
    for i, r in enumerate(rows[:-1] if rep.baseline is None else rows[:-2]):
        # between this bar and the next one, at the higher of the two values
        for metric, attr, col in (("self", "self_mean", "black"), ("total", "total_mean",
                                                                    "dimgray")):
            m = marks.get((r.name, metric), "")
            if m:
                y = max(getattr(r, attr), getattr(rows[i + 1], attr)) + 0.03 * span
                ax.text(i + 0.5, y, m, ha="center", va="bottom", fontsize=FONT_PT["mark"],
                        color=col)
    ax.set_ylim(lo - 0.05 * span, hi + 0.22 * span)  # room for the marks and the legend
    ax.set_xticks(x, [wrap_label(r.name, 12) for r in rows])
    ax.set_ylabel("score", fontsize=FONT_PT["label"])
    ax.legend(fontsize=FONT_PT["text"], loc="upper right")
    ax.axhline(0, color="black", lw=0.6)
    title = rep.title
    if rep.ranking_pairwise:
        title += " — without self-play (Figs. 4b, S13)" if pairwise else " — with self-play"
    _finish(fig, ax, title, rep.disclaimer)
    return fig


def bars_figure(rep: ClosedLoopReport, pairwise: bool = False) -> bytes:
    """Figs. 4a/4b/S13: mean self-score (dark) and mean total score (light) per policy, with
    the adjacent Welch tests' stars (self in black, total in grey) between the two bars;
    ``pairwise``: over the games between different policies (the paper's Figs. 4b, S13)."""
    return _png(bars_plot(rep, pairwise))


def joint_plot(jm: JointMatrix, disclaimer: str):
    """The matplotlib figure of :func:`joint_figure`."""
    from matplotlib import colors as mcolors

    from harness.report.figures import FONT_PT, MAX_WIDTH_IN, wrap_label

    plt = _plt()
    k = len(jm.names)
    cell = min(1.15, (MAX_WIDTH_IN - 3.2) / max(k, 1))  # inches per policy
    fig, ax = plt.subplots(figsize=(cell * k + 3.2, cell * k + 2.2))
    vals = np.concatenate([jm.ped_mean[np.isfinite(jm.ped_mean)],
                           jm.veh_mean[np.isfinite(jm.veh_mean)]])
    vmax = float(np.max(np.abs(vals))) if vals.size else 1.0
    norm = mcolors.TwoSlopeNorm(vmin=-max(vmax, 1.0), vcenter=0.0, vmax=max(vmax, 1.0))
    cmap = plt.get_cmap("RdYlGn")
    for i in range(k):
        for j in range(k):
            if jm.n[i, j] == 0:
                continue
            for off, v in ((-0.22, jm.ped_mean[i, j]), (0.22, jm.veh_mean[i, j])):
                s = 0.42 * np.sqrt(abs(v) / max(vmax, 1e-9))
                ax.add_patch(plt.Rectangle((j + off - s / 2, i - s / 2), s, s,
                                           color=cmap(norm(v))))
                ax.text(j + off, i, f"{v:.0f}", ha="center", va="center",
                        fontsize=FONT_PT["cell"] if cell >= 0.9 else FONT_PT["caption"])
    ax.set_xlim(-0.6, k - 0.4)
    ax.set_ylim(k - 0.4, -0.6)
    ax.set_xticks(range(k), [wrap_label(n, 9) for n in jm.names])
    ax.set_yticks(range(k), jm.names)
    ax.set_xlabel("vehicle policy (right square: vehicle score)", fontsize=FONT_PT["label"])
    ax.set_ylabel("pedestrian policy\n(left square: pedestrian score)",
                  fontsize=FONT_PT["label"])
    bar = fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.7)
    bar.ax.tick_params(labelsize=FONT_PT["tick"])
    _finish(fig, ax, "Mean joint scores", disclaimer)
    return fig


def joint_figure(jm: JointMatrix, disclaimer: str) -> bytes:
    """Figs. 4c/S14: each cell the pedestrian (left) and vehicle (right) mean score, colour =
    the score, square size proportional to its absolute value."""
    return _png(joint_plot(jm, disclaimer))


def self_play_plot(selfplay: list[SelfPlay], disclaimer: str):
    """The matplotlib figure of :func:`self_play_figure`."""
    from harness.report.figures import FONT_PT, wrap_label

    plt = _plt()
    x = np.arange(len(selfplay))
    fig, ax = plt.subplots(figsize=(_width(len(selfplay), 1.0, 2.0, 5.5), 4.2))
    ped = np.array([s.ped_mean for s in selfplay])
    veh = np.array([s.veh_mean for s in selfplay])
    ax.bar(x, veh, 0.6, color="#c0392b", label="vehicle")
    # stack same-signed parts: positive upwards, negative downwards
    bottom = np.where(np.sign(ped) == np.sign(veh), veh, 0.0)
    ax.bar(x, ped, 0.6, bottom=bottom, color="#2e86c1", label="pedestrian")
    his = [max(0.0, s.ped_mean, s.veh_mean, s.ped_mean + s.veh_mean) for s in selfplay]
    los = [min(0.0, s.ped_mean, s.veh_mean, s.ped_mean + s.veh_mean) for s in selfplay]
    span = max(max(his, default=1.0) - min(los, default=0.0), 1.0)
    for i, s in enumerate(selfplay):
        ax.text(i, his[i] + 0.02 * span, f"{s.total_mean:.0f}", ha="center", va="bottom",
                fontsize=FONT_PT["mark"])
    ax.set_ylim(min(los, default=0.0) - 0.05 * span, max(his, default=1.0) + 0.2 * span)
    ax.set_xticks(x, [wrap_label(s.name, 12) for s in selfplay])
    ax.set_ylabel("mean self-play score", fontsize=FONT_PT["label"])
    ax.legend(fontsize=FONT_PT["text"], loc="upper left")
    ax.axhline(0, color="black", lw=0.6)
    _finish(fig, ax, "Self-play (Fig. 5b)", disclaimer)
    return fig


def self_play_figure(selfplay: list[SelfPlay], disclaimer: str) -> bytes:
    """Fig. 5b: self-play scores per role (vehicle red, pedestrian blue), total above."""
    return _png(self_play_plot(selfplay, disclaimer))


def to_html(rep: ClosedLoopReport, figures: bool = True) -> str:
    """One self-contained page: the disclaimer (once, at the top), settings, ranking,
    figures."""
    import markdown_it  # rich depends on markdown-it-py

    body = markdown_it.MarkdownIt("commonmark").enable("table").render(
        to_markdown(rep, disclaimer=False))
    parts = ["<!DOCTYPE html><html lang=en><head><meta charset=utf-8>",
             f"<title>{html.escape(rep.title)}</title><style>{_CSS}</style></head><body>",
             f'<div class="disclaimer">{html.escape(rep.disclaimer)}</div>', body]
    if figures and rep.ranking:
        parts.append("<h2>Figures</h2>")
        if rep.ranking_pairwise:  # the paper's ranking first, as in report.md
            parts.append(_img(bars_figure(rep, pairwise=True), "mean self-score and total "
                              "score without self-play (Figs. 4b, S13)"))
        parts.append(_img(bars_figure(rep), "mean self-score and total score"))
        if rep.joint is not None and len(rep.joint.names) > 1:
            parts.append(_img(joint_figure(rep.joint, rep.disclaimer), "joint scores"))
        if rep.self_play:
            parts.append(_img(self_play_figure(rep.self_play, rep.disclaimer), "self-play"))
    parts.append("</body></html>")
    return "\n".join(parts)


def write_reports(rep: ClosedLoopReport, out_dir, stem: str = "report") -> list[str]:
    """Write ``stem.{md,csv,json,html}`` into ``out_dir``; returns the paths."""
    from pathlib import Path

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext, text in (("md", to_markdown(rep)), ("csv", to_csv(rep)), ("json", to_json(rep)),
                      ("html", to_html(rep))):
        p = d / f"{stem}.{ext}"
        p.write_text(text, encoding="utf-8")
        paths.append(str(p))
    return paths
