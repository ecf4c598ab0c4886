"""What the episode loop (:mod:`harness.game.episode`) plays and returns: a batch of games
with the state each starts from, the policies seated in its slots, and the per-game result.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from harness.types import Policy


@dataclass(frozen=True)
class GameBatch:
    """B games to play and the state each starts from.

    Attributes:
        initial: (B, 4) initial conditions ``ped_x0, veh_y0, ped_v0, veh_v0`` (m, m/s).
        game_id: (B,) game ids.
        start_frame: (B,) frame index of the start state (0 = the game's start).
        history: (B, 20, 4) states ``ped_x, ped_v, veh_y, veh_v`` of frames start-19..start,
            left-padded with the game's first frame; ``None`` = play from frame 0 (the initial
            state repeated).
        history_probs: (B, 20, 3) outcome-model probabilities of those frames (a recording's
            cached outputs); ``None`` = predicted for the start frame and repeated.
        history_cum_entropy: (B, 20) cumulative entropy of those frames (bit·s), or ``None``.
        cum_entropy_before: (B,) cumulative entropy of the frames before the start frame.
        meta: per-game extras handed to the policies' :class:`~harness.types.Seats`.
    """

    initial: np.ndarray
    game_id: np.ndarray
    start_frame: np.ndarray
    history: np.ndarray | None = None
    history_probs: np.ndarray | None = None
    history_cum_entropy: np.ndarray | None = None
    cum_entropy_before: np.ndarray | None = None
    meta: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.initial.shape[0])

    @classmethod
    def from_initial(cls, ped_x0, veh_y0, ped_v0, veh_v0, game_id=None,
                     meta: dict[str, np.ndarray] | None = None) -> GameBatch:
        """Games played from frame 0 of the given initial conditions ((B,) arrays)."""
        init = np.stack([np.asarray(a, float).reshape(-1) for a in
                         (ped_x0, veh_y0, ped_v0, veh_v0)], axis=1)
        b = init.shape[0]
        ids = (np.array([f"game-{i:06d}" for i in range(b)], dtype=object) if game_id is None
               else np.asarray(game_id, dtype=object))
        return cls(init, ids, np.zeros(b, dtype=np.int64), meta=dict(meta or {}))

    def start_state(self) -> np.ndarray:
        """(B, 4) the state play starts from (``ped_x, ped_v, veh_y, veh_v``)."""
        if self.history is not None:
            return self.history[:, -1]
        i = self.initial
        return np.stack([i[:, 0], i[:, 2], i[:, 1], i[:, 3]], axis=1)


@dataclass(frozen=True)
class Assignment:
    """A policy seated in slots of a batch: game indices and roles, one row per slot."""

    policy: Policy
    game: np.ndarray
    role_is_veh: np.ndarray
    seed: int = 0

    @classmethod
    def role(cls, policy: Policy, role_is_veh, n_games: int, seed: int = 0) -> Assignment:
        """``policy`` in one role (scalar or (B,) booleans) of every game of the batch."""
        return cls(policy, np.arange(n_games), np.broadcast_to(np.asarray(role_is_veh, bool),
                                                              (n_games,)).copy(), seed)


def pairing(ped: Policy, veh: Policy, n_games: int, seed: int = 0) -> list[Assignment]:
    """``ped`` as the pedestrian and ``veh`` as the vehicle in every game (self-play when the
    same object is given twice: one player then holds both slots)."""
    if ped is veh:
        g = np.arange(n_games)
        return [Assignment(ped, np.concatenate([g, g]),
                           np.concatenate([np.zeros(n_games, bool), np.ones(n_games, bool)]),
                           seed)]
    return [Assignment.role(ped, False, n_games, seed), Assignment.role(veh, True, n_games,
                                                                        seed + 1)]


@dataclass
class EpisodeResult:
    """What :func:`play` returns, per game (B,) unless said otherwise.

    Attributes:
        outcome: outcome codes (``RUNNING`` where the horizon came first).
        end_step: step at which each game ended (-1 = still running).
        terminal_frame: frame index of the end in the game (-1 = still running).
        steps: steps played.
        ped_change_frames, veh_change_frames: acc/dec frames applied (eq. S2).
        ped_score, veh_score: scores (eq. S1; a running game scored as a timeout).
        probs: (B, steps + 1, 3) outcome probabilities of steps 0..steps (``keep_probs``).
        ped_actions, veh_actions: (B, steps + 1) chosen actions per step, the last one never
            applied (``record``; HOLD at the last step when the horizon stopped play).
        states: (B, steps + 1, 4) states per step (``record``).
        ped_targets, veh_targets: (B, steps + 1) tracked target speeds per step, NaN where
            the slot's player chose an action (``record`` with a target-speed player; else
            ``None``): the actions alone cannot replay a frame that lands on a target.
        cum_entropy: cumulative entropy at the last step (bit·s), with an outcome model.
    """

    outcome: np.ndarray
    end_step: np.ndarray
    terminal_frame: np.ndarray
    steps: int
    ped_change_frames: np.ndarray
    veh_change_frames: np.ndarray
    ped_score: np.ndarray
    veh_score: np.ndarray
    probs: np.ndarray | None = None
    ped_actions: np.ndarray | None = None
    veh_actions: np.ndarray | None = None
    states: np.ndarray | None = None
    cum_entropy: np.ndarray | None = None
    ped_targets: np.ndarray | None = None
    veh_targets: np.ndarray | None = None
