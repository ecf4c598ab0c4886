"""The one episode loop: B games stepped at 20 Hz, every (game, role) slot played by a policy.

Both evaluations of the paper are this loop (docs/decisions.md, "Episode loop"):

* the **open loop** of Methods 4.2 starts each game at a keyframe of a recording, the agent in
  one slot and the recording's replay in the other, for a 40-frame horizon, with the outcome
  model scoring every frame;
* the **closed loop** of Methods 4.4 starts each game at frame 0 and plays it to its end with
  two policies, scored by the game's own scores (eq. S1, Table S4).

Two clocks (as in HighwayEnv): the simulation clock advances one frame (dt = 0.05 s) per step;
each policy decides on its own clock, every ``Policy.interval`` frames since the start (1 for the
robot, the human proxies and RL policies; 10 = 0.5 s for LLM and distilled policies). A policy
whose ``output`` is ``"action"`` chooses accelerate / hold / decelerate for every frame until its
next decision; one whose output is ``"target"`` chooses a target speed, which the loop tracks
frame by frame (the role's fixed acceleration or deceleration, landing exactly on the target,
then holding: :meth:`harness.game.BatchGame.step`).

Per step, in order: every policy due to decide is asked (concurrently when it answers with an
awaitable); the chosen actions are recorded; the loop stops when every game has ended or the
horizon is reached; otherwise the frame is simulated. So each game's terminal frame has a
recorded (never applied) action, as the data format requires, and a finished game's slots are
still shown to their policies (``Observation.running`` is False) until the whole batch ends.

With an outcome model (``predictor``), the loop scores every new frame from its 20-frame window
(Supp. Note 6.1), in blocks of ``score_every`` frames aligned on the start and before any
decision of a policy that ``needs_outcomes``. From a game's terminal frame on, frames take the
realised outcome as a one-hot distribution. Cumulative entropy (Methods 4.3) runs from the
game's start: ``cum(f) = dt * sum_{j=start..f} h_j + cum_entropy_before``.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from harness.game.batch import Assignment, EpisodeResult, GameBatch
from harness.game.batch import pairing as pairing  # re-exported: the loop's public names
from harness.game.config import DEFAULT_CONFIG, GameConfig
from harness.game.scoring import RUNNING
from harness.game.sim import ACC, DEC, HOLD
from harness.game.window import (  # noqa: F401 - WINDOW, Predictor: the loop's vocabulary
    WINDOW,
    LoopState,
    Predictor,
    SlotObservation,
    one_hot_outcome,
)
from harness.types import Choice, Seats

#: Frames between outcome-model blocks (one decision interval, 0.5 s).
SCORE_EVERY = 10


def _target_action(v: np.ndarray, target: np.ndarray) -> np.ndarray:
    return np.where(target > v, ACC, np.where(target < v, DEC, HOLD)).astype(np.int8)


class ExternalPolicy:
    """Slots driven from outside the loop: a person at the keyboard, an RL learner.

    Set :attr:`values` (one action code per slot, in seat order) before each
    :meth:`Episode.step`; they are held until changed.

    Args:
        name: shown in logs and records.
        needs_outcomes: ask the loop to score every frame before the step (RL rewards).
    """

    output = "action"
    interval = 1

    def __init__(self, name: str = "external", needs_outcomes: bool = False) -> None:
        self.name = name
        self.needs_outcomes = needs_outcomes
        self.values = np.zeros(0, np.int8)

    def start(self, seats: Seats) -> ExternalPolicy:
        self.values = np.zeros(len(seats), np.int8)
        return self

    def act(self, obs) -> Choice:
        return Choice(self.values.copy())


class Episode:
    """B games in progress, advanced one frame per :meth:`step`; :func:`play` runs it to its
    end. Arguments as :func:`play`.

    Attributes:
        step_no: frames played so far.
        finished: whether play has ended (every game over, or the horizon reached).
        game: the underlying :class:`~harness.game.BatchGame` (read-only for callers).
    """

    def __init__(self, batch: GameBatch, assignments: Sequence[Assignment], *,
                 config: GameConfig = DEFAULT_CONFIG, horizon: int | None = None,
                 predictor: Predictor | None = None, score_every: int = SCORE_EVERY,
                 keep_probs: bool = False, record: bool = False,
                 on_choice: Callable[[int, int, Any, Choice], None] | None = None,
                 on_step: Callable[[int, np.ndarray], None] | None = None) -> None:
        b = len(batch)
        cover = np.zeros((b, 2), dtype=np.int64)
        for a in assignments:
            np.add.at(cover, (np.asarray(a.game), np.asarray(a.role_is_veh, int)), 1)
        if (cover != 1).any():
            g, r = np.argwhere(cover != 1)[0]
            raise ValueError(f"game {batch.game_id[g]!r}, {'vehicle' if r else 'pedestrian'}: "
                             f"{cover[g, r]} policies seated (exactly one is needed)")
        if predictor is None and (keep_probs or any(a.policy.needs_outcomes
                                                    for a in assignments)):
            names = [a.policy.name for a in assignments if a.policy.needs_outcomes]
            raise ValueError(f"an outcome model is needed ({', '.join(names) or 'keep_probs'})")
        if keep_probs and horizon is None:
            raise ValueError("keep_probs needs a horizon (the open loop's 40 frames)")
        self.batch, self.assignments, self.config = batch, list(assignments), config
        self.horizon, self.record = horizon, record
        self.on_choice, self.on_step = on_choice, on_step
        loop = LoopState(batch, config, predictor, score_every)
        loop.scored = predictor is not None
        self._loop = loop
        self.game = loop.game
        self.players, self.seat_rows = [], []
        for a in self.assignments:
            rows = np.asarray(a.game, np.int64)
            veh = np.asarray(a.role_is_veh, bool)
            seats = Seats(rows, veh, batch.initial[rows], loop.start_frame[rows],
                          batch.game_id[rows], {k: v[rows] for k, v in batch.meta.items()},
                          a.seed)
            self.players.append(a.policy.start(seats))
            self.seat_rows.append((rows, veh))
        s0 = self.game.state()
        # per-slot targets of target policies start at the current speed
        self.targets = [np.where(veh, s0[rows, 3], s0[rows, 1])
                        if a.policy.output == "target" else None
                        for a, (rows, veh) in zip(self.assignments, self.seat_rows, strict=True)]
        self.last_actions = [np.zeros(len(rows), np.int8) for rows, _ in self.seat_rows]
        self._any_target = any(t is not None for t in self.targets)
        self._keep = None
        if keep_probs:
            self._keep = np.zeros((b, horizon + 1, 3))
            self._keep[:, 0] = loop.ring.probs[:, loop.ring.index(0)]
        self._rec: tuple[list, list, list, list, list] = ([], [], [], [], [])
        self.step_no = 0
        self.finished = False

    def observation(self, i: int):
        """The current :class:`~harness.types.Observation` of assignment ``i``'s slots (with
        every frame scored so far when the episode has an outcome model)."""
        loop = self._loop
        if loop.scored:
            loop.score(self.step_no, self._keep)
        rows, veh = self.seat_rows[i]
        return SlotObservation(loop, rows, veh, self.step_no, self.game.state())

    async def _decide(self, state: np.ndarray) -> None:
        step, loop = self.step_no, self._loop
        due = [i for i, a in enumerate(self.assignments) if step % a.policy.interval == 0]
        if loop.scored and any(self.assignments[i].policy.needs_outcomes for i in due):
            loop.score(step, self._keep)
        obs_of, pending = {}, {}
        for i in due:
            rows, veh = self.seat_rows[i]
            obs_of[i] = SlotObservation(loop, rows, veh, step, state)
            pending[i] = self.players[i].act(obs_of[i])
        awaitables = {i: r for i, r in pending.items() if inspect.isawaitable(r)}
        if awaitables:
            import asyncio

            done = await asyncio.gather(*awaitables.values())
            pending.update(dict(zip(awaitables, done, strict=True)))
        pp, vp = self.config.ped, self.config.veh
        for i in due:
            choice = pending[i]
            if not isinstance(choice, Choice):
                choice = Choice(np.asarray(choice))
            rows, veh = self.seat_rows[i]
            if self.assignments[i].policy.output == "target":
                obs = obs_of[i]
                vals = np.asarray(choice.values, float)
                lo = np.where(veh, vp.v_min, pp.v_min)
                hi = np.where(veh, vp.v_max, pp.v_max)
                tgt = np.where(np.isnan(vals), obs.current_speed,
                               np.clip(np.nan_to_num(vals, nan=0.0), lo, hi))
                self.targets[i] = np.where(obs.running, tgt, self.targets[i])
            else:
                self.last_actions[i] = np.asarray(choice.values, np.int8)
            if self.on_choice is not None:
                self.on_choice(i, step, obs_of[i], choice)

    def _actions(self, state: np.ndarray):
        b = len(self.batch)
        pa = np.zeros(b, np.int8)
        va = np.zeros(b, np.int8)
        pt = vt = None
        if self._any_target:
            pt = np.full(b, np.nan)
            vt = np.full(b, np.nan)
        for i, (rows, veh) in enumerate(self.seat_rows):
            tgt = self.targets[i]
            if tgt is not None:
                v = np.where(veh, state[rows, 3], state[rows, 1])
                act = _target_action(v, tgt)
                pt[rows[~veh]] = tgt[~veh]
                vt[rows[veh]] = tgt[veh]
            else:
                act = self.last_actions[i]
            pa[rows[~veh]] = act[~veh]
            va[rows[veh]] = act[veh]
        return pa, va, pt, vt

    async def step(self) -> bool:
        """Decide, record, and simulate one frame unless play is over; returns
        :attr:`finished`."""
        if self.finished:
            return True
        if self.horizon is not None and self.step_no >= self.horizon:
            self.finished = True
            return True
        state = self.game.state()
        await self._decide(state)
        pa, va, pt, vt = self._actions(state)
        if self.record:
            self._rec[0].append(pa)
            self._rec[1].append(va)
            self._rec[2].append(state)
            if pt is not None:
                self._rec[3].append(pt)
                self._rec[4].append(vt)
        game, loop = self.game, self._loop
        if game.done:
            self.finished = True
            return True
        game.step(pa, va, pt, vt)
        self.step_no += 1
        step = self.step_no
        loop.push(step, game.state())
        newly = (game.outcome != RUNNING) & (loop.end_step < 0)
        loop.end_step[newly] = step
        if loop.scored and (step % loop.score_every == 0 or game.done
                            or step - loop.scored_to >= loop.score_every):
            loop.score(step, self._keep)
        if self.on_step is not None:
            self.on_step(step, game.running)
        return False

    def step_sync(self) -> bool:
        """:meth:`step` for synchronous players (an awaitable answer is run to completion)."""

        coro = self.step()
        try:
            coro.send(None)
        except StopIteration as stop:
            return bool(stop.value)
        coro.close()
        raise RuntimeError("a player answered asynchronously: use `await Episode.step()`")

    def result(self) -> EpisodeResult:
        """What was played so far (call once :attr:`finished`)."""
        loop, game, step = self._loop, self.game, self.step_no
        if loop.scored:
            loop.score(step, self._keep)
        probs = None
        if self._keep is not None:
            last = self.horizon if self.horizon is not None else step
            if last > step:  # every game ended early: the rest of the horizon is the outcome
                self._keep[:, step + 1:last + 1] = one_hot_outcome(
                    game.outcome.astype(int))[:, None]
            probs = self._keep[:, :last + 1]
        ps, vs = game.scores()
        terminal = np.where(loop.end_step >= 0, loop.start_frame + loop.end_step, -1)
        ep = EpisodeResult(game.outcome.copy(), loop.end_step.copy(), terminal, step,
                           game.ped_change_frames.copy(), game.veh_change_frames.copy(), ps, vs,
                           probs)
        if self.record:
            pa, va, st, pt, vt = (list(x) for x in self._rec)
            if len(st) == step:  # stopped by the horizon: the last state had no decision
                st.append(game.state())
                pa.append(np.zeros(len(self.batch), np.int8))
                va.append(np.zeros(len(self.batch), np.int8))
                if self._any_target:
                    pt.append(np.full(len(self.batch), np.nan))
                    vt.append(np.full(len(self.batch), np.nan))
            ep.ped_actions = np.stack(pa, 1)
            ep.veh_actions = np.stack(va, 1)
            ep.states = np.stack(st, 1)
            if self._any_target:
                ep.ped_targets, ep.veh_targets = np.stack(pt, 1), np.stack(vt, 1)
        if loop.scored:
            ep.cum_entropy = loop.ring.cum[:, loop.ring.index(step)].copy()
        return ep


async def play(batch: GameBatch, assignments: Sequence[Assignment], *,
               config: GameConfig = DEFAULT_CONFIG, horizon: int | None = None,
               predictor: Predictor | None = None, score_every: int = SCORE_EVERY,
               keep_probs: bool = False, record: bool = False,
               on_choice: Callable[[int, int, Any, Choice], None] | None = None,
               on_step: Callable[[int, np.ndarray], None] | None = None) -> EpisodeResult:
    """Play B games, every (game, role) slot held by exactly one of ``assignments``.

    Args:
        batch: the games and their start states.
        assignments: policies and their slots.
        config: game constants.
        horizon: steps to play at most (``None``: until every game has ended; the game's own
            timeout, ``GameConfig.max_duration_s``, bounds it).
        predictor: the outcome model on (n, 20, 4) state windows; needed by policies that
            ``needs_outcomes`` and by ``keep_probs``.
        score_every: steps per outcome-model block.
        keep_probs: return the probabilities of every step (the open loop's scores).
        record: return per-step actions and states (closed-loop games as data).
        on_choice: ``(assignment index, step, observation, choice)`` after every decision.
        on_step: ``(step, running mask)`` after every simulated frame (progress bars).

    Returns:
        The :class:`EpisodeResult`.

    Raises:
        ValueError: a slot with no policy or with two; a policy needs outcomes and no
            predictor is given.
    """
    ep = Episode(batch, assignments, config=config, horizon=horizon, predictor=predictor,
                 score_every=score_every, keep_probs=keep_probs, record=record,
                 on_choice=on_choice, on_step=on_step)
    while not await ep.step():
        pass
    return ep.result()


def first_observation(batch: GameBatch, rows, role_is_veh,
                      config: GameConfig = DEFAULT_CONFIG):
    """The :class:`~harness.types.Observation` of slots ``(rows, role_is_veh)`` at the start
    frame, without playing (e.g. to render the prompt an agent taking over would see). With
    the batch's history probabilities and cumulative entropy, its outcome fields are set."""
    loop = LoopState(batch, config, None, SCORE_EVERY)
    rows = np.asarray(rows, np.int64)
    return SlotObservation(loop, rows, np.asarray(role_is_veh, bool), 0, loop.game.state())


def play_sync(batch: GameBatch, assignments: Sequence[Assignment], **kw) -> EpisodeResult:
    """:func:`play` for policies that answer synchronously (no event loop needed)."""
    ep = Episode(batch, assignments, **kw)
    while not ep.step_sync():
        pass
    return ep.result()
