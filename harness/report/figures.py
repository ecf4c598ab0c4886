"""Matplotlib figures of the HTML report (Agg backend, imported inside the functions).

* :func:`fig2_panel` — Fig. 2: half-violin + box of p̄C (upper 30 % of each condition's
  distribution, as in the paper) and p̄F (full distribution) per strategy of one model, with the
  human baseline; marks vs human above each condition.
* :func:`ablation_panel` — Fig. 5a: strategies in ablation order, adjacent-comparison marks.
* :func:`transition_panel` — Fig. S9: human → agent 3×3 transition heatmaps (row %).

Every ``*_panel`` function returns PNG bytes (its ``*_figure`` twin the matplotlib figure); the
caption/disclaimer is drawn into the figure too, wrapped to its width.

Legibility at a normal zoom (docs/reports.md "Figures"): a figure is drawn for
:data:`CSS_DPI` CSS pixels per inch and at most :data:`MAX_WIDTH_IN` inches wide, so the report
shows it unscaled in a 1280-px window; every text is at least :data:`MIN_FONT_PT` points, i.e.
``MIN_FONT_PT * CSS_DPI / 72`` >= 9 CSS px. The PNG has :data:`PNG_DPI` pixels per inch (crisp on
high-density screens).
"""

from __future__ import annotations

import io
import struct
import textwrap
from collections.abc import Sequence
from typing import Any

import numpy as np

from harness.stats.comparisons import ABLATION_LABELS, METRIC_LABELS, METRICS

#: Display order of strategies: the paper's Fig. 2 conditions, then the ablations.
STRATEGY_ORDER: tuple[str, ...] = ("base", "scot", "ra", "hsn", "a", "v", "p", "va", "pa", "pv")
STRATEGY_LABELS: dict[str, str] = {**ABLATION_LABELS, "scot": "SCoT", "ra": "RA"}
#: Share of each p̄C distribution drawn (Fig. 2 / Fig. 5a captions: "upper 30%").
PC_UPPER_SHARE = 0.30

#: CSS pixels per figure inch: the size at which the HTML report shows a figure (100 % zoom).
CSS_DPI = 100
#: Pixels per figure inch of the PNG (2x CSS_DPI: sharp on high-density screens).
PNG_DPI = 200
#: Widest figure (inches): MAX_WIDTH_IN * CSS_DPI = 1150 CSS px fit a 1280-px window with the
#: page margins, so no figure is scaled down.
MAX_WIDTH_IN = 11.5
#: Smallest font of any figure text (pt): 7 pt * 100 / 72 = 9.7 CSS px.
MIN_FONT_PT = 7.0
#: Font sizes (pt) used by the report figures.
FONT_PT = {"title": 12.0, "label": 10.5, "tick": 10.0, "mark": 10.0, "cell": 10.0,
           "text": 9.5, "caption": 8.0}


def wrap_label(text: str, width: int = 10) -> str:
    """A tick label on at most a few short lines: break after ``-`` or ``:`` / at spaces when
    longer than ``width`` characters (``robot-yielding`` -> ``robot-\\nyielding``,
    ``student:h1-2`` -> ``student:\\nh1-2``)."""
    if len(text) <= width:
        return text
    words = text.replace("-", "- ").replace(":", ": ").split(" ")
    lines: list[str] = []
    for w in words:
        if lines and len(lines[-1]) + len(w) <= width:
            lines[-1] += w if lines[-1].endswith(("-", ":")) else " " + w
        else:
            lines.append(w)
    return "\n".join(ln.rstrip() for ln in lines)


def add_caption(fig: Any, caption: str, *, color: str = "black") -> None:
    """Draw ``caption`` under everything already in ``fig``, wrapped to the figure's width
    (at :data:`FONT_PT` ``caption``)."""
    if not caption:
        return
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    w_in, h_in = fig.get_size_inches()
    boxes = [a.get_tightbbox(renderer) for a in fig.axes if a.get_visible()]
    bottom_px = min((b.y0 for b in boxes if b is not None), default=0.0)
    y = bottom_px / fig.dpi / h_in - 0.08 / h_in  # 0.08 in below the lowest artist
    pt = FONT_PT["caption"]
    chars = max(40, int(w_in * 72 / (0.58 * pt)))
    fig.text(0.01, y, textwrap.fill(caption, chars), fontsize=pt, ha="left", va="top",
             color=color)


def png_size_css(png: bytes) -> tuple[int, int]:
    """``(width, height)`` in CSS px at which the report shows a PNG made by :func:`_png`."""
    if png[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG")
    w, h = struct.unpack(">II", png[16:24])
    return round(w * CSS_DPI / PNG_DPI), round(h * CSS_DPI / PNG_DPI)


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
    fig.savefig(buf, format="png", dpi=PNG_DPI, bbox_inches="tight", pad_inches=0.08)
    plt.close(fig)
    return buf.getvalue()


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _style_axes(ax: Any) -> None:
    ax.tick_params(labelsize=FONT_PT["tick"])
    ax.title.set_fontsize(FONT_PT["label"] + 0.5)
    ax.xaxis.label.set_fontsize(FONT_PT["label"])
    ax.yaxis.label.set_fontsize(FONT_PT["label"])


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
    ax.set_xlim(-0.6, len(data) - 0.4)


def _metric_axis(ax: Any, m: str, conditions, colors) -> list[np.ndarray]:
    """One metric's half-violins (p̄C: upper 30 % of each distribution) with its title."""
    data = [np.asarray(c[2][m]) for c in conditions]
    if m == "collision_probability":
        data = [upper_share(d) for d in data]
        ax.set_title(f"{METRIC_LABELS[m]} (upper {int(PC_UPPER_SHARE * 100)}% shown)")
    else:
        ax.set_title(METRIC_LABELS[m])
    _half_violin_box(ax, data, colors)
    ax.set_xticklabels([wrap_label(c[1]) for c in conditions])
    ax.grid(axis="y", alpha=0.3)
    _style_axes(ax)
    return data


def fig2_figure(
    model: str,
    conditions: Sequence[tuple[str, str, dict[str, np.ndarray]]],
    marks: dict[tuple[str, str], str],
    caption: str,
) -> Any:
    """The matplotlib figure of :func:`fig2_panel`."""
    plt = _pyplot()
    n = len(conditions)
    if n <= 5:  # side by side
        width = min(MAX_WIDTH_IN, 2 * max(4.5, 1.0 * n) + 0.8)
        fig, axes = plt.subplots(1, 2, figsize=(width, 4.0))
    else:  # many conditions: p̄C above p̄F
        width = min(MAX_WIDTH_IN, max(6.5, 0.95 * n + 0.8))
        fig, axes = plt.subplots(2, 1, figsize=(width, 7.6))
    palette = plt.get_cmap("tab10")
    colors = ["#9e9e9e"] + [palette(i % 10) for i in range(n - 1)]
    for ax, m in zip(axes, METRICS, strict=True):
        data = _metric_axis(ax, m, conditions, colors)
        top = max((float(np.max(d)) for d in data if d.size), default=1.0)
        bottom = min((float(np.min(d)) for d in data if d.size), default=0.0)
        span = max(top - bottom, 1e-6)
        for i, (agent, _, _) in enumerate(conditions):
            mk = marks.get((agent, m), "")
            if mk:
                ax.text(i, top + 0.04 * span, mk, ha="center", va="bottom",
                        fontsize=FONT_PT["mark"])
        ax.set_ylim(bottom - 0.02 * span, top + 0.17 * span)
    fig.suptitle(model, fontsize=FONT_PT["title"])
    fig.tight_layout()
    add_caption(fig, caption)
    return fig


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
    return _png(fig2_figure(model, conditions, marks, caption))


def ablation_figure(
    model: str,
    conditions: Sequence[tuple[str, str, dict[str, np.ndarray]]],
    edge_marks: Sequence[tuple[str, str, str, str]],
    caption: str,
) -> Any:
    """The matplotlib figure of :func:`ablation_panel`."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(MAX_WIDTH_IN - 0.5, 4.2),
                             gridspec_kw={"width_ratios": [3.2, 3.2, 2.3]})
    colors = [plt.get_cmap("viridis")(i / max(1, len(conditions) - 1))
              for i in range(len(conditions))]
    for ax, m in zip(axes[:2], METRICS, strict=True):
        _metric_axis(ax, m, conditions, colors)
    axes[2].axis("off")
    # one line per adjacent pair, both metrics side by side (Fig. 5a's marks, right vs left)
    by_edge: dict[tuple[str, str], dict[str, str]] = {}
    for left, right, m, mk in edge_marks:
        by_edge.setdefault((left, right), {})[m] = mk
    w = max((len(a) for a, _ in by_edge), default=4)
    v = max((len(b) for _, b in by_edge), default=4)
    head = f"{'':{w + v + 3}}  {METRIC_LABELS[METRICS[0]]:<6}{METRIC_LABELS[METRICS[1]]}"
    lines = [head] + [
        f"{a:>{w}} → {b:<{v}}  {ms.get(METRICS[0], ''):<6}{ms.get(METRICS[1], '')}"
        for (a, b), ms in by_edge.items()]
    axes[2].set_title("right vs left", fontsize=FONT_PT["label"])
    axes[2].text(0.0, 1.0, "\n".join(lines), va="top", ha="left", fontsize=FONT_PT["text"],
                 family="monospace", transform=axes[2].transAxes, linespacing=1.35)
    fig.suptitle(f"{model}: ablation of the three principles", fontsize=FONT_PT["title"])
    fig.tight_layout()
    add_caption(fig, caption)
    return fig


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
    return _png(ablation_figure(model, conditions, edge_marks, caption))


def transition_figure(
    title: str,
    panels: Sequence[tuple[str, np.ndarray, np.ndarray]],
    caption: str,
) -> Any:
    """The matplotlib figure of :func:`transition_panel`."""
    plt = _pyplot()
    n = max(1, len(panels))
    ncols = min(n, 4)
    nrows = -(-n // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(2.6 * ncols + 0.7, 3.0 * nrows),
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
                ax.text(j, i, txt, ha="center", va="center", fontsize=FONT_PT["cell"],
                        color="white" if shown[i, j] > 0.6 else "black")
        total = counts.sum()
        overall = counts.sum(axis=0) / total if total else np.zeros(3)
        ax.set_xticks(range(3), [f"{c}\n{100 * o:.0f}%" for c, o in zip(names, overall,
                                                                          strict=True)])
        ax.set_yticks(range(3), names)
        ax.set_title(lab)
        ax.set_xlabel("agent")
        if k % ncols == 0:
            ax.set_ylabel("human")
        _style_axes(ax)
    fig.suptitle(title, fontsize=FONT_PT["title"])
    fig.tight_layout()
    add_caption(fig, caption)
    return fig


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
    return _png(transition_figure(title, panels, caption))
