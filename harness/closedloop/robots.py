"""How the rule-based robots behave as their types (Supp. Note 1.5; docs/closedloop.md).

Supp. Note 1.5: "the yielding-type robot tends to continuously decelerate until coming to a
complete stop, and the aggressive-type robot tends to apply maximum acceleration to reach its
top speed for a forced passage. Meanwhile, the neutral-type robot flexibly switches between
these two boundary strategies". :func:`robot_behaviour` measures this: the share of games in
which a robot's one-time zone decision is ``go`` / ``yield`` (or never taken), with the games'
collision and pedestrian-first shares, for one robot type against one opponent, over the nine
Table S3 conditions (both roles) or uniform conditions (Supp. Note 1.3).
"""

from __future__ import annotations

import asyncio
from dataclasses import asdict, dataclass

import numpy as np

from harness.closedloop.matches import play_pairing
from harness.game.scoring import COLLISION, TIMEOUT
from harness.population.robot import GO, YIELD, RobotPolicy
from harness.types import Policy, Seats


class _RecordingRobot:
    """A :class:`RobotPolicy` that keeps each batch's controller, to read its decisions."""

    def __init__(self, robot: RobotPolicy) -> None:
        self.robot = robot
        self.name, self.output = robot.name, robot.output
        self.interval, self.needs_outcomes = robot.interval, robot.needs_outcomes
        self.players: list = []

    def start(self, seats: Seats):
        player = self.robot.start(seats)
        self.players.append((seats, player))
        return player


@dataclass(frozen=True)
class RobotBehaviour:
    """One robot type against one opponent (shares of games, in [0, 1]).

    ``go`` / ``yield_`` / ``undecided``: the robot's one-time zone decision (two robots of the
    same pairing count as two robot-games each). ``robot_score``: the robot's mean score;
    ``opponent_score``: its opponent's.
    """

    robot: str
    opponent: str
    conditions: str
    games: int
    go: float
    yield_: float
    undecided: float
    collision: float
    timeout: float
    robot_first: float
    robot_score: float
    opponent_score: float

    def as_row(self) -> dict:
        return asdict(self)


async def _both_roles(robot: _RecordingRobot, opponent: Policy, n: int, conditions: str,
                      seed: int):
    """Half the games with the robot as the pedestrian, half as the vehicle."""
    n_ped = n - n // 2
    a = await play_pairing(robot, opponent, n_ped, seed=seed, conditions=conditions,
                           record=False)
    b = await play_pairing(opponent, robot, n // 2, seed=seed + 7, conditions=conditions,
                           condition_seed=seed + 1, record=False)
    return a, b


def robot_behaviour(robot: RobotPolicy, opponent: Policy | None, n_games: int,
                    conditions: str = "uniform", seed: int = 0) -> RobotBehaviour:
    """Play ``n_games`` games of ``robot`` against ``opponent`` and read its zone decisions.

    Args:
        robot: the robot (its type is ``robot.kind``).
        opponent: any policy; ``None`` = a second robot of the same type (its own
            controller: both slots' decisions are counted).
        n_games: games, half with the robot as the pedestrian (with ``paper`` conditions,
            a multiple of 18 covers the nine Table S3 conditions in both roles equally).
        conditions: ``paper`` (Table S3, cycled) or ``uniform`` (Supp. Note 1.3).
        seed: seed of the initial conditions and of the opponent.
    """
    rec = _RecordingRobot(robot)
    twin = _RecordingRobot(RobotPolicy(robot.kind, robot.config, robot.params)) \
        if opponent is None else None
    opp = twin if twin is not None else opponent
    a, b = asyncio.run(_both_roles(rec, opp, n_games, conditions, seed))
    dec = np.concatenate([p.ctrl.zone_decision for _, p in rec.players]
                         + ([p.ctrl.zone_decision for _, p in twin.players] if twin else []))
    eps = (a.episode, b.episode)
    outcome = np.concatenate([e.outcome for e in eps])
    # the robot is the pedestrian in a, the vehicle in b (outcome 0 ped first, 1 veh first)
    robot_first = np.concatenate([a.episode.outcome == 0, b.episode.outcome == 1])
    r_score = np.concatenate([a.episode.ped_score, b.episode.veh_score])
    o_score = np.concatenate([a.episode.veh_score, b.episode.ped_score])
    return RobotBehaviour(
        robot=robot.name, opponent=robot.name if opponent is None else opponent.name,
        conditions=conditions, games=int(outcome.size),
        go=float(np.mean(dec == GO)), yield_=float(np.mean(dec == YIELD)),
        undecided=float(np.mean((dec != GO) & (dec != YIELD))),
        collision=float(np.mean(outcome == COLLISION)),
        timeout=float(np.mean(outcome == TIMEOUT)),
        robot_first=float(np.mean(robot_first)),
        robot_score=float(np.mean(r_score)), opponent_score=float(np.mean(o_score)))


__all__ = ["RobotBehaviour", "robot_behaviour"]
