"""Text renderings of a :class:`~harness.report.leaderboard.Leaderboard`: rich table, Markdown,
CSV and JSON. Every one names the data set and carries the synthetic-data disclaimer when the
run info says the data is synthetic."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

from harness.report.leaderboard import COLUMNS, RANKING_RULE, Leaderboard, LeaderboardRow

#: Columns of the compact views (terminal, Markdown, HTML table): (header, formatter).
DISPLAY: tuple[tuple[str, str], ...] = (
    ("#", "rank"),
    ("agent", "agent"),
    ("n", "n_keyframes"),
    ("p̄C", "p_c"),
    ("Δp̄C vs human", "p_c_delta"),
    ("p̄F", "p_f"),
    ("Δp̄F vs human", "p_f_delta"),
    ("Acc", "acc"),
    ("Con", "con"),
    ("Dec", "dec"),
    ("viol.", "violation_rate"),
    ("calls", "calls"),
    ("tokens", "tokens"),
    ("cost $", "cost_usd"),
    ("lat p50 s", "latency_p50_s"),
    ("lat p95 s", "latency_p95_s"),
    ("status", "status"),
)


def _num(v: Any, fmt: str) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return format(v, fmt)


def cell(row: LeaderboardRow, key: str, baseline: str = "human") -> str:
    """The display text of one compact-view cell."""
    if key in ("p_c_delta", "p_f_delta"):
        m = key[:3]
        diff = getattr(row, f"{m}_diff")
        if diff is None:
            return "(baseline)" if row.agent == baseline else "–"
        return f"{diff:+.4f} {getattr(row, f'{m}_mark')}".rstrip()
    v = getattr(row, key)
    if key == "status":
        return str(v or "")
    if key in ("p_c", "p_f"):
        return _num(v, ".4f")
    if key in ("acc", "con", "dec", "violation_rate"):
        return "–" if v is None else f"{100 * v:.1f}%"
    if key == "cost_usd":
        if v is None and row.calls is not None:  # a model's price is unknown: not free
            return "?"
        return _num(v, ".4f")
    if key.startswith("latency"):
        return _num(v, ".2f")
    if key in ("calls", "tokens"):
        return "–" if v is None else f"{v:,}"
    if key == "n_keyframes" and row.n_paired is not None and row.n_paired != v:
        return f"{v} ({row.n_paired} paired)"
    return "–" if v is None else str(v)


def header_lines(lb: Leaderboard) -> list[str]:
    """Title, data set line, disclaimer (if synthetic), test settings, ranking rule."""
    test = "paired sign-flip" if lb.paired else "unpaired two-sample"
    lines = [f"Open-loop leaderboard — {lb.dataset_line}"]
    if lb.disclaimer:
        lines.append(lb.disclaimer)
    lines.append(
        f"Differences vs {lb.baseline!r}: two-sided {test} permutation tests, "
        f"{lb.n_resamples:,} resamples, seed {lb.seed}"
        + (", Holm-Bonferroni adjusted" if lb.holm else "")
        + ". *** P<0.001, ** P<0.01, * P<0.05, n.s.; ↑/↓ significantly higher/lower."
    )
    lines.append(f"Ranking: {RANKING_RULE}")
    return lines


def _rows(lb: Leaderboard, sort: str | None) -> list[LeaderboardRow]:
    return lb.sorted_by(sort) if sort else lb.rows


def _not_played(row: LeaderboardRow) -> bool:
    """A row of a condition that played no keyframe (skipped, refused or not started)."""
    return not row.n_keyframes


def terminal_view(lb: Leaderboard, sort: str | None = None
                  ) -> tuple[list[tuple[str, str]], list[LeaderboardRow], list[LeaderboardRow]]:
    """What the terminal table shows: ``(columns, rows played, rows not played)``.

    The rows of conditions that played nothing fold into one caption line, and columns empty
    in every played row (usage and latency when no model was called, the status when every
    condition finished) are left out, so the table fits a terminal without cutting cells. The
    Markdown, CSV, JSON and HTML reports keep every row and column."""
    rows = _rows(lb, sort)
    played = [r for r in rows if not _not_played(r)]
    folded = [r for r in rows if _not_played(r)]
    cols = [(h, k) for h, k in DISPLAY
            if k in ("rank", "agent", "n_keyframes")
            or any(cell(r, k, lb.baseline) not in ("", "–") for r in played)]
    return cols, played, folded


def folded_line(folded: Sequence[LeaderboardRow]) -> str:
    """One line naming the conditions that played nothing, with their status."""
    if not folded:
        return ""
    parts = [f"{r.agent} ({r.status})" if r.status else r.agent for r in folded]
    return f"not played ({len(folded)}): " + "; ".join(parts)


#: What the terminal table gives up, in this order, until it fits (harness.report.terminal):
#: usage columns, then shorter headers, then the action shares, then the frame; past that a
#: long agent name folds onto a second line.
FIT_STEPS = ("latency_p50_s", "latency_p95_s", "tokens", "calls", "status", "short",
             "cost_usd", "violation_rate", "con", "acc", "dec", "compact")
#: Shorter headers of the terminal table at narrow widths.
SHORT_HEADERS = {"p_c_delta": "Δp̄C", "p_f_delta": "Δp̄F", "latency_p50_s": "p50 s",
                 "latency_p95_s": "p95 s", "cost_usd": "$", "violation_rate": "viol."}


def to_rich_table(lb: Leaderboard, sort: str | None = None, width: int | None = None) -> Any:
    """A ``rich.table.Table`` of the compact view (title = data set, caption = disclaimer, the
    folded line of :func:`terminal_view` and the columns left out). With ``width`` (the
    terminal's columns) it gives up what :data:`FIT_STEPS` names, one step at a time, until it
    fits: no cell is ever emptied or cut (:func:`harness.report.terminal.fit_table`)."""
    from harness.report.terminal import Column, fit_table, left_out_line

    cols, played, folded = terminal_view(lb, sort)
    columns = [Column(k, h, SHORT_HEADERS.get(k), "left" if k == "agent" else "right",
                      wrap=k == "status", fold=k == "agent") for h, k in cols]
    rows = [[cell(r, k, lb.baseline) for _, k in cols] for r in played]
    lines = header_lines(lb)
    caption = lines[1:] + ([folded_line(folded)] if folded else [])
    fitted = fit_table(columns, rows, width, FIT_STEPS, title=lines[0],
                       caption_justify="left")
    note = left_out_line(fitted.dropped, width or 0, "harness leaderboard RUN_DIR --format md "
                         "shows every column")
    fitted.table.caption = "\n".join(caption + ([note] if note else []))
    return fitted.table


def to_text(lb: Leaderboard, sort: str | None = None, width: int = 200) -> str:
    """The rich table rendered to plain text; the disclaimer is also printed above it."""
    from rich.console import Console

    buf = io.StringIO()
    console = Console(file=buf, width=width, force_terminal=False, color_system=None)
    if lb.disclaimer:
        console.print(f"!! {lb.disclaimer}")
    console.print(to_rich_table(lb, sort, width=width))
    return buf.getvalue()


def _md_escape(s: str) -> str:
    return s.replace("|", "\\|").replace("*", "\\*")


def to_markdown(lb: Leaderboard, sort: str | None = None) -> str:
    """Markdown: header, disclaimer as a blockquote, the compact table, ablation tests."""
    lines = header_lines(lb)
    out = [f"# {lines[0]}", ""]
    if lb.disclaimer:
        out += [f"> **{lb.disclaimer}**", ""]
    out += [*lines[2 if lb.disclaimer else 1:], ""]
    out.append("| " + " | ".join(h for h, _ in DISPLAY) + " |")
    out.append("|" + "|".join("---" if k == "agent" else "---:" for _, k in DISPLAY) + "|")
    for r in _rows(lb, sort):
        out.append("| " + " | ".join(_md_escape(cell(r, k, lb.baseline)) for _, k in DISPLAY) + " |")
    if lb.ablation:
        out += ["", "## Ablation: adjacent conditions (Fig. 5a)", ""]
        out.append("| model | left → right | metric | Δ (right − left) | P | mark | n |")
        out.append("|---|---|---|---:|---:|---:|---:|")
        for model, comps in lb.ablation.items():
            for c in comps:
                out.append(
                    f"| {model} | {c.reference} → {c.condition} | {c.metric} | {c.diff:+.4f} | "
                    f"{c.p_adjusted:.4g} | {_md_escape(c.stars + c.arrow)} | {c.n} |"
                )
    out.append("")
    return "\n".join(out)


def to_csv(lb: Leaderboard, sort: str | None = None, columns: Sequence[str] = COLUMNS) -> str:
    """CSV of every column; leading ``#`` comment lines name the data set and the disclaimer."""
    buf = io.StringIO()
    buf.write(f"# {lb.dataset_line}\n")
    if lb.disclaimer:
        buf.write(f"# {lb.disclaimer}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in _rows(lb, sort):
        d = asdict(r)
        w.writerow(["" if d[c] is None else d[c] for c in columns])
    return buf.getvalue()


def _clean(obj: Any) -> Any:
    if isinstance(obj, float) and (math.isnan(obj) or math.isinf(obj)):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    return obj


def to_json(lb: Leaderboard, sort: str | None = None) -> str:
    """JSON: run info, disclaimer, settings, ranking rule, rows (in ``sort`` order), tests."""
    d = lb.to_dict()
    if sort:
        d["rows"] = [asdict(r) for r in lb.sorted_by(sort)]
        d["sorted_by"] = sort
    return json.dumps(_clean(d), indent=2, ensure_ascii=False) + "\n"
