"""The closed-loop controller of Supp. Note 5.5: deadband tracking that neither chatters nor
stalls (docs/decisions.md, "Distillation")."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from harness.game import ACC, DEC, DEFAULT_CONFIG, HOLD, random_conditions
from harness.game.episode import Assignment, Episode, GameBatch
from harness.policies import HoldPolicy
from harness.policies.student import (
    ControllerParams,
    StudentPolicy,
    adoptable,
    deadband_action,
)

CFG = DEFAULT_CONFIG


def _role(veh: bool):
    return CFG.veh if veh else CFG.ped


def _track(veh: bool, v0: float, target: float, frames: int = 80):
    """Track a fixed target with the deadband rule under the game's kinematics (Table S2)."""
    r = _role(veh)
    db = 0.025 * r.v_max
    v = v0
    acts, speeds = [], []
    for _ in range(frames):
        a = int(deadband_action(v, target, db, r.v_min, r.v_max))
        acts.append(a)
        speeds.append(v)
        step = r.a_acc if a == ACC else (-r.a_dec if a == DEC else 0.0)
        v = min(max(v + step * CFG.dt, r.v_min), r.v_max)
    return np.array(acts), np.array(speeds), db


@given(veh=st.booleans(), v0=st.floats(0, 1), t=st.floats(0, 1))
def test_deadband_tracking_never_reverses_and_settles(veh, v0, t):
    r = _role(veh)
    v0, target = v0 * r.v_max, t * r.v_max
    acts, speeds, db = _track(veh, v0, target)
    moves = acts[acts != HOLD]
    # no chatter: one direction only, and once it holds it holds for good
    assert len(set(moves.tolist())) <= 1
    first_hold = int(np.argmax(acts == HOLD)) if (acts == HOLD).any() else len(acts)
    assert (acts[first_hold:] == HOLD).all()
    # no stall: settled within the frames the distance needs, inside the deadband (or at the
    # speed limit the target asked for)
    step = min(r.a_acc, r.a_dec) * CFG.dt
    assert first_hold <= math.ceil(abs(target - v0) / step) + 1
    final = speeds[first_hold] if first_hold < len(speeds) else speeds[-1]
    assert abs(final - target) <= db + 1e-9
    if target <= r.v_min + db:
        assert final == r.v_min
    if target >= r.v_max - db:
        assert final == r.v_max


def test_deadband_is_half_the_largest_speed_step():
    # the smallest symmetric band one step cannot cross: a_dec * dt / 2 (Table S2)
    for r in (CFG.ped, CFG.veh):
        assert math.isclose(0.025 * r.v_max, r.a_dec * CFG.dt / 2)
        assert r.a_acc * CFG.dt <= 2 * 0.025 * r.v_max


def test_adoption_needs_the_target_reached_and_a_stable_speed():
    v = np.array([1.0, 1.0, 1.0, 1.0])
    target = np.array([1.05, 1.5, 1.0, 1.0])
    recent = np.array([[1.0] * 5, [1.0] * 5, [0.7, 0.775, 0.85, 0.925, 1.0], [1.0] * 5])
    ok = adoptable(v, target, recent[:, :-1], 0.075)
    assert ok.tolist() == [True, False, False, True]
    assert adoptable(v, v, np.zeros((4, 0)), 0.075).all()  # no history yet: stable


class ScriptedModel:
    """Stands in for the network: a random candidate target for every slot it is asked for."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self.calls = 0

    def predict(self, window, frames, role_is_veh, current_speed):
        self.calls += 1
        vmax = np.where(role_is_veh, CFG.veh.v_max, CFG.ped.v_max)
        tgt = self.rng.uniform(-0.1, 1.1, len(current_speed)).clip(0, 1) * vmax
        return np.zeros(len(tgt), np.int64), tgt


def test_controller_in_the_episode_loop_neither_chatters_nor_stalls():
    n, horizon = 60, 600
    c = random_conditions(np.random.default_rng(3), n)
    # long games (start far away; the opponent holds) so that many targets follow each other
    batch = GameBatch.from_initial(c["ped_x0"] - 300.0, c["veh_y0"] - 600.0, c["ped_v0"],
                                   c["veh_v0"])
    params = ControllerParams()
    pol = StudentPolicy(ScriptedModel(), "student:scripted", params)
    veh = np.arange(n) % 2 == 1
    ep = Episode(batch, [Assignment(pol, np.arange(n), veh),
                         Assignment(HoldPolicy(), np.arange(n), ~veh)], horizon=horizon,
                 record=True)
    player = ep.players[0]
    targets, adopted = [], []
    while not ep.step_sync():
        targets.append(player.target.copy())
        adopted.append(player.adopted.copy())
    res = ep.result()
    assert (res.outcome == -1).all()  # still running: the whole horizon is tracking
    steps = len(targets)
    targets, adopted = np.array(targets).T, np.array(adopted).T  # (n, steps)
    acts = np.where(veh[:, None], res.veh_actions, res.ped_actions)[:, :steps]
    speed = np.where(veh[:, None], res.states[:, :, 3], res.states[:, :, 1])[:, :steps]
    vmax = np.where(veh, CFG.veh.v_max, CFG.ped.v_max)
    db = params.deadband * vmax
    new = np.diff(np.concatenate([np.zeros((n, 1), np.int64), adopted], axis=1), axis=1) > 0
    for g in range(n):
        a, v, tg = acts[g], speed[g], targets[g]
        when = np.flatnonzero(new[g])
        assert when[0] == 0 and when.size >= 8  # the first target at once, then many more
        assert (when % params.query_every == 0).all()  # only on the 0.5-s clock
        # no chatter: never accelerate directly after decelerating (or back), and one direction
        # only between two adoptions
        assert not ((a[1:].astype(int) * a[:-1]) < 0).any(), g
        bounds = [*when.tolist(), steps]
        for s, e in zip(bounds[:-1], bounds[1:], strict=True):
            moves = set(a[s:e][a[s:e] != HOLD].tolist())
            assert len(moves) <= 1, (g, s, moves)
            # no stall: the adopted target is reached (inside the deadband, or at the limit
            # it asked for) within the frames its distance needs
            t = tg[s]
            step = (CFG.veh if veh[g] else CFG.ped).a_acc * CFG.dt
            need = math.ceil(abs(t - v[s]) / step) + 1
            if s + need < e:
                assert abs(v[s + need] - t) <= db[g] + 1e-9, (g, s)
        # adoption happens exactly at the query frames where the target was reached and the
        # speed had stayed within the deadband over the last 5 frames
        for f in range(params.query_every, steps, params.query_every):
            reached = abs(v[f] - tg[f - 1]) <= db[g] + 1e-9
            stable = np.abs(v[f - params.stable_frames:f] - v[f]).max() <= db[g] + 1e-9
            assert new[g, f] == (reached and stable), (g, f)
        # and so the controller never sits out the network for long: reach (at most 2 s from
        # one speed limit to the other) + 0.25 s stable + the 0.5-s query clock
        assert np.diff(when).max() <= 40 + params.stable_frames + params.query_every + 1
