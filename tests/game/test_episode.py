"""The one episode loop (harness.game.episode): seating, clocks, tracking, recording."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from harness.game import ACC, HOLD
from harness.game.episode import Assignment, GameBatch, pairing, play, play_sync
from harness.game.scoring import PED_FIRST
from harness.policies import HoldPolicy
from harness.types import Choice


class _Count:
    """Per-frame or target policy that logs the steps it is asked at."""

    def __init__(self, output="action", interval=1, value=HOLD, name="count"):
        self.name, self.output, self.interval, self.needs_outcomes = name, output, interval, False
        self.value, self.steps = value, []

    def start(self, seats):
        pol = self

        class _P:
            def act(self, obs):
                pol.steps.append((obs.step, obs.running.copy()))
                return Choice(np.full(len(seats), pol.value))
        return _P()


def _adv_batch(n=1):
    # pedestrian-advantaged position and speed (Table S3): ped -14 m at 1.8 m/s, veh -32 m at
    # 2.4 m/s
    return GameBatch.from_initial([-14.0] * n, [-32.0] * n, [1.8] * n, [2.4] * n)


def test_hold_against_hold_ends_as_computed_by_hand():
    # ped: x(f) = -14 + 1.8 * 0.05 f reaches +2.5 at f >= 16.5 / 0.09 = 183.3 -> frame 184; it is
    # inside |x| < 1.5 for frames 139..172 while the vehicle, y(f) = -32 + 0.12 f, is inside
    # |y| < 3 only for frames 242..291: no collision; the pedestrian passes first.
    hold = HoldPolicy()
    ep = play_sync(_adv_batch(), pairing(hold, hold, 1), record=True)
    assert ep.outcome[0] == PED_FIRST
    assert ep.terminal_frame[0] == 184
    assert ep.ped_score[0] == 100.0 and ep.veh_score[0] == 50.0  # eq. S1, no speed change
    assert ep.ped_actions.shape == (1, 185) and not ep.ped_actions.any()
    assert ep.states[0, -1, 0] >= 2.5 > ep.states[0, -2, 0]


def test_each_policy_decides_on_its_own_clock_and_sees_the_terminal_frame():
    frame_pol = _Count()
    slow = _Count(output="target", interval=10, value=np.nan, name="slow")
    ep = play_sync(_adv_batch(), [Assignment.role(frame_pol, False, 1),
                                  Assignment.role(slow, True, 1)])
    steps = [s for s, _ in frame_pol.steps]
    assert steps == list(range(185))  # every frame, the terminal frame 184 included
    assert not frame_pol.steps[-1][1][0] and frame_pol.steps[-2][1][0]
    assert [s for s, _ in slow.steps] == list(range(0, 185, 10))
    assert ep.steps == 184


def test_targets_are_tracked_and_land_exactly():
    class _Target:
        name, output, interval, needs_outcomes = "t", "target", 10, False

        def start(self, seats):
            class _P:
                def act(self, obs):
                    # first decision: +0.5 m/s (vehicle: 3.0 m/s^2 -> 4 frames at 0.15 m/s/frame,
                    # the last one clipped onto the target); later: keep
                    return Choice(np.where(obs.step == 0, obs.current_speed + 0.5, np.nan))
            return _P()

    ep = play_sync(_adv_batch(), [Assignment.role(HoldPolicy(), False, 1),
                                  Assignment.role(_Target(), True, 1)], record=True, horizon=20)
    v = ep.states[0, :, 3]
    assert list(ep.veh_actions[0, :5]) == [ACC, ACC, ACC, ACC, HOLD]
    assert v[4] == 2.9 and np.all(v[4:] == 2.9)
    assert ep.veh_change_frames[0] == 4


def test_every_slot_needs_exactly_one_policy():
    hold = HoldPolicy()
    with pytest.raises(ValueError, match="vehicle: 0 policies"):
        play_sync(_adv_batch(2), [Assignment.role(hold, False, 2)])
    with pytest.raises(ValueError, match="pedestrian: 2 policies"):
        play_sync(_adv_batch(1), [Assignment.role(hold, False, 1), Assignment.role(hold, False, 1),
                                  Assignment.role(hold, True, 1)])


def test_async_players_are_awaited_concurrently():
    order = []

    class _Slow:
        name, output, interval, needs_outcomes = "slow", "target", 10, False

        def __init__(self, tag):
            self.tag = tag

        def start(self, seats):
            tag = self.tag

            class _P:
                async def act(self, obs):
                    order.append(("start", tag, obs.step))
                    await asyncio.sleep(0.001)
                    order.append(("end", tag, obs.step))
                    return Choice(np.full(len(seats), np.nan))
            return _P()

    asyncio.run(play(_adv_batch(), [Assignment.role(_Slow("p"), False, 1),
                                    Assignment.role(_Slow("v"), True, 1)], horizon=1))
    assert order[:2] == [("start", "p", 0), ("start", "v", 0)]


def test_outcome_model_scores_every_frame_and_cumulative_entropy_runs():
    calls = []

    def predict(win):
        calls.append(win.shape)
        return np.tile([0.5, 0.25, 0.25], (win.shape[0], 1))

    hold = HoldPolicy()
    ep = play_sync(_adv_batch(), pairing(hold, hold, 1), predictor=predict, horizon=40,
                   keep_probs=True)
    assert ep.probs.shape == (1, 41, 3)
    # frame 0 is predicted once from the repeated initial state, then 4 blocks of 10 frames
    assert calls == [(1, 20, 4)] + [(10, 20, 4)] * 4
    h = 1.5  # bits: -(0.5 log2 0.5 + 2 * 0.25 log2 0.25)
    assert ep.cum_entropy[0] == pytest.approx(41 * h * 0.05)


def test_external_slots_are_driven_step_by_step():
    from harness.game.episode import Episode, ExternalPolicy

    you = ExternalPolicy("you")
    ep = Episode(_adv_batch(), [Assignment.role(you, False, 1),
                                Assignment.role(HoldPolicy(), True, 1)], record=True)
    presses = [ACC] * 5 + [HOLD] * 3
    for a in presses:
        you.values[:] = a
        assert ep.step_sync() is False
    assert ep.step_no == 8
    obs = ep.observation(0)
    assert obs.current_speed[0] == pytest.approx(min(1.8 + 5 * 1.5 * 0.05, 3.0))
    assert obs.window.shape == (1, 20, 4) and obs.n_frames[0] == 9
    you.values[:] = HOLD
    while not ep.step_sync():
        pass
    res = ep.result()
    assert list(res.ped_actions[0, :8]) == presses
    assert res.ped_change_frames[0] == 5
