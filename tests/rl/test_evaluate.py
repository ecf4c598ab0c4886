"""The seed evaluation of docs/rl.md: training summaries, games against reference opponents,
the HSN reward's terms per episode."""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness.rl.evaluate import episode_terms, play_against, training_summary, welch
from harness.rl.metrics import COLUMNS


def test_training_summary_averages_the_last_updates_skipping_empty_cells(tmp_path):
    lines = [",".join(COLUMNS)]
    for u in range(1, 6):  # score empty in update 5 (no episode ended)
        score = "" if u == 5 else str(10.0 * u)
        lines.append(f"{u},{256 * u},{0.1 * u},{80 + u},{5 + u},{score},{u % 2},2,0.01,{u}")
    (tmp_path / "training.csv").write_text("\n".join(lines) + "\n")
    s = training_summary(tmp_path, last=3)  # updates 3, 4, 5
    assert s["collision_probability"] == pytest.approx((0.3 + 0.4 + 0.5) / 3)
    assert s["svo_sum"] == pytest.approx(84.0) and s["cum_entropy"] == pytest.approx(9.0)
    assert s["score"] == pytest.approx(35.0)  # (30 + 40) / 2
    assert s["collision_share"] == pytest.approx(2 / 3)
    assert s["timesteps"] == 1280 and s["updates"] == 5
    with pytest.raises(FileNotFoundError, match="no training.csv"):
        training_summary(tmp_path / "nothing")


def test_episode_terms_add_up_to_the_hsn_return_and_the_terminal_is_beta_score():
    rows = episode_terms(lambda obs: 1, ["robot-yielding", "hold"], episodes=3)
    assert len(rows) == 3
    for r in rows:
        parts = sum(v for k, v in r.items() if k in (
            "terminal", "progress", "action_cost", "switch_cost", "utility_increment",
            "collision_probability", "welfare_increment", "entropy_penalty", "svo_penalty"))
        assert parts == pytest.approx(r["hsn_return"], abs=1e-9)
        assert r["terminal"] == pytest.approx(0.020 * r["score"])  # Table S9: beta = 0.020
        assert r["opponent"] in ("robot-yielding", "hold") and r["collision"] in (0.0, 1.0)
        # the entropy penalty only grows with a lower E_0 (5.27 < the model's 5.99)
        assert r["entropy_penalty_alt_e0"] <= r["entropy_penalty"] <= 0.0


def test_play_against_holds_one_slot_per_game_in_both_roles():
    g = play_against("hold", ["robot-yielding", "robot-aggressive"], games=3)
    assert g.self_score.size == 12 and list(g.opponent[:6]) == ["robot-yielding"] * 6
    by = g.by_opponent()
    assert set(by) == {"robot-yielding", "robot-aggressive"}
    assert by["robot-yielding"]["self"] == pytest.approx(g.self_score[:6].mean())


def test_welch_matches_a_hand_computation():
    x, y = np.array([1.0, 2.0, 3.0, 4.0]), np.array([2.0, 4.0, 6.0])
    vx, vy = x.var(ddof=1) / x.size, y.var(ddof=1) / y.size
    t, p = welch(x, y)
    assert t == pytest.approx((x.mean() - y.mean()) / math.sqrt(vx + vy))
    assert 0.0 < p < 1.0
    assert all(math.isnan(v) for v in welch([1.0], [2.0, 3.0]))
