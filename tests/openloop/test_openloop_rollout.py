"""The open loop (Methods 4.2) on toy data with a deterministic stand-in predictor."""

from __future__ import annotations

import asyncio

import numpy as np
from openloop_helpers import FnPolicy, heuristic_predict, make_data

from harness.game.episode import play
from harness.openloop.rollout import (
    PAPER_CADENCE,
    KeyframeBatch,
    action_class,
    keyframe_context,
    keyframe_games,
    play_human,
    play_keyframes,
)
from harness.policies import HoldPolicy, ReplayPolicy
from harness.policies.llm import observation_contexts


def _kb(data, frames=30, n=12):
    games = np.arange(n)
    frame = np.minimum(frames, data.terminal[games] - 1)
    return KeyframeBatch(games, frame, games % 2 == 1, np.array(["con"] * n, dtype=object),
                         np.array([f"k{i}" for i in range(n)], dtype=object))


class _SimulatedReplay(ReplayPolicy):
    reproduces_recording = False  # force the simulation path


def test_replaying_the_human_reproduces_the_human_baseline():
    """Replaying the recorded keys through the simulation must score exactly as the human."""
    data = make_data()
    kb = _kb(data)
    res, _ = asyncio.run(play_keyframes(data, kb, _SimulatedReplay(data.dataset),
                                        heuristic_predict, agent="replay"))
    human, _ = play_human(data, kb)
    np.testing.assert_allclose([r.collision_probability for r in res],
                               [h.collision_probability for h in human], atol=1e-12)
    np.testing.assert_allclose([r.first_passage_probability for r in res],
                               [h.first_passage_probability for h in human], atol=1e-12)


def test_hold_agent_keeps_its_speed_and_is_con():
    data = make_data()
    kb = _kb(data)
    _, dec = asyncio.run(play_keyframes(data, kb, HoldPolicy(), heuristic_predict))
    assert dec and all(d.agent_class == "con" for d in dec)
    by_kf: dict[str, list[float]] = {}
    for d in dec:
        by_kf.setdefault(d.keyframe_id, []).append(d.current_speed)
        assert d.target_speed == d.current_speed
    for speeds in by_kf.values():
        assert np.allclose(speeds, speeds[0])
    assert {d.decision_index for d in dec} == {0, 1, 2, 3}


def test_target_tracking_lands_exactly_and_decisions_see_simulated_frames():
    data = make_data()
    kb = _kb(data, frames=25)
    seen = []

    def go(obs, seats):
        ctxs = observation_contexts(obs, seats, np.nonzero(obs.running)[0], v_mean=3.0,
                                    entropy_threshold=5.27, opening_advantage=lambda *a: False)
        seen.append((obs.step, np.nonzero(obs.running)[0], ctxs))
        # reachable within 10 frames: veh 3.0 m/s^2 * 0.5 s = 1.5 m/s, ped 0.75 m/s
        up = np.where(seats.role_is_veh, 0.5, 0.3)
        return np.minimum(obs.current_speed + up, np.where(seats.role_is_veh, 6.0, 3.0))

    asyncio.run(play_keyframes(data, kb, FnPolicy(go, needs_outcomes=True), heuristic_predict))
    first = {int(i): c for i, c in zip(seen[0][1], seen[0][2], strict=True)}
    later = [(int(i), c) for i, c in zip(seen[1][1], seen[1][2], strict=True)]
    assert seen[1][0] == 10 and later, "games should still run at +0.5 s"
    for i, ctx in later:
        f0 = first[i].frames[-1]
        own0 = f0.veh_v if ctx.role == "veh" else f0.ped_v
        own = ctx.frames[-1].veh_v if ctx.role == "veh" else ctx.frames[-1].ped_v
        tgt = min(own0 + (0.5 if ctx.role == "veh" else 0.3), 6.0 if ctx.role == "veh" else 3.0)
        assert own == tgt  # landed exactly, no overshoot
        assert len(ctx.frames) == 20
        assert ctx.frames[-1].frame == int(kb.frame[i]) + 10
        assert all(f.cum_entropy is not None for f in ctx.frames)


def test_snapshot_starts_with_recorded_frames_and_is_capped_at_20():
    data = make_data()
    kb = _kb(data, frames=5)
    ctx = keyframe_context(data, kb, 0)
    assert len(ctx.frames) == 6  # frames 0..5: fewer than 20 at the opening
    st = data.states[data.dataset.offsets[0] + 5]
    assert ctx.frames[-1].ped_x == st[0] and ctx.frames[-1].veh_v == st[3]
    assert ctx.frames[0].t == 0.0
    assert all(f.svo_sum is not None and f.cum_entropy is not None for f in ctx.frames)
    assert ctx.opening_advantage == (ctx.role == "veh")
    # recorded frames before the keyframe carry the recording's cumulative entropy
    rec = data.cum_entropy[data.dataset.offsets[0] + np.arange(5)]
    assert [f.cum_entropy for f in ctx.frames[:5]] == list(rec)


def test_window_after_the_end_is_one_hot_of_the_realised_outcome():
    data = make_data()
    n = 12
    games = np.arange(n)
    kb = KeyframeBatch(games, np.maximum(data.terminal[games] - 30, 0), games % 2 == 1,
                       np.array(["acc"] * n, dtype=object),
                       np.array([f"k{i}" for i in range(n)], dtype=object))
    rush = FnPolicy(lambda obs, seats: np.where(seats.role_is_veh, 6.0, 3.0))
    res, _ = asyncio.run(play_keyframes(data, kb, rush, heuristic_predict))
    ended = [r for r in res if r.outcome is not None]
    assert ended, "some rushed games should end inside the 2 s window"
    for r in res:
        assert 0.0 <= r.collision_probability <= 1.0
        assert 0.0 <= r.first_passage_probability <= 1.0
    # the same games through the loop directly: the tail of an ended window is one-hot
    from harness.game.episode import Assignment

    batch = keyframe_games(data, kb)
    seats = [Assignment(rush, games, kb.role_is_veh.copy()),
             Assignment(ReplayPolicy(data.dataset), games, ~kb.role_is_veh)]
    ep = asyncio.run(play(batch, seats, horizon=40, predictor=heuristic_predict,
                          keep_probs=True))
    i = int(ended[0].keyframe_id[1:])
    end = ep.end_step[i]
    assert 1 <= end <= 40
    tail = ep.probs[i, end:]
    assert np.all((tail == 0) | (tail == 1)) and np.allclose(tail.sum(axis=1), 1)
    assert ep.probs.shape == (n, 40 + 1, 3)


def test_action_class_threshold():
    assert list(action_class([0.049, -0.049, 0.051, -0.2])) == ["con", "con", "acc", "dec"]


def test_the_paper_cadence_is_four_decisions_in_two_seconds():
    """Methods 4.2: decisions at +0, +0.5, +1.0, +1.5 s; the 2 s (40 frames) after scored."""
    c = PAPER_CADENCE
    assert (c.decision_interval, c.horizon, c.n_decisions) == (10, 40, 4)
    assert [s for s in range(60) if c.decides_at(s)] == [0, 10, 20, 30]
