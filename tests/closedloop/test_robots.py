"""The robots behave as their types (Supp. Note 1.5; docs/closedloop.md "Robot behaviour")."""

from __future__ import annotations

import numpy as np
import pytest

from harness.closedloop.robots import robot_behaviour
from harness.game import BatchGame
from harness.policies import resolve
from harness.population.robot import (
    GO,
    ROBOT_TYPES,
    UNDECIDED,
    YIELD,
    RobotController,
    RobotParams,
    RobotPolicy,
)

N = 36  # the nine Table S3 conditions, twice per role


@pytest.fixture(scope="module")
def vs_hold():
    hold = resolve("hold")
    return {k: robot_behaviour(RobotPolicy(k), hold, N, "paper") for k in ROBOT_TYPES}


def test_yielding_robot_yields_to_an_opponent_that_does_not(vs_hold):
    b = vs_hold["yielding"]
    assert b.games == N and b.go + b.yield_ + b.undecided == pytest.approx(1.0)
    assert b.yield_ > 0.5 and b.collision == 0.0


def test_aggressive_robot_goes_and_neutral_lies_between(vs_hold):
    go = {k: vs_hold[k].go for k in ROBOT_TYPES}
    assert go["aggressive"] > 0.5
    assert go["aggressive"] >= go["neutral"] >= go["yielding"]
    assert go["neutral"] > go["yielding"]


@pytest.mark.parametrize("conditions", ["paper", "uniform"])
def test_two_yielding_robots_rarely_collide_and_never_deadlock(conditions):
    b = robot_behaviour(RobotPolicy("yielding"), None, N, conditions, seed=3)
    assert b.collision <= 0.05
    assert b.timeout == 0.0 and b.undecided == 0.0


def test_the_decision_is_symmetric_two_same_robots_never_both_go():
    """With a positive margin two robots of one type, seeing the same times, cannot both go."""
    rng = np.random.default_rng(0)
    n = 400
    st = np.stack([rng.uniform(-9.5, 0.0, n), rng.uniform(0.1, 3.0, n),
                   rng.uniform(-19.5, 0.0, n), rng.uniform(0.1, 6.0, n)], axis=1)
    x0 = (np.full(n, -15.0), np.full(n, -30.0), np.full(n, 1.5), np.full(n, 3.0))
    ped = RobotController("yielding", "ped", *x0)
    veh = RobotController("yielding", "veh", *x0)
    ped.act(st, 3.0)
    veh.act(st, 3.0)
    assert (ped.decision != UNDECIDED).all() and (veh.decision != UNDECIDED).all()
    assert not ((ped.decision == GO) & (veh.decision == GO)).any()


def test_a_deadlock_ends_with_exactly_one_robot_going():
    """Both yield (a close tie); standing after restart_s, the one with the shorter
    full-acceleration time goes and the other keeps waiting: the game ends without a
    collision or a timeout."""
    x0 = (-15.0, -30.0, 1.5, 3.0)
    g = BatchGame(*[[v] for v in x0])
    ped = RobotController("yielding", "ped", *[[v] for v in x0])
    veh = RobotController("yielding", "veh", *[[v] for v in x0])
    f, decided = 0, None
    while not g.done:
        st, t = g.state(), f * 0.05
        a_p, a_v = ped.act(st, t), veh.act(st, t)
        if decided is None and ped.zone_decision[0] != UNDECIDED:
            decided = (int(ped.zone_decision[0]), int(veh.zone_decision[0]))
        g.step(a_p, a_v)
        f += 1
    assert decided == (YIELD, YIELD)
    assert {int(ped.decision[0]), int(veh.decision[0])} == {GO, YIELD}
    assert g.outcome[0] in (0, 1)  # ped first / veh first: no collision, no timeout


def test_the_old_rule_is_kept_as_an_option():
    """comparison="full" (harness-population-2): own time under full acceleration; the
    yielding robot then goes against a constant-speed opponent in most Table S3 games."""
    old = RobotParams(margin=(-3.0, -0.6, 1.0), comparison="full", restart_s=float("inf"))
    b = robot_behaviour(RobotPolicy("yielding", params=old), resolve("hold"), N, "paper")
    assert b.go > 0.5


def test_an_unknown_comparison_is_refused():
    with pytest.raises(ValueError, match="comparison 'both'"):
        RobotParams(comparison="both")
