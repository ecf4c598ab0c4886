"""The episode loop's window on each game: the last frames' states, outcome-model
probabilities and cumulative entropy, and the observations built from them.

:class:`LoopState` holds one :func:`~harness.game.episode.play` call's games and a ring of the
last ``WINDOW + score_every`` steps; it scores new frames with the outcome model in batched
blocks (Supp. Note 6.1: 20-frame windows; frames from a game's end on take the realised
outcome as a one-hot distribution; cumulative entropy, Methods 4.3, runs from the game's start).
:class:`SlotObservation` is the :class:`~harness.types.Observation` of one player's slots,
built lazily from the ring.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cached_property
from typing import Any

import numpy as np

from harness.game.config import GameConfig
from harness.game.scoring import COLLISION, PED_FIRST, RUNNING, VEH_FIRST
from harness.game.sim import BatchGame

#: Frames of a window: the snapshot (Supp. Note 3.2), the student's and the outcome model's
#: input (Supp. Notes 5.1, 6.1).
WINDOW = 20

#: Predictor: (n, 20, 4) state windows -> (n, 3) probabilities (P, V, C), temperature applied.
Predictor = Callable[[np.ndarray], np.ndarray]


def entropy_bits(p: np.ndarray) -> np.ndarray:
    """Shannon entropy in bits of (..., 3) distributions (eq. 1; 0 log 0 = 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, -p * np.log2(np.where(p > 0, p, 1.0)), 0.0)
    return terms.sum(axis=-1)


def one_hot_outcome(outcome: np.ndarray) -> np.ndarray:
    """(n, 3) one-hot (P, V, C) of outcome codes; a timeout or a running game is all zero."""
    out = np.zeros((outcome.shape[0], 3))
    for code, col in ((PED_FIRST, 0), (VEH_FIRST, 1), (COLLISION, 2)):
        out[outcome == code, col] = 1.0
    return out


class Ring:
    """The last ``length`` steps of states, probabilities and cumulative entropy per game."""

    def __init__(self, history: np.ndarray, probs: np.ndarray, cum: np.ndarray, length: int):
        b = history.shape[0]
        self.length = length
        self.states = np.zeros((b, length, 4))
        self.probs = np.zeros((b, length, 3))
        self.cum = np.zeros((b, length))
        steps = np.arange(-WINDOW + 1, 1)
        idx = self.index(steps)
        self.states[:, idx] = history
        self.probs[:, idx] = probs
        self.cum[:, idx] = cum

    def index(self, steps) -> np.ndarray:
        return (np.asarray(steps) + WINDOW - 1) % self.length

    def window_index(self, step: int) -> np.ndarray:
        return self.index(np.arange(step - WINDOW + 1, step + 1))


class SlotObservation:
    """An :class:`~harness.types.Observation` of one player's slots, built lazily."""

    def __init__(self, loop: LoopState, rows: np.ndarray, role_is_veh: np.ndarray, step: int,
                 state: np.ndarray) -> None:
        self._loop, self._rows, self.step = loop, rows, step
        self._role_is_veh = role_is_veh
        self.frame = loop.start_frame[rows] + step
        self.running = loop.game.outcome[rows] == RUNNING
        self.state = state[rows]

    @cached_property
    def current_speed(self) -> np.ndarray:
        return np.where(self._role_is_veh, self.state[:, 3], self.state[:, 1])

    @cached_property
    def window(self) -> np.ndarray:
        return self._loop.ring.states[self._rows[:, None],
                                      self._loop.ring.window_index(self.step)[None, :]]

    @cached_property
    def n_frames(self) -> np.ndarray:
        return np.minimum(self.frame + 1, WINDOW)

    @cached_property
    def probs(self) -> np.ndarray | None:
        if not self._loop.scored:
            return None
        return self._loop.ring.probs[self._rows[:, None],
                                     self._loop.ring.window_index(self.step)[None, :]]

    @cached_property
    def cum_entropy(self) -> np.ndarray | None:
        if not self._loop.scored:
            return None
        return self._loop.ring.cum[self._rows[:, None],
                                   self._loop.ring.window_index(self.step)[None, :]]


class LoopState:
    """State of one :func:`~harness.game.episode.play` call (``batch``: its
    :class:`~harness.game.episode.GameBatch`)."""

    def __init__(self, batch: Any, config: GameConfig, predictor: Predictor | None,
                 score_every: int) -> None:
        self.batch, self.config, self.predictor = batch, config, predictor
        self.score_every = score_every
        self.scored = predictor is not None or (batch.history_probs is not None
                                                and batch.history_cum_entropy is not None)
        b = len(batch)
        self.start_frame = np.asarray(batch.start_frame, np.int64).reshape(-1)
        s0 = batch.start_state()
        self.game = BatchGame(s0[:, 0], s0[:, 2], s0[:, 1], s0[:, 3], config,
                              frame0=self.start_frame)
        hist = batch.history if batch.history is not None else np.repeat(s0[:, None], WINDOW, 1)
        self.end_step = np.full(b, -1, dtype=np.int64)
        self.h_sum = np.zeros(b)
        self.cum_before = (np.zeros(b) if batch.cum_entropy_before is None
                           else np.asarray(batch.cum_entropy_before, float))
        probs = np.zeros((b, WINDOW, 3))
        cum = np.zeros((b, WINDOW))
        if self.scored:
            if batch.history_probs is not None:
                probs = np.asarray(batch.history_probs, float)
            else:
                probs = np.repeat(np.asarray(predictor(hist), float)[:, None], WINDOW, 1)
            self.h_sum = entropy_bits(probs[:, -1])
            cum = (np.asarray(batch.history_cum_entropy, float)
                   if batch.history_cum_entropy is not None else np.zeros((b, WINDOW)))
            cum = cum.copy()
            cum[:, -1] = self.h_sum * config.dt + self.cum_before
        self.ring = Ring(hist, probs, cum, WINDOW + score_every)
        self.scored_to = 0  # last step whose probabilities are known

    def push(self, step: int, state: np.ndarray) -> None:
        self.ring.states[:, self.ring.index(step)] = state

    def score(self, upto: int, keep: np.ndarray | None) -> None:
        """Outcome-model probabilities of steps scored_to+1 .. upto (one batched call)."""
        if not self.scored or upto <= self.scored_to:
            return
        if self.predictor is None:
            raise ValueError("an outcome model is needed to score simulated frames")
        steps = np.arange(self.scored_to + 1, upto + 1)
        ended = self.end_step
        need = (ended[:, None] < 0) | (steps[None, :] < ended[:, None])
        bi, si = np.nonzero(need)
        r = self.ring
        probs = np.empty((len(self.batch), steps.size, 3))
        if bi.size:
            sn = steps[si]
            win_idx = r.index(sn[:, None] + np.arange(-WINDOW + 1, 1)[None, :])
            probs[bi, si] = self.predictor(r.states[bi[:, None], win_idx])
        eb, es = np.nonzero(~need)
        if eb.size:
            probs[eb, es] = one_hot_outcome(self.game.outcome.astype(int))[eb]
        h = entropy_bits(probs)
        dt = self.config.dt
        for j, s in enumerate(steps):
            self.h_sum = self.h_sum + h[:, j]
            idx = r.index(s)
            r.probs[:, idx] = probs[:, j]
            r.cum[:, idx] = self.h_sum * dt + self.cum_before
        if keep is not None:
            keep[:, steps] = probs
        self.scored_to = upto
