"""The human reference of Fig. S9 / Supp. Note 4 (docs/decisions.md "Fig. S9 reference"): the
recorded decisions at the keyframes, balanced 1:1:1 by the sampling of Methods 4.2, and the
model's decision at the same keyframes; the later decision points of the window (where the state
is the agent's own, not the human's) are not pooled in."""

from __future__ import annotations

import numpy as np
import pytest

from harness.stats.behaviour import CLASSES, keyframe_decisions, transition_matrix
from harness.types import DecisionRecord, KeyframeResult

N = 30  # keyframes: 10 acc, 10 con, 10 dec (1:1:1)
LATER = ("con", "con", "acc")  # the human's recorded classes at decisions 1-3: mostly Con


def _human_class(k: int, j: int) -> str:
    return CLASSES[k % 3] if j == 0 else LATER[j - 1]


def _run():
    results, decisions = [], []
    for agent, model in (("human", None), ("m/base", "m")):
        for k in range(N):
            results.append(KeyframeResult(agent, model, "base" if model else None, f"k{k}",
                                          f"g{k}", 50, "ped", CLASSES[k % 3], 0.1, 0.5))
            for j in range(4):
                hc = _human_class(k, j)
                # the model: at the keyframe Acc for every Acc/Con point and Dec for Dec;
                # later always Dec
                ac = hc if agent == "human" else ("dec" if j or hc == "dec" else "acc")
                decisions.append(DecisionRecord(
                    agent=agent, keyframe_id=f"k{k}", decision_index=j, role="ped",
                    current_speed=1.0, target_speed=1.0, human_class=hc, agent_class=ac))
    return results, decisions


@pytest.fixture(scope="module")
def board():
    from harness.report import build_leaderboard

    results, decisions = _run()
    return build_leaderboard(results, decisions, n_resamples=200, n_boot=20, ablation=False)


def test_the_human_reference_is_the_balanced_keyframe_decision(board):
    # pooled over the four points it would be acc 20/120 + 10/120 ..., not 1/3 each
    assert board.human_shares == pytest.approx({"acc": 1 / 3, "con": 1 / 3, "dec": 1 / 3})
    human = next(r for r in board.rows if r.agent == "human")
    assert (human.acc, human.con, human.dec) == pytest.approx((1 / 3, 1 / 3, 1 / 3))


def test_the_human_reference_without_a_human_agent_counts_each_keyframe_once():
    from harness.report.leaderboard import _human_shares

    _, decisions = _run()
    model_only = [d for d in decisions if d.agent != "human"]
    shares = _human_shares(model_only, "human", {})
    assert shares == pytest.approx({"acc": 1 / 3, "con": 1 / 3, "dec": 1 / 3})


def test_transitions_and_model_shares_use_the_keyframe_decision(board):
    tm = board.transitions["m/base"]
    # independent count: rows = human class at the keyframe, columns = the model's there
    expected = np.array([[10, 0, 0], [10, 0, 0], [0, 0, 10]])
    np.testing.assert_array_equal(tm.counts, expected)
    np.testing.assert_allclose(tm.proportions, [[1, 0, 0], [1, 0, 0], [0, 0, 1]])
    row = next(r for r in board.rows if r.agent == "m/base")
    assert (row.acc, row.con, row.dec) == pytest.approx((2 / 3, 0.0, 1 / 3))
    assert row.n_decisions == 4 * N  # violations and usage still count every decision


def test_keyframe_decisions_filter():
    _, decisions = _run()
    kd = keyframe_decisions(decisions)
    assert len(kd) == 2 * N and {d.decision_index for d in kd} == {0}
    assert transition_matrix(kd).counts.sum() == 2 * N
