"""Re-simulating what an agent did in an open-loop run, from its decision log.

A run directory keeps each decision (target speed, raw answer) but not the trajectories. The
simulation is deterministic, so replaying an agent's logged target speeds from the same
keyframes reproduces exactly the frames it saw and caused: the windows a distilled student
learns from (Supp. Note 5) and the animations ``harness view`` shows.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from harness.game.episode import play_sync
from harness.openloop.rollout import (
    WINDOW,
    KeyframeBatch,
    OpenLoopData,
    keyframe_seats,
)
from harness.policies.reference import DECISION_INTERVAL
from harness.types import Choice, DecisionRecord, Policy, Seats


class LoggedDecisions:
    """A target-speed policy that replays logged decisions keyed by (keyframe id, decision
    index); a decision missing from the log (or unparsed) holds the current speed.

    Args:
        targets: ``{(keyframe_id, decision_index): target speed or None}``.
        name: the agent's name.
        interval: frames between the logged decisions (the run's decision interval).
    """

    output = "target"
    needs_outcomes = False

    def __init__(self, targets: Mapping[tuple[str, int], float | None], name: str = "logged",
                 interval: int = DECISION_INTERVAL):
        self.targets, self.name, self.interval = dict(targets), name, interval

    @classmethod
    def from_records(cls, records: Iterable[DecisionRecord], agent: str,
                     interval: int = DECISION_INTERVAL) -> LoggedDecisions:
        """From a run's decision records of one agent."""
        return cls({(r.keyframe_id, int(r.decision_index)): r.target_speed
                    for r in records if r.agent == agent}, agent, interval)

    def start(self, seats: Seats) -> _LoggedPlayer:
        return _LoggedPlayer(self, seats)


class _LoggedPlayer:
    def __init__(self, policy: LoggedDecisions, seats: Seats) -> None:
        self.p = policy
        self.ids = [str(k) for k in seats.meta["keyframe_id"]]

    def act(self, obs) -> Choice:
        d_i = obs.step // self.p.interval
        vals = np.array([np.nan if (t := self.p.targets.get((k, d_i))) is None else t
                         for k in self.ids], float)
        return Choice(vals)


@dataclass(frozen=True)
class KeyframeTrajectories:
    """The frames of B keyframes as an agent played them.

    Attributes:
        states: (B, 20 + H, 4) ``ped_x, ped_v, veh_y, veh_v`` of frames k-19 .. k+H, H the
            cadence's horizon (40) (the recorded window, left-padded before frame 19, then the
            simulated horizon; frozen after a game's end).
        frames: (B, 20 + H) the frames' indices in their games (clipped at 0 for padding).
        end_step: (B,) step at which the simulated game ended, -1 if it ran past the horizon.
        outcome: (B,) outcome codes (``RUNNING`` = -1 where still running).
    """

    states: np.ndarray
    frames: np.ndarray
    end_step: np.ndarray
    outcome: np.ndarray


def keyframe_trajectories(data: OpenLoopData, keyframes: KeyframeBatch, policy: Policy
                          ) -> KeyframeTrajectories:
    """Play B keyframes with ``policy`` against the replayed recording and keep every frame.

    ``policy`` must answer synchronously (a :class:`LoggedDecisions`, a robot, ``hold``...).
    """
    batch, seats = keyframe_seats(data, keyframes, policy)
    horizon = data.cadence.horizon
    ep = play_sync(batch, seats, config=data.config, horizon=horizon, record=True)
    sim = ep.states  # (B, steps + 1, 4), steps 0..last
    full = np.repeat(sim[:, -1:], horizon + 1, axis=1)
    full[:, :sim.shape[1]] = sim
    states = np.concatenate([batch.history[:, :-1], full], axis=1)
    steps = np.arange(-(WINDOW - 1), horizon + 1)
    frames = np.maximum(keyframes.frame[:, None] + steps[None, :], 0)
    return KeyframeTrajectories(states, frames, ep.end_step, ep.outcome)
