"""The HTML reports are legible at a normal zoom (issue 14 "HTML report"): structural checks,
not pixels. The title holds no full hash; every figure is shown unscaled in a 1280-px window
(its CSS width fits) and every text in it is at least 9 CSS px; tick labels do not overlap
(Fig. 2's reference agents), nor do the marks. Checked on the matplotlib figures themselves.
"""

from __future__ import annotations

import itertools
import re

import numpy as np
import pytest

from harness.report import build_leaderboard
from harness.report.figures import (
    CSS_DPI,
    MAX_WIDTH_IN,
    ablation_figure,
    fig2_figure,
    label,
    png_size_css,
    transition_figure,
)
from harness.stats.comparisons import ABLATION_LABELS, ABLATION_ORDER

#: A browser window at 100 % zoom minus the page margins (2 x 2 em) and a scroll bar.
PAGE_PX = 1280 - 64 - 17
MIN_PX = 9.0
HASH = "21f1253cc3eeb0b802a3c735b912e1e376692e954aec889ef7e9d8c19abef98b"
CAPTION = ("data set: synthetic human-human (seed 0) (the games of the demo keyframes) · "
           "(synthetic human-proxy) · hash 21f1253cc3ee · 48 keyframes · run x — SYNTHETIC "
           "DATA: these figures come from synthetic human-proxy data (a simulated participant "
           "population), not from the paper's human recordings.")
REFS = ("human", "robot-yielding", "robot-neutral", "hold", "robot-aggressive")


def _check_legible(fig, name: str) -> None:
    from matplotlib.text import Text

    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    width_css = fig.get_tightbbox(r).width * CSS_DPI
    assert width_css <= min(PAGE_PX, (MAX_WIDTH_IN + 0.2) * CSS_DPI), (name, width_css)
    small = [(t.get_text()[:30], t.get_fontsize()) for t in fig.findobj(Text)
             if t.get_visible() and t.get_text().strip()
             and t.get_fontsize() * CSS_DPI / 72 < MIN_PX]
    assert not small, (name, small)
    for ax in fig.axes:
        if not ax.get_visible() or not ax.axison:
            continue
        labels = [t for t in ax.get_xticklabels() if t.get_visible() and t.get_text().strip()]
        boxes = [t.get_window_extent(r) for t in labels]
        for (a, ta), (b, tb) in itertools.combinations(zip(boxes, labels, strict=True), 2):
            assert not a.overlaps(b), (name, ta.get_text(), tb.get_text())
        marks = [t for t in ax.texts if t.get_visible() and t.get_text().strip()]
        mboxes = [t.get_window_extent(r) for t in marks]
        for (a, ta), (b, tb) in itertools.combinations(zip(mboxes, marks, strict=True), 2):
            assert not a.overlaps(b), (name, ta.get_text(), tb.get_text())


def _scores(n: int, rng) -> dict[str, np.ndarray]:
    return {"collision_probability": rng.beta(0.5, 6, n),
            "first_passage_probability": rng.beta(2, 2, n)}


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(0)


def test_fig2_reference_agents_labels_do_not_overlap(rng):
    import matplotlib.pyplot as plt

    conds = [(a, label(None, a), _scores(48, rng)) for a in REFS]
    marks = {(a, m): "***↑" for a in REFS[1:] for m in ("collision_probability",
                                                        "first_passage_probability")}
    fig = fig2_figure("reference agents", conds, marks, CAPTION)
    _check_legible(fig, "Fig. 2 reference agents")
    plt.close(fig)


@pytest.mark.parametrize("n", [5, 10, 11])
def test_fig2_many_strategies(rng, n):
    import matplotlib.pyplot as plt

    strategies = ["base", "scot", "ra", "hsn", "a", "v", "p", "va", "pa", "pv"][:n - 1]
    conds = [("human", "Hum.", _scores(48, rng))]
    conds += [(f"m/{s}", label(s, f"m/{s}"), _scores(48, rng)) for s in strategies]
    marks = {(c[0], m): "**↓" for c in conds[1:] for m in ("collision_probability",
                                                          "first_passage_probability")}
    fig = fig2_figure("mock-assertive", conds, marks, CAPTION)
    _check_legible(fig, f"Fig. 2 with {n} conditions")
    plt.close(fig)


def test_fig5a_comparison_text_is_legible(rng):
    import matplotlib.pyplot as plt

    conds = [(s, ABLATION_LABELS[s], _scores(48, rng)) for s in ABLATION_ORDER]
    edges = [(ABLATION_LABELS[a], ABLATION_LABELS[b], m, "n.s.")
             for a, b in (("base", "a"), ("base", "v"), ("base", "p"), ("a", "va"), ("v", "va"),
                          ("a", "pa"), ("p", "pa"), ("v", "pv"), ("p", "pv"), ("va", "hsn"),
                          ("pa", "hsn"), ("pv", "hsn"))
             for m in ("collision_probability", "first_passage_probability")]
    fig = ablation_figure("mock-assertive", conds, edges, CAPTION)
    _check_legible(fig, "Fig. 5a")
    text = "\n".join(t.get_text() for t in fig.axes[2].texts)
    assert text.count("→") == 12  # every adjacent pair, both metrics on its line
    plt.close(fig)


@pytest.mark.parametrize("n", [1, 4, 10])
def test_fig_s9_cells_are_legible(rng, n):
    import matplotlib.pyplot as plt

    panels = []
    for i in range(n):
        counts = rng.integers(0, 40, (3, 3))
        panels.append((f"strategy {i}", counts / counts.sum(axis=1, keepdims=True), counts))
    fig = transition_figure("mock-cautious", panels, CAPTION)
    _check_legible(fig, f"Fig. S9 with {n} panels")
    plt.close(fig)


def _closed_loop_report(k: int, rng):
    from harness.report.closedloop import build_report

    names = [f"policy-number-{i}" if i % 2 else f"p{i}" for i in range(k)]
    ped, veh = [], []
    for a in names:
        for b in names:
            ped += [a] * 20
            veh += [b] * 20
    n = len(ped)
    outcome = rng.choice(np.array(["ped_first", "veh_first", "collision"]), n)
    return build_report("Round-robin tournament (Methods 4.4)",
                        "Closed-loop games between policies in simulation; synthetic.",
                        {"games": n}, names, np.array(ped), np.array(veh),
                        rng.normal(40, 30, n), rng.normal(40, 30, n), outcome)


@pytest.mark.parametrize("k", [4, 10])
def test_closed_loop_figures_are_legible(rng, k):
    import matplotlib.pyplot as plt

    from harness.report.closedloop import bars_plot, joint_plot, self_play_plot

    rep = _closed_loop_report(k, rng)
    for name, fig in (("bars", bars_plot(rep)), ("joint", joint_plot(rep.joint, rep.disclaimer)),
                      ("self-play", self_play_plot(rep.self_play, rep.disclaimer))):
        _check_legible(fig, f"closed-loop {name} ({k} policies)")
        plt.close(fig)


@pytest.fixture(scope="module")
def report_html(run_factory):
    from harness.report.html import to_html

    results, decisions = run_factory(n=24)
    lb = build_leaderboard(results, decisions, n_resamples=200, n_boot=20,
                           run_info={"data_name": "synthetic human-human (seed 0)",
                                     "synthetic": True, "data_hash": HASH, "run_id": "run-1"})
    return to_html(lb)


def test_title_has_no_full_hash(report_html):
    title = re.search(r"<title>(.*?)</title>", report_html, re.S).group(1)
    h1 = re.search(r"<h1>(.*?)</h1>", report_html, re.S).group(1)
    for t in (title, h1):
        assert not re.search(r"[0-9a-f]{20,}", t), t
        assert len(t) <= 100 and "synthetic human-human (seed 0)" in t
    assert HASH not in report_html  # 12 digits name the data; the full hash is in the JSON
    assert HASH[:12] in report_html


def test_every_figure_is_shown_at_its_natural_size(report_html):
    import base64

    imgs = re.findall(r'<img alt="[^"]*" width=(\d+) height=(\d+) '
                      r'src="data:image/png;base64,([^"]+)">', report_html)
    assert len(imgs) >= 5 and len(imgs) == report_html.count("<img ")
    for w, h, b64 in imgs:
        assert (int(w), int(h)) == png_size_css(base64.b64decode(b64))
        assert int(w) <= PAGE_PX  # never scaled down in a 1280-px window
    assert "overflow-wrap:anywhere" in report_html  # no word runs off the page


def test_s13_bars_draw_the_ranking_without_self_play(rng):
    """Figs. 4b/S13 rank the games between different policies: the pairwise figure's dark
    bars are each policy's mean self-score over its non-self-play seats, recomputed here
    from the columns, in that order (the with-self-play figure keeps every seat)."""
    import matplotlib.pyplot as plt

    from harness.report.closedloop import bars_plot, build_report

    names = [f"p{i}" for i in range(4)]
    ped, veh = [], []
    for a in names:
        for b in names:
            ped += [a] * 15
            veh += [b] * 15
    ped, veh = np.array(ped), np.array(veh)
    ps, vs = rng.normal(40, 30, ped.size), rng.normal(40, 30, ped.size)
    ps[ped == veh] += 200.0  # self-play would dominate the ranking if it were counted
    outcome = rng.choice(np.array(["ped_first", "veh_first", "collision"]), ped.size)
    rep = build_report("T", "synthetic", {}, names, ped, veh, ps, vs, outcome)
    other = ped != veh
    want = {n: np.concatenate([ps[other & (ped == n)], vs[other & (veh == n)]]).mean()
            for n in names}
    order = sorted(names, key=lambda n: -want[n])
    for pairwise, expect in ((True, [want[n] for n in order]), (False, None)):
        fig = bars_plot(rep, pairwise=pairwise)
        ax = fig.axes[0]
        labels = [t.get_text() for t in ax.get_xticklabels()]
        dark = [p.get_height() for p in ax.patches][len(names):2 * len(names)]
        if pairwise:
            assert labels == order
            assert np.allclose(dark, expect)
            assert "without self-play" in ax.get_title()
        else:
            assert "with self-play" in ax.get_title()
            assert not np.allclose(dark, [want[n] for n in labels])
        plt.close(fig)
