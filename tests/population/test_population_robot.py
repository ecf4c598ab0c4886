"""The rule-based robot (Supp. Note 1.5): types, zone decision, SVO tracking, scalar API."""

from __future__ import annotations

import numpy as np
import pytest

from harness.game import ACC, DEC, HOLD, BatchGame
from harness.norms.svo import svo_angles
from harness.population.robot import (
    GO,
    ROBOT_TYPES,
    TARGET_SVO,
    UNDECIDED,
    YIELD,
    RobotController,
)

X0 = (-15.0, -30.0, 1.5, 3.0)  # balanced start


def _play(kind: str, role: str, opponent_action: int, x0=X0):
    """Robot vs an opponent pressing one key all game; returns per-frame logs."""
    g = BatchGame(*[[v] for v in x0])
    r = RobotController(kind, role, *[[v] for v in x0])
    speeds, actions, decisions, states = [], [], [], []
    f = 0
    while not g.done:
        st = g.state()
        a = r.act(st, f * 0.05)
        states.append(st[0].copy())
        speeds.append(st[0, 3] if role == "veh" else st[0, 1])
        actions.append(int(a[0]))
        decisions.append(int(r.decision[0]))
        if role == "veh":
            g.step(opponent_action, a)
        else:
            g.step(a, opponent_action)
        f += 1
    return np.array(speeds), np.array(actions), np.array(decisions), np.array(states), g


@pytest.mark.parametrize("role", ["ped", "veh"])
def test_yielding_robot_stops_against_a_rushing_opponent(role):
    v, a, d, _, _ = _play("yielding", role, ACC)
    first = int(np.argmax(d != UNDECIDED))
    assert d[first] == YIELD
    assert v[first:].min() < 1e-6  # comes to a standstill
    assert not (a[first:] == ACC).any()


@pytest.mark.parametrize("role", ["ped", "veh"])
def test_aggressive_robot_reaches_top_speed(role):
    v_max = 6.0 if role == "veh" else 3.0
    v, a, d, _, _ = _play("aggressive", role, ACC)
    first = int(np.argmax(d != UNDECIDED))
    assert d[first] == GO
    assert v.max() == pytest.approx(v_max)
    assert not (a[first:] == DEC).any()


@pytest.mark.parametrize("kind", ROBOT_TYPES)
@pytest.mark.parametrize("role", ["ped", "veh"])
def test_zone_decision_taken_once_when_both_in_zone_and_kept(kind, role):
    rng = np.random.default_rng(1)
    # opponents with random key bursts
    for _ in range(5):
        g = BatchGame(*[[v] for v in X0])
        r = RobotController(kind, role, *[[v] for v in X0])
        f, decs, acts, sts = 0, [], [], []
        opp = int(rng.choice([ACC, HOLD, DEC]))
        while not g.done:
            if f % 10 == 0:
                opp = int(rng.choice([ACC, HOLD, HOLD, DEC]))
            st = g.state()
            a = int(r.act(st, f * 0.05)[0])
            decs.append(int(r.decision[0]))
            acts.append(a)
            sts.append(st[0].copy())
            g.step(opp, a) if role == "veh" else g.step(a, opp)
            f += 1
        decs, acts, sts = np.array(decs), np.array(acts), np.array(sts)
        # both in the zone (distance to the conflict point <= 10 m ped / 20 m veh, not cleared)
        ped_in = (-sts[:, 0] <= 10.0) & (sts[:, 0] < 1.5)
        veh_in = (-sts[:, 2] <= 20.0) & (sts[:, 2] < 3.0)
        both = ped_in & veh_in
        if not both.any():
            assert (decs == UNDECIDED).all()
            continue
        first = int(np.argmax(both))
        assert (decs[:first] == UNDECIDED).all()
        assert decs[first] in (GO, YIELD)
        assert (decs[first:] == decs[first]).all()  # kept to the end
        forbidden = DEC if decs[first] == GO else ACC
        assert not (acts[first:] == forbidden).any()


def test_neutral_robot_chooses_by_the_situation():
    # the robot (vehicle) far ahead of a slow pedestrian goes; far behind a fast one yields
    _, _, d_ahead, _, _ = _play("neutral", "veh", HOLD, x0=(-15.0, -28.0, 1.2, 3.6))
    _, _, d_behind, _, _ = _play("neutral", "veh", ACC, x0=(-14.0, -32.0, 1.8, 2.4))
    assert d_ahead[d_ahead != UNDECIDED][0] == GO
    assert d_behind[d_behind != UNDECIDED][0] == YIELD


@pytest.mark.parametrize("kind", ROBOT_TYPES)
def test_svo_converges_to_the_target_outside_the_zone(kind):
    _, _, d, st, _ = _play(kind, "veh", HOLD)
    f = 40  # 2 s, before the zone
    assert d[f] == UNDECIDED
    t = f * 0.05
    _, sv, _ = svo_angles(st[f, 0], st[f, 1], st[f, 2], st[f, 3], t, *X0)
    assert abs(float(sv) - TARGET_SVO[kind]) < 3.0


def test_types_are_ordered_by_target_svo():
    assert TARGET_SVO["aggressive"] < TARGET_SVO["neutral"] < TARGET_SVO["yielding"]


def test_robot_policy_in_the_episode_loop_matches_the_controller():
    """RobotPolicy seated by the loop plays exactly the vectorised controller's actions."""
    from harness.game.episode import Assignment, GameBatch, play_sync
    from harness.population import RobotPolicy
    from harness.types import Choice

    class _Accelerate:
        name, output, interval, needs_outcomes = "acc", "action", 1, False

        def start(self, seats):
            class _P:
                def act(self, obs):
                    return Choice(np.full(len(seats), ACC, np.int8))
            return _P()

    ctrl = RobotController("neutral", "ped", *[[v] for v in X0])
    g = BatchGame(*[[v] for v in X0])
    expected = []
    f = 0
    while not g.done:
        a = int(ctrl.act(g.state(), f * 0.05)[0])
        expected.append(a)
        g.step(a, ACC)
        f += 1
    batch = GameBatch.from_initial(*[[v] for v in X0])
    ep = play_sync(batch, [Assignment.role(RobotPolicy("neutral"), False, 1),
                           Assignment.role(_Accelerate(), True, 1)], record=True)
    assert list(ep.ped_actions[0, :-1]) == expected
    assert ep.terminal_frame[0] == len(expected) == g.terminal_frame[0]


def test_controller_validates_inputs():
    with pytest.raises(ValueError, match="unknown robot type"):
        RobotController("reckless", "ped", [-15.0], [-30.0], [1.5], [3.0])
    with pytest.raises(ValueError, match="unknown role"):
        RobotController("neutral", "bike", [-15.0], [-30.0], [1.5], [3.0])


def test_vectorised_over_games_and_roles():
    n = 6
    kinds = np.array(ROBOT_TYPES * 2)
    roles = np.array(["ped"] * 3 + ["veh"] * 3)
    x0 = [np.full(n, v) for v in X0]
    r = RobotController(kinds, roles, *x0)
    a = r.act(np.tile(np.array([[-15.0, 1.5, -30.0, 3.0]]), (n, 1)), 0.0)
    assert a.shape == (n,) and a.dtype == np.int8
    # at t = 0 the aggressive robot speeds up, the yielding one slows down (SVO tracking)
    assert a[0] == ACC and a[2] == DEC and a[3] == ACC and a[5] == DEC
