"""Re-simulating an agent from its decision log reproduces what it played."""

from __future__ import annotations

import asyncio

import numpy as np
from openloop_helpers import heuristic_predict, make_data

from harness.openloop.replay import LoggedDecisions, keyframe_trajectories
from harness.openloop.rollout import KeyframeBatch, play_keyframes
from harness.policies import HoldPolicy


def _kb(data, n=10):
    games = np.arange(n)
    frame = np.minimum(25, data.terminal[games] - 1)
    return KeyframeBatch(games, frame, games % 2 == 0, np.array(["con"] * n, dtype=object),
                         np.array([f"k{i}" for i in range(n)], dtype=object))


def test_logged_decisions_replay_the_same_frames():
    data = make_data()
    kb = _kb(data)
    # a decision log: speed up at +0, slow down at +1.0 s
    rng = np.random.default_rng(1)
    log = {}
    for i in range(len(kb)):
        for d in range(4):
            log[(f"k{i}", d)] = None if d == 1 else float(rng.uniform(0, 3.0))
    pol = LoggedDecisions(log, "agent")
    res, dec = asyncio.run(play_keyframes(data, kb, pol, heuristic_predict))
    tr = keyframe_trajectories(data, kb, pol)
    assert tr.states.shape == (len(kb), 60, 4)
    # the recorded window ends at the keyframe's state
    np.testing.assert_array_equal(tr.states[:, 19],
                                  data.states[data.dataset.offsets[kb.game] + kb.frame])
    # the logged speeds at the decision points are what the agent saw
    for d in dec:
        i = int(d.keyframe_id[1:])
        own = 3 if kb.role_is_veh[i] else 1
        assert tr.states[i, 19 + 10 * d.decision_index, own] == d.current_speed
    assert [r.outcome is not None for r in res] == list(tr.end_step >= 0)


def test_hold_trajectory_keeps_the_speed():
    data = make_data()
    kb = _kb(data)
    tr = keyframe_trajectories(data, kb, HoldPolicy())
    own = np.where(kb.role_is_veh, 3, 1)
    v = tr.states[np.arange(len(kb)), :, own]
    assert np.allclose(v[:, 19:], v[:, 19:20])
