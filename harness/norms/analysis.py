"""The analysis of Fig. 3 (Results 2.3): per-category time-normalised curves of speeds (3a),
game entropy (3b left) and the SVO sum (3c), the cumulative-entropy distribution with the
threshold (3b right), and vehicle-first proportions by initial position and speed level (3d).

Each game is resampled onto ``n_points`` normalised times u = 0..1 (u = frame / terminal
frame, linear interpolation), then curves are averaged per category (mean ± s.d.).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.game import CATEGORY_NAMES, LEVELS, VEH_FIRST, category_codes
from harness.norms.advantage import classify_levels
from harness.norms.entropy import PAPER_ENTROPY_THRESHOLD, entropy_threshold, game_totals

CURVE_QUANTITIES: tuple[str, ...] = ("ped_v", "veh_v", "entropy", "svo_sum")
GROUPS: dict[str, tuple[int, ...]] = {"C1-C2": (0, 1), "C3-C4": (2, 3), "C5-C6": (4, 5),
                                      "C7": (6,)}
#: ``progress(done, total)`` of the analysis and writing steps (``None``: silent).
Progress = Callable[[int, int], None] | None
#: Steps of :func:`analyze` (outcome fields, re-simulation, one per curve quantity, cumulative
#: entropy and threshold, vehicle-first shares and findings).
ANALYZE_STEPS = 4 + len(CURVE_QUANTITIES)


def resample_games(values, offsets, n_points: int = 50) -> np.ndarray:
    """(N, n_points) per-game resampling of a per-row array onto normalised time 0..1."""
    offsets = np.asarray(offsets, np.int64)
    v = np.asarray(values, np.float64)
    lens = np.diff(offsets)
    u = np.linspace(0.0, 1.0, n_points)
    pos = (np.maximum(lens - 1, 0)[:, None] * u[None, :])
    lo = np.floor(pos).astype(np.int64)
    hi = np.minimum(lo + 1, np.maximum(lens - 1, 0)[:, None])
    w = pos - lo
    base = offsets[:-1, None]
    return v[base + lo] * (1 - w) + v[base + hi] * w


@dataclass
class Fig3Analysis:
    """Numbers of Fig. 3 for one data set and outcome model."""

    u: np.ndarray
    categories: np.ndarray  # (N,) codes 0..6, -1 undefined
    curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray, int]]]  # q -> cat -> (mean, sd, n)
    cum_entropy: np.ndarray  # (N,) per-game totals, bit·s
    threshold: float | None
    vehicle_first: dict[str, list[tuple[str, int, int]]]  # factor -> [(level, n, n_veh_first)]
    findings: dict[str, dict] = field(default_factory=dict)
    name: str = ""
    synthetic: bool = False


def _levels(dataset) -> tuple[np.ndarray, np.ndarray]:
    pos = dataset.meta.get("position_condition")
    spd = dataset.meta.get("speed_condition")
    if pos is not None and spd is not None and all(str(p) for p in pos):
        return np.asarray(pos, object), np.asarray(spd, object)
    lv = [classify_levels(a, b, c, d) for a, b, c, d in
          zip(dataset.ped_x0, dataset.veh_y0, dataset.ped_v0, dataset.veh_v0, strict=True)]
    return (np.array([p or "" for p, _ in lv], object), np.array([s or "" for _, s in lv], object))


def analyze(dataset, model, n_points: int = 50, recorded=None,
            progress: Progress = None) -> Fig3Analysis:
    """Compute the numbers of Fig. 3 (see module docstring).

    Args:
        recorded: the data set's :class:`~harness.norms.metrics.RecordedOutcomes` (computed
            here, without a cache, when not given).
        progress: called with ``(steps done, ANALYZE_STEPS)`` after each step.
    """
    from harness.norms.metrics import RecordedOutcomes

    step = [0]

    def done() -> None:
        step[0] += 1
        if progress is not None:
            progress(step[0], ANALYZE_STEPS)

    rec = recorded or RecordedOutcomes(dataset, model)
    f = rec.fields()
    done()
    sim = dataset.simulate()
    cats = category_codes(sim.outcome, sim.ped_score, sim.veh_score)
    done()
    st = rec.states
    per_row = {"ped_v": st[:, 1], "veh_v": st[:, 3], "entropy": f["entropy"],
               "svo_sum": f["svo_sum"]}
    u = np.linspace(0, 1, n_points)
    curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray, int]]] = {}
    labels = {**{n: (i,) for i, n in enumerate(CATEGORY_NAMES)}, **GROUPS}
    for q, v in per_row.items():
        arr = resample_games(v, dataset.offsets, n_points)
        curves[q] = {}
        for name, codes in labels.items():
            m = np.isin(cats, codes)
            if m.any():
                curves[q][name] = (arr[m].mean(0), arr[m].std(0), int(m.sum()))
        done()
    cum = game_totals(f["cum_entropy"], dataset.offsets)
    try:
        thr = entropy_threshold(cum, cats)
    except ValueError:
        thr = None
    done()
    pos, spd = _levels(dataset)
    ok = (cats >= 0) & (cats <= 5)
    vf: dict[str, list[tuple[str, int, int]]] = {}
    for factor, lv in (("position", pos), ("speed", spd)):
        vf[factor] = []
        for level in LEVELS:
            m = ok & (lv == level)
            vf[factor].append((level, int(m.sum()), int((sim.outcome[m] == VEH_FIRST).sum())))
    both_bal = ok & (pos == "balanced") & (spd == "balanced")
    out = Fig3Analysis(u, cats, curves, cum, thr, vf, name=dataset.name,
                       synthetic=bool(dataset.synthetic))
    out.findings = findings(out, both_bal_counts=(int(both_bal.sum()), int(
        (sim.outcome[both_bal] == VEH_FIRST).sum())))
    done()
    return out


def findings(a: Fig3Analysis, both_bal_counts=(0, 0)) -> dict[str, dict]:
    """Check the qualitative findings of Results 2.3 on the numbers.

    * entropy decays fastest in C1-C2: the group's mean entropy over the first half of
      normalised time is the lowest of the four groups (C1-C2, C3-C4, C5-C6, C7);
    * SVO sum converges to 90 deg in C1-C2: the group's mean over the last 20 % of normalised
      time is within 10 deg of 90; and stays below 90 deg in C7: the C7 mean over the second
      half is below 90;
    * passing order follows the initial advantage: the vehicle-first proportion (C1-C6) rises
      from pedestrian-advantaged to balanced to vehicle-advantaged for both factors;
      vehicle-first bias: above 0.5 when both factors are balanced;
    * the threshold separates C1-C2 from the rest: share of C1-C2 games below it vs others.
    """
    out: dict[str, dict] = {}
    u = a.u
    ent = a.curves["entropy"]
    early = {g: float(ent[g][0][u <= 0.5].mean()) for g in GROUPS if g in ent}
    if early:
        best = min(early, key=early.get)
        out["entropy_decays_fastest_in_C1_C2"] = {
            "holds": best == "C1-C2", "mean_entropy_first_half_bits": early}
    svo = a.curves["svo_sum"]
    if "C1-C2" in svo:
        late = float(svo["C1-C2"][0][u >= 0.8].mean())
        out["svo_sum_converges_to_90_in_C1_C2"] = {"holds": abs(late - 90) < 10.0,
                                                   "mean_last_20pct_deg": late}
    if "C7" in svo:
        c7 = float(svo["C7"][0][u >= 0.5].mean())
        out["svo_sum_below_90_in_C7"] = {"holds": c7 < 90.0, "mean_second_half_deg": c7}
    mono = {}
    for factor, rows in a.vehicle_first.items():
        props = [k / n if n else float("nan") for _, n, k in rows]
        mono[factor] = {"proportions": dict(zip(LEVELS, props, strict=True)),
                        "increasing": bool(props[0] < props[1] < props[2])}
    out["passing_order_follows_advantage"] = {
        "holds": all(v["increasing"] for v in mono.values()), **mono}
    n, k = both_bal_counts
    if n:
        out["vehicle_first_bias_when_balanced"] = {"holds": k / n > 0.5, "proportion": k / n,
                                                   "n": n}
    if a.threshold is not None:
        top = np.isin(a.categories, (0, 1))
        rest = (a.categories >= 2)
        out["threshold_separates"] = {
            "threshold": a.threshold,
            "share_C1_C2_below": float((a.cum_entropy[top] < a.threshold).mean()),
            "share_C3_C7_below": float((a.cum_entropy[rest] < a.threshold).mean()),
            "holds": bool((a.cum_entropy[top] < a.threshold).mean()
                          > (a.cum_entropy[rest] < a.threshold).mean()),
        }
    return out


#: Files :func:`write_analysis` writes: data files, then the four figures (``plots``).
DATA_FILES: tuple[str, ...] = ("curves.csv", "cum_entropy.csv", "cum_entropy_summary.csv",
                               "vehicle_first.csv", "findings.json", "summary.md")
PLOT_FILES: tuple[str, ...] = ("fig3a_speeds.png", "fig3b_entropy.png", "fig3c_svo_sum.png",
                               "fig3d_vehicle_first.png")


def write_analysis(a: Fig3Analysis, out_dir, plots: bool = True,
                   progress: Progress = None) -> list[Path]:
    """Write curves.csv, cum_entropy.csv, cum_entropy_summary.csv, vehicle_first.csv,
    findings.json, summary.md and (``plots``) fig3a-d PNGs into ``out_dir``.

    Args:
        progress: called with ``(files written, files to write)`` after each file.
    """
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    total = len(DATA_FILES) + (len(PLOT_FILES) if plots else 0)

    class _Written(list):
        def append(self, path: Path) -> None:
            super().append(path)
            if progress is not None:
                progress(len(self), total)

    written: list[Path] = _Written()
    p = d / "curves.csv"
    with p.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["quantity", "category", "u", "mean", "sd", "n_games"])
        for q, per in a.curves.items():
            for cat, (m, s, n) in per.items():
                for ui, mi, si in zip(a.u, m, s, strict=True):
                    w.writerow([q, cat, f"{ui:.4f}", f"{mi:.6f}", f"{si:.6f}", n])
    written.append(p)
    names = np.array([*CATEGORY_NAMES, "none"])[a.categories]
    p = d / "cum_entropy.csv"
    with p.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["game_index", "category", "cum_entropy"])
        for i, (c, h) in enumerate(zip(names, a.cum_entropy, strict=True)):
            w.writerow([i, c, f"{h:.6f}"])
    written.append(p)
    p = d / "cum_entropy_summary.csv"
    with p.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["category", "n", "mean", "sd", "q1", "median", "q3"])
        for i, c in enumerate(CATEGORY_NAMES):
            h = a.cum_entropy[a.categories == i]
            if h.size:
                q1, med, q3 = np.quantile(h, [0.25, 0.5, 0.75])
                w.writerow([c, h.size, f"{h.mean():.4f}", f"{h.std():.4f}", f"{q1:.4f}",
                            f"{med:.4f}", f"{q3:.4f}"])
        w.writerow(["threshold", "", f"{a.threshold}" if a.threshold is not None else "", "",
                    "", "", ""])
        w.writerow(["paper_threshold", "", PAPER_ENTROPY_THRESHOLD, "", "", "", ""])
    written.append(p)
    p = d / "vehicle_first.csv"
    with p.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["factor", "level", "n_games_C1_C6", "n_vehicle_first", "proportion"])
        for factor, rows in a.vehicle_first.items():
            for level, n, k in rows:
                w.writerow([factor, level, n, k, f"{k / n:.4f}" if n else ""])
    written.append(p)
    p = d / "findings.json"
    p.write_text(json.dumps({"dataset": a.name, "synthetic": a.synthetic,
                             "threshold": a.threshold, "findings": a.findings}, indent=2) + "\n")
    written.append(p)
    p = d / "summary.md"
    p.write_text(summary_markdown(a, plots=plots))
    written.append(p)
    if plots:
        _plots(a, d, written.append)
    return list(written)


#: Titles of the findings of Results 2.3 (summary.md), in the order of :func:`findings`.
FINDING_TITLES: dict[str, str] = {
    "entropy_decays_fastest_in_C1_C2": "Game entropy decays fastest in C1-C2 (Fig. 3b)",
    "svo_sum_converges_to_90_in_C1_C2": "SVO sum converges to 90° in C1-C2 (Fig. 3c)",
    "svo_sum_below_90_in_C7": "SVO sum stays below 90° in C7 (Fig. 3c)",
    "passing_order_follows_advantage": "Passing order follows the initial advantage (Fig. 3d)",
    "vehicle_first_bias_when_balanced": "Vehicle-first bias when both factors are balanced "
                                        "(Fig. 3d)",
    "threshold_separates": "The cumulative-entropy threshold separates C1-C2 from C3-C7 "
                           "(Fig. 3b)",
}
_SHORT = {"pedestrian-advantaged": "ped-adv.", "balanced": "balanced",
          "vehicle-advantaged": "veh-adv."}


def _pct(x: float) -> str:
    return "n/a" if x is None or x != x else f"{100 * x:.1f} %"


def _evidence(key: str, v: dict) -> str:
    """The numbers behind one finding, in words (summary.md)."""
    if key == "entropy_decays_fastest_in_C1_C2":
        m = v["mean_entropy_first_half_bits"]
        low = min(m, key=m.get)
        return ("mean entropy over the first half of normalised time: "
                + ", ".join(f"{g} {x:.2f}" for g, x in m.items()) + f" bits (lowest: {low})")
    if key == "svo_sum_converges_to_90_in_C1_C2":
        return f"mean over the last 20 % of normalised time: {v['mean_last_20pct_deg']:.1f}° " \
               "(holds within 10° of 90°)"
    if key == "svo_sum_below_90_in_C7":
        return f"mean over the second half of normalised time: {v['mean_second_half_deg']:.1f}°"
    if key == "passing_order_follows_advantage":
        parts = []
        for factor in ("position", "speed"):
            if factor in v:
                props = v[factor]["proportions"]
                parts.append(f"{factor}: " + " → ".join(
                    f"{_SHORT.get(lv, lv)} {_pct(x)}" for lv, x in props.items())
                    + ("" if v[factor]["increasing"] else " (not increasing)"))
        return "vehicle-first share, C1-C6; " + "; ".join(parts)
    if key == "vehicle_first_bias_when_balanced":
        return f"{_pct(v['proportion'])} vehicle first in {v['n']:,} balanced/balanced games " \
               "(holds above 50 %)"
    if key == "threshold_separates":
        return (f"below {v['threshold']:.2f} bit·s: {_pct(v['share_C1_C2_below'])} of C1-C2 "
                f"games, {_pct(v['share_C3_C7_below'])} of C3-C7 games")
    return "; ".join(f"{k}: {x:.4g}" if isinstance(x, float) else f"{k}: {x}"
                     for k, x in v.items() if k != "holds")


def summary_markdown(a: Fig3Analysis, plots: bool = True) -> str:
    """A readable Markdown report of the analysis: the data (and whether it is synthetic), the
    findings of Results 2.3 with their numbers in words, and the tables behind Fig. 3b / 3d."""
    lines = [f"# Fig. 3 analysis: {a.name}", ""]
    if a.synthetic:
        lines += ["> **The data are synthetic** (a simulated human-proxy population, not the "
                  "paper's human data): the findings below describe the generator, not people.",
                  ""]
    n = int(a.categories.size)
    thr = "n/a" if a.threshold is None else f"{a.threshold:.2f} bit·s"
    lines += [f"{n:,} games; cumulative-entropy threshold (Q3 of C1-C2 + Q1 of C3-C4) / 2: "
              f"**{thr}** (paper: {PAPER_ENTROPY_THRESHOLD} bit·s).", ""]
    lines += ["## Findings (Results 2.3)", "", "| finding | holds | numbers |",
              "|---|---|---|"]
    for k, v in a.findings.items():
        title = FINDING_TITLES.get(k, k.replace("_", " "))
        lines.append(f"| {title} | {'yes' if v.get('holds') else '**no**'} | "
                     f"{_evidence(k, v)} |")
    lines += ["", "## Games and cumulative entropy per category (Fig. 3b, right)", "",
              "| category | games | share | cumulative entropy, median (IQR), bit·s | "
              "below the threshold |", "|---|---:|---:|---:|---:|"]
    for i, c in enumerate(CATEGORY_NAMES):
        h = a.cum_entropy[a.categories == i]
        if not h.size:
            lines.append(f"| {c} | 0 | 0.0 % | – | – |")
            continue
        q1, med, q3 = np.quantile(h, [0.25, 0.5, 0.75])
        below = _pct(float((h < a.threshold).mean())) if a.threshold is not None else "–"
        lines.append(f"| {c} | {h.size:,} | {_pct(h.size / max(n, 1))} | "
                     f"{med:.2f} ({q1:.2f}-{q3:.2f}) | {below} |")
    lines += ["", "## Vehicle first by initial advantage, C1-C6 (Fig. 3d)", "",
              "| factor | level | games | vehicle first | share |", "|---|---|---:|---:|---:|"]
    for factor, rows in a.vehicle_first.items():
        for level, ng, k in rows:
            lines.append(f"| {factor} | {level} | {ng:,} | {k:,} | "
                         f"{_pct(k / ng) if ng else '–'} |")
    files = ["`curves.csv` (mean ± s.d. per category over normalised time)",
             "`cum_entropy.csv`, `cum_entropy_summary.csv`", "`vehicle_first.csv`",
             "`findings.json` (every number above, machine-readable)"]
    if plots:
        files.append("`fig3a_speeds.png`, `fig3b_entropy.png`, `fig3c_svo_sum.png`, "
                     "`fig3d_vehicle_first.png`")
    lines += ["", "## Files", "", *(f"- {f}" for f in files), ""]
    return "\n".join(lines)


def _plots(a: Fig3Analysis, d: Path, on_file: Callable[[Path], None]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cmap = plt.get_cmap("viridis")
    colors = {c: cmap(i / 6) for i, c in enumerate(CATEGORY_NAMES)}
    colors["C7"] = "tab:red"

    def save(fig, name: str) -> None:
        fig.savefig(d / name, dpi=110)
        plt.close(fig)
        on_file(d / name)

    def curves(ax, q, ylabel):
        for c in CATEGORY_NAMES:
            if c in a.curves[q]:
                m, s, n = a.curves[q][c]
                ax.plot(a.u, m, color=colors[c], label=f"{c} (n={n})")
                ax.fill_between(a.u, m - s, m + s, color=colors[c], alpha=0.12)
        ax.set_xlabel("normalised time")
        ax.set_ylabel(ylabel)

    tag = " [synthetic data]" if a.synthetic else ""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    curves(axes[0], "veh_v", "vehicle speed (m/s)")
    curves(axes[1], "ped_v", "pedestrian speed (m/s)")
    axes[1].legend(fontsize=7)
    fig.suptitle("Fig. 3a: speed profiles by category" + tag)
    fig.tight_layout()
    save(fig, "fig3a_speeds.png")

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    curves(axes[0], "entropy", "game entropy (bits)")
    axes[0].legend(fontsize=7)
    data = [a.cum_entropy[a.categories == i] for i in range(7)]
    keep = [i for i in range(7) if data[i].size]
    axes[1].violinplot([data[i] for i in keep], positions=keep, showextrema=False)
    axes[1].boxplot([data[i] for i in keep], positions=keep, widths=0.2, showfliers=False)
    axes[1].set_xticks(keep, [CATEGORY_NAMES[i] for i in keep])
    if a.threshold is not None:
        axes[1].axhline(a.threshold, color="k", ls="--", label=f"threshold {a.threshold:.2f}")
    axes[1].axhline(PAPER_ENTROPY_THRESHOLD, color="grey", ls=":", label="paper 5.27")
    axes[1].set_ylabel("cumulative entropy (bit·s)")
    axes[1].legend(fontsize=7)
    fig.suptitle("Fig. 3b: game entropy and cumulative entropy" + tag)
    fig.tight_layout()
    save(fig, "fig3b_entropy.png")

    fig, ax = plt.subplots(figsize=(6, 4))
    curves(ax, "svo_sum", "sum of SVO angles (deg)")
    ax.axhline(90, color="k", ls=":")
    ax.legend(fontsize=7)
    ax.set_title("Fig. 3c: SVO sum by category" + tag)
    fig.tight_layout()
    save(fig, "fig3c_svo_sum.png")

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
    for ax, (factor, rows) in zip(axes, a.vehicle_first.items(), strict=True):
        props = [k / n if n else 0 for _, n, k in rows]
        ax.bar(["ped-adv", "balanced", "veh-adv"], props, color=["tab:blue", "grey", "tab:red"])
        ax.axhline(0.5, color="k", ls=":")
        ax.set_title(f"initial {factor}")
        ax.set_ylim(0, 1)
    axes[0].set_ylabel("vehicle-first proportion (C1-C6)")
    fig.suptitle("Fig. 3d" + tag)
    fig.tight_layout()
    save(fig, "fig3d_vehicle_first.png")
