"""Leaderboard contents and the ranking rule."""

from __future__ import annotations

import math

import pytest

from harness.report import COLUMNS, build_leaderboard, rank_rows
from harness.report.leaderboard import LeaderboardRow


def test_rows_and_fields(board):
    rows = {r.agent: r for r in board.rows}
    assert len(rows) == 3 + 10 + 2
    h = rows["human"]
    assert h.p_c_diff is None and h.p_c_mark == "" and h.calls is None
    assert h.acc is not None  # shares of the recorded humans at the decision points
    b = rows["m1/base"]
    assert b.p_c_diff > 0 and b.p_c_mark == "***↑"
    assert b.n_keyframes == 60 and b.n_paired == 60
    assert b.p_c_ci_low < b.p_c < b.p_c_ci_high
    assert b.calls == 120 and b.tokens == 120 * 103
    assert b.cost_usd == pytest.approx(120e-4)
    assert b.latency_p50_s <= b.latency_p95_s
    assert 0 <= b.violation_rate <= 1
    assert b.acc + b.con + b.dec == pytest.approx(1.0)
    assert rows["m1/ra"].p_f_mark == "***↓"
    assert rows["hold"].calls is None and rows["hold"].model is None
    assert board.run_info["n_keyframes"] == 60


def test_ranking_rule(board):
    tiers = {r.agent: r.tier for r in board.rows}
    # significantly lower p̄F than human -> tier 2, however safe
    assert tiers["m1/ra"] == 2 and tiers["robot-yielding"] == 2
    assert tiers["human"] == 1 and tiers["m1/hsn"] == 1
    ranked = [r.agent for r in board.rows]
    assert ranked.index("m1/hsn") < ranked.index("m1/ra")
    t1 = [r for r in board.rows if r.tier == 1]
    assert [r.p_c for r in t1] == sorted(r.p_c for r in t1)
    assert [r.rank for r in board.rows] == list(range(1, len(board.rows) + 1))
    assert all(r.tier == 1 for r in board.rows[: len(t1)])


def _row(agent, pc, pf, pf_diff, pf_p):
    nan = math.nan
    return LeaderboardRow(
        rank=0, agent=agent, model=None, strategy=None, n_keyframes=1, n_paired=1, p_c=pc,
        p_c_ci_low=nan, p_c_ci_high=nan, p_c_diff=None, p_c_diff_ci_low=None,
        p_c_diff_ci_high=None, p_c_p=None, p_c_effect=None, p_c_mark="", p_f=pf,
        p_f_ci_low=nan, p_f_ci_high=nan, p_f_diff=pf_diff, p_f_diff_ci_low=None,
        p_f_diff_ci_high=None, p_f_p=pf_p, p_f_effect=None, p_f_mark="", acc=None, con=None,
        dec=None, n_decisions=0, violation_rate=None, calls=None, tokens=None, cost_usd=None,
        latency_p50_s=None, latency_p95_s=None)


def test_ranking_rule_hand_example():
    rows = [
        _row("human", 0.05, 0.5, None, None),
        _row("timid", 0.01, 0.2, -0.3, 0.001),   # safest, but p̄F significantly below
        _row("bold", 0.04, 0.7, 0.2, 0.001),     # p̄F significantly above: fine
        _row("same", 0.03, 0.49, -0.01, 0.4),    # p̄F not significantly different
        _row("tie", 0.03, 0.52, 0.02, 0.3),      # same p̄C as 'same', higher p̄F first
        _row("untested", 0.0, 0.5, None, None),
    ]
    order = [r.agent for r in rank_rows(rows, "human")]
    assert order == ["tie", "same", "bold", "human", "untested", "timid"]


def test_sort_any_column(board):
    by_cost = board.sorted_by("cost_usd")
    costs = [r.cost_usd for r in by_cost if r.cost_usd is not None]
    assert costs == sorted(costs)
    assert by_cost[-1].cost_usd is None  # reference agents last
    assert [r.p_f for r in board.sorted_by("p_f")] == sorted((r.p_f for r in board.rows),
                                                             reverse=True)
    with pytest.raises(ValueError, match="unknown sort column"):
        board.sorted_by("nope")
    assert "p_c" in COLUMNS and "latency_p95_s" in COLUMNS


def test_ablation_edges_in_board(board):
    m1 = board.ablation["m1"]
    edges = {(c.reference, c.condition) for c in m1}
    assert len(edges) == 12 and len(m1) == 24
    m2 = board.ablation.get("m2", [])
    assert m2 == []  # base and hsn are not adjacent
    base_a = next(c for c in m1 if c.condition == "m1/a" and c.metric == "collision_probability")
    assert base_a.diff < 0 and base_a.arrow == "↓"


def test_transitions_present_for_agents(board):
    tm = board.transitions["m1/hsn"]
    assert tm.counts.sum() == 60  # one keyframe decision per keyframe (Fig. S9 reference)
    assert "human" not in board.transitions


def test_holm_and_unpaired_options(run):
    results, decisions = run
    plain = build_leaderboard(results, decisions, n_resamples=500, n_boot=0, ablation=False)
    holm = build_leaderboard(results, decisions, n_resamples=500, n_boot=0, ablation=False,
                             holm=True)
    p1 = {r.agent: r.p_c_p for r in plain.rows}
    for r in holm.rows:
        if r.p_c_p is not None:
            assert r.p_c_p >= p1[r.agent]
    un = build_leaderboard(results, decisions, n_resamples=500, n_boot=0, ablation=False,
                           paired=False)
    assert not un.paired and all(r.n_paired is None for r in un.rows)


def test_empty_and_missing_baseline():
    with pytest.raises(ValueError, match="no keyframe results"):
        build_leaderboard([], [])
