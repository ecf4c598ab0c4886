"""The reference policies: ``hold`` and ``human`` (the recording replayed).

The robots (``robot-*``) and the synthetic participants (``proxy:*``) are implemented where
they live, in :mod:`harness.population`; the registry (:mod:`harness.policies.registry`) seats
them all under one naming scheme.
"""

from __future__ import annotations

import numpy as np

from harness.data.dataset import Dataset
from harness.game import DEFAULT_CONFIG, HOLD, GameConfig
from harness.types import Choice, Observation, Seats

#: Frames between two decisions of target-speed policies (0.5 s at 20 Hz, Methods 4.2).
DECISION_INTERVAL = 10


class HoldPolicy:
    """Keeps its current speed: a target-speed policy whose target is the current speed.

    It decides on the LLMs' clock (every 0.5 s) so that its decision log reads like theirs.
    """

    name = "hold"
    output = "target"
    needs_outcomes = False

    def __init__(self, interval: int = DECISION_INTERVAL) -> None:
        self.interval = interval

    def start(self, seats: Seats) -> _HoldPlayer:
        """Stateless."""
        return _HoldPlayer()


class _HoldPlayer:
    def act(self, obs: Observation) -> Choice:
        return Choice(obs.current_speed.copy())


class ReplayPolicy:
    """``human``: the recorded player, replaying its recorded actions frame by frame.

    Playable only in games that come from a recording (the open loop: ``Seats.meta`` carries
    each slot's ``dataset_row``). After the recording's terminal frame it holds. Because the
    simulation is deterministic, a game whose both slots replay reproduces the recording
    exactly (``reproduces_recording``), which lets the open loop score it from the recording's
    cached outcome-model outputs (docs/decisions.md).

    Args:
        dataset: the recorded games.
        config: game constants (for the recording's terminal frames).
    """

    name = "human"
    output = "action"
    interval = 1
    needs_outcomes = False
    reproduces_recording = True

    def __init__(self, dataset: Dataset, config: GameConfig = DEFAULT_CONFIG) -> None:
        self.dataset = dataset
        self.terminal = dataset.n_frames - 1

    def start(self, seats: Seats) -> _ReplayPlayer:
        """Look up each slot's recording.

        Raises:
            ValueError: the games do not come from this recording.
        """
        rows = seats.meta.get("dataset_row")
        if rows is None:
            raise ValueError("policy 'human' replays a recording; these games have none "
                             "(closed-loop games start from initial conditions)")
        return _ReplayPlayer(self, np.asarray(rows, np.int64), seats.role_is_veh)


class _ReplayPlayer:
    def __init__(self, policy: ReplayPolicy, rows: np.ndarray, role_is_veh: np.ndarray) -> None:
        self.p, self.rows, self.role_is_veh = policy, rows, role_is_veh

    def act(self, obs: Observation) -> Choice:
        return Choice(recorded_action(self.p.dataset, self.p.terminal, self.rows, obs.frame,
                                      self.role_is_veh))


def recorded_action(dataset: Dataset, terminal: np.ndarray, game: np.ndarray, frame: np.ndarray,
                    role_is_veh: np.ndarray) -> np.ndarray:
    """Recorded action of a role at a frame; HOLD at or after the recording's terminal frame."""
    last = terminal[game]
    rows = dataset.offsets[game] + np.clip(frame, 0, last)
    act = np.where(role_is_veh, dataset.veh_action[rows], dataset.ped_action[rows])
    return np.where(frame >= last, HOLD, act).astype(np.int8)
