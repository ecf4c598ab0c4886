"""Matplotlib figures of the HTML report (Agg backend, imported inside the functions).

* :func:`fig2_panel` — Fig. 2: half-violin + box of p̄C (upper 30 % of each condition's
  distribution, as in the paper) and p̄F (full distribution) per strategy of one model, with the
  human baseline; marks vs human above each condition.
* :func:`ablation_panel` — Fig. 5a: strategies in ablation order, adjacent-comparison marks.
* :func:`transition_panel` — Fig. S9: human → agent 3×3 transition heatmaps (row %).

Every function returns PNG bytes; the caption/disclaimer is drawn into the figure too.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import Any

import numpy as np

from harness.stats.comparisons import ABLATION_LABELS, METRIC_LABELS, METRICS

#: Display order of strategies: the paper's Fig. 2 conditions, then the ablations.
STRATEGY_ORDER: tuple[str, ...] = ("base", "scot", "ra", "hsn", "a", "v", "p", "va", "pa", "pv")
STRATEGY_LABELS: dict[str, str] = {**ABLATION_LABELS, "scot": "SCoT", "ra": "RA"}
#: Share of each p̄C distribution drawn (Fig. 2 / Fig. 5a captions: "upper 30%").
PC_UPPER_SHARE = 0.30


def strategy_sort_key(strategy: str | None) -> tuple[int, str]:
    """Order strategies as :data:`STRATEGY_ORDER`, unknown ones after, alphabetically."""
    s = strategy or ""
    return (STRATEGY_ORDER.index(s) if s in STRATEGY_ORDER else len(STRATEGY_ORDER), s)


def label(strategy: str | None, agent: str) -> str:
    """Axis label of a condition."""
    if strategy is None:
        return "Hum." if agent == "human" else agent
    return STRATEGY_LABELS.get(strategy, strategy)


def upper_share(values: np.ndarray, share: float = PC_UPPER_SHARE) -> np.ndarray:
    """The values at or above the (1 − share) quantile (the drawn part of a p̄C distribution)."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return v
    return v[v >= np.quantile(v, 1.0 - share)]


def _png(fig: Any) -> bytes:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _half_violin_box(ax: Any, data: Sequence[np.ndarray], colors: Sequence[str]) -> None:
    pos = np.arange(len(data))
    for i, d in enumerate(data):
        d = np.asarray(d)
        if d.size == 0:
            continue
        if d.size > 1 and np.ptp(d) > 0:
            parts = ax.violinplot([d], positions=[i], widths=0.8, showextrema=False)
            for body in parts["bodies"]:
                verts = body.get_paths()[0].vertices
                verts[:, 0] = np.clip(verts[:, 0], -np.inf, i)  # keep the left half
                body.set_facecolor(colors[i])
                body.set_edgecolor("none")
                body.set_alpha(0.6)
        ax.boxplot(
            [d], positions=[i + 0.12], widths=0.16, whis=1.5, showfliers=False,
            patch_artist=True, boxprops={"facecolor": colors[i], "alpha": 0.9},
            medianprops={"color": "black"},
        )
        ax.scatter([i + 0.12], [d.mean()], color="white", edgecolor="black", zorder=5, s=18)
    ax.set_xticks(pos)


def fig2_panel(
    model: str,
    conditions: Sequence[tuple[str, str, dict[str, np.ndarray]]],
    marks: dict[tuple[str, str], str],
    caption: str,
) -> bytes:
    """Fig. 2-style panel of one model.

    Args:
        model: model name (title).
        conditions: ``(agent, label, {metric: values})``, human baseline first.
        marks: ``(agent, metric) -> stars + arrow`` vs the baseline.
        caption: line drawn under the figure (data set / disclaimer).

    Returns:
        PNG bytes.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    width = max(5.0, 0.9 * len(conditions))
    if len(conditions) > 6:  # many conditions: p̄C above p̄F
        fig, axes = plt.subplots(2, 1, figsize=(width, 7.0))
    else:
        fig, axes = plt.subplots(1, 2, figsize=(width * 2, 3.6))
    palette = plt.get_cmap("tab10")
    colors = ["#9e9e9e"] + [palette(i % 10) for i in range(len(conditions) - 1)]
    for ax, m in zip(axes, METRICS, strict=True):
        data = [c[2][m] for c in conditions]
        if m == "collision_probability":
            data = [upper_share(d) for d in data]
            ax.set_title(f"{METRIC_LABELS[m]} (upper {int(PC_UPPER_SHARE * 100)}% shown)")
        else:
            ax.set_title(METRIC_LABELS[m])
        _half_violin_box(ax, data, colors)
        ax.set_xticklabels([c[1] for c in conditions])
        top = max((float(np.max(d)) for d in data if d.size), default=1.0)
        bottom = min((float(np.min(d)) for d in data if d.size), default=0.0)
        span = max(top - bottom, 1e-6)
        for i, (agent, _, _) in enumerate(conditions):
            mk = marks.get((agent, m), "")
            if mk:
                ax.text(i, top + 0.04 * span, mk, ha="center", va="bottom", fontsize=8)
        ax.set_ylim(bottom - 0.02 * span, top + 0.15 * span)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(model)
    fig.text(0.01, -0.04, caption, fontsize=7, ha="left", va="top", wrap=True)
    return _png(fig)


def ablation_panel(
    model: str,
    conditions: Sequence[tuple[str, str, dict[str, np.ndarray]]],
    edge_marks: Sequence[tuple[str, str, str, str]],
    caption: str,
) -> bytes:
    """Fig. 5a-style panel: strategies in :data:`ABLATION_ORDER`, adjacent-comparison marks.

    Args:
        model: model name.
        conditions: ``(strategy, label, {metric: values})`` in ablation order.
        edge_marks: ``(left label, right label, metric, mark)`` per tested edge.
        caption: line drawn under the figure.

    Returns:
        PNG bytes.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8), gridspec_kw={"width_ratios": [3, 3, 1.6]})
    colors = [plt.get_cmap("viridis")(i / max(1, len(conditions) - 1))
              for i in range(len(conditions))]
    for ax, m in zip(axes[:2], METRICS, strict=True):
        data = [c[2][m] for c in conditions]
        if m == "collision_probability":
            data = [upper_share(d) for d in data]
            ax.set_title(f"{METRIC_LABELS[m]} (upper {int(PC_UPPER_SHARE * 100)}% shown)")
        else:
            ax.set_title(METRIC_LABELS[m])
        _half_violin_box(ax, data, colors)
        ax.set_xticklabels([c[1] for c in conditions])
        ax.grid(axis="y", alpha=0.3)
    axes[2].axis("off")
    lines = ["Adjacent conditions (right vs left)"]
    for left, right, m, mk in edge_marks:
        lines.append(f"{left} → {right}  {METRIC_LABELS.get(m, m)}: {mk}")
    axes[2].text(0.0, 1.0, "\n".join(lines), va="top", ha="left", fontsize=7, family="monospace")
    fig.suptitle(f"{model}: ablation of the three principles")
    fig.text(0.01, -0.04, caption, fontsize=7, ha="left", va="top")
    return _png(fig)


def transition_panel(
    title: str,
    panels: Sequence[tuple[str, np.ndarray, np.ndarray]],
    caption: str,
) -> bytes:
    """Fig. S9-style heatmaps: one per condition, rows = human class, columns = agent class.

    Args:
        title: figure title (the model).
        panels: ``(label, proportions 3×3 row-normalised, counts 3×3)``.
        caption: line drawn under the figure.

    Returns:
        PNG bytes.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    n = max(1, len(panels))
    ncols = min(n, 4)
    nrows = -(-n // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(2.9 * ncols + 0.6, 3.1 * nrows),
                             squeeze=False)
    names = ["Acc", "Con", "Dec"]
    flat = list(axes.ravel())
    for ax in flat[len(panels):]:
        ax.axis("off")
    for k, (ax, (lab, props, counts)) in enumerate(zip(flat, panels, strict=False)):
        shown = np.nan_to_num(props, nan=0.0)
        ax.imshow(shown, vmin=0, vmax=1, cmap="Blues")
        for i in range(3):
            for j in range(3):
                txt = "–" if np.isnan(props[i, j]) else f"{100 * props[i, j]:.0f}%"
                ax.text(j, i, txt, ha="center", va="center", fontsize=8,
                        color="white" if shown[i, j] > 0.6 else "black")
        total = counts.sum()
        overall = counts.sum(axis=0) / total if total else np.zeros(3)
        ax.set_xticks(range(3), [f"{c}\n{100 * o:.0f}%" for c, o in zip(names, overall,
                                                                           strict=True)])
        ax.set_yticks(range(3), names)
        ax.set_title(lab, fontsize=9)
        ax.set_xlabel("agent")
        if k % ncols == 0:
            ax.set_ylabel("human")
    fig.suptitle(title)
    fig.tight_layout()
    fig.text(0.01, -0.02, caption, fontsize=7, ha="left", va="top")
    return _png(fig)
