"""The open loop (Methods 4.2) on toy data with a deterministic stand-in predictor."""

from __future__ import annotations

import asyncio

import numpy as np
from openloop_helpers import heuristic_predict, make_dataset

from harness.openloop.rollout import (
    HORIZON,
    KeyframeBatch,
    OpenLoopData,
    Rollout,
    action_class,
    play_frame_agent,
    play_human,
    play_target_agent,
    recorded_action,
)
from harness.types import Decision


def _data(ds=None):
    ds = ds or make_dataset()
    st = ds.states()
    probs = np.concatenate([
        heuristic_predict(np.stack([st[ds.offsets[g] + np.clip(np.arange(f - 19, f + 1), 0, None)]
                                    for f in range(ds.n_frames[g])]))
        for g in range(len(ds))
    ])
    return OpenLoopData.prepare(ds, probs, v_mean=3.0, entropy_threshold=5.27,
                                opening_advantage=lambda role, *a: role == "veh")


def _kb(data, frames=30, n=12):
    games = np.arange(n)
    frame = np.minimum(frames, data.terminal[games] - 1)
    return KeyframeBatch(games, frame, games % 2 == 1, np.array(["con"] * n, dtype=object),
                         np.array([f"k{i}" for i in range(n)], dtype=object))


def test_replaying_the_human_reproduces_the_human_baseline():
    """A frame controller that presses the recorded keys must score exactly as the human."""
    data = _data()
    kb = _kb(data)

    def replay(state, t, role_is_veh, ctx):
        f = np.rint(t / data.config.dt).astype(int)
        return recorded_action(data, kb.game, f, role_is_veh)

    res, _ = play_frame_agent(data, kb, "replay", replay, heuristic_predict)
    human, _ = play_human(data, kb)
    np.testing.assert_allclose([r.collision_probability for r in res],
                               [h.collision_probability for h in human], atol=1e-12)
    np.testing.assert_allclose([r.first_passage_probability for r in res],
                               [h.first_passage_probability for h in human], atol=1e-12)


def test_hold_agent_keeps_its_speed_and_is_con():
    data = _data()
    kb = _kb(data)

    async def hold(req):
        return Decision(target_speed=req.current_speed)

    ro_speeds = []

    async def spy(req):
        ro_speeds.append((req.keyframe_id, req.decision_index, req.current_speed))
        return await hold(req)

    _, dec = asyncio.run(play_target_agent(data, kb, "hold", spy, heuristic_predict))
    assert all(d.agent_class == "con" for d in dec)
    by_kf: dict[str, list[float]] = {}
    for kf, _, v in ro_speeds:
        by_kf.setdefault(kf, []).append(v)
    for speeds in by_kf.values():
        assert np.allclose(speeds, speeds[0])


def test_target_tracking_lands_exactly_and_decisions_see_simulated_frames():
    data = _data()
    kb = _kb(data, frames=25)
    seen = []
    targets: dict[tuple[str, int], float] = {}

    async def go(req):
        seen.append(req)
        # reachable within 10 frames: veh 3.0 m/s^2 * 0.5 s = 1.5 m/s, ped 0.75 m/s
        tgt = min(req.current_speed + (0.5 if req.role == "veh" else 0.3),
                  6.0 if req.role == "veh" else 3.0)
        targets[(req.keyframe_id, req.decision_index)] = tgt
        return Decision(target_speed=tgt)

    asyncio.run(play_target_agent(data, kb, "up", go, heuristic_predict))
    later = [r for r in seen if r.decision_index == 1]
    assert later, "games should still run at +0.5 s"
    for r in later:
        own_v = r.context.frames[-1].veh_v if r.role == "veh" else r.context.frames[-1].ped_v
        assert own_v == targets[(r.keyframe_id, 0)]  # landed exactly, no overshoot
        assert len(r.context.frames) == 20
        assert r.context.frames[-1].frame == int(kb.frame[int(r.keyframe_id[1:])]) + 10


def test_snapshot_starts_with_recorded_frames_and_is_capped_at_20():
    data = _data()
    kb = _kb(data, frames=5)
    ro = Rollout(data, kb)
    ctx = ro.contexts([0])[0]
    assert len(ctx.frames) == 6  # frames 0..5: fewer than 20 at the opening
    st = data.states[data.dataset.offsets[0] + 5]
    assert ctx.frames[-1].ped_x == st[0] and ctx.frames[-1].veh_v == st[3]
    assert ctx.frames[0].t == 0.0
    assert all(f.svo_sum is not None and f.cum_entropy is not None for f in ctx.frames)
    assert ctx.opening_advantage == (ctx.role == "veh")


def test_window_after_the_end_is_one_hot_of_the_realised_outcome():
    data = _data()
    n = 12
    games = np.arange(n)
    kb = KeyframeBatch(games, np.maximum(data.terminal[games] - 30, 0), games % 2 == 1,
                       np.array(["acc"] * n, dtype=object),
                       np.array([f"k{i}" for i in range(n)], dtype=object))

    async def rush(req):
        return Decision(target_speed=6.0 if req.role == "veh" else 3.0)

    res, _ = asyncio.run(play_target_agent(data, kb, "rush", rush, heuristic_predict))
    ended = [r for r in res if r.outcome is not None]
    assert ended, "some rushed games should end inside the 2 s window"
    ro = Rollout(data, kb)
    for r in res:
        assert 0.0 <= r.collision_probability <= 1.0
        assert 0.0 <= r.first_passage_probability <= 1.0
    # re-play one ended game step by step and check the tail of its window is one-hot
    i = int(ended[0].keyframe_id[1:])
    target = np.where(kb.role_is_veh, 6.0, 3.0)
    for _ in range(4):
        ro.advance(target, 10, heuristic_predict)
    end = ro.ended_at[i]
    assert 1 <= end <= 40
    tail = ro.probs[i, end:]
    assert np.all((tail == 0) | (tail == 1)) and np.allclose(tail.sum(axis=1), 1)


def test_action_class_threshold():
    assert list(action_class([0.049, -0.049, 0.051, -0.2])) == ["con", "con", "acc", "dec"]


def test_horizon_is_two_seconds():
    assert HORIZON == 40
