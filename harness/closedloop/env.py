"""Reinforcement-learning environments of the game (Supp. Note 7.1), on the one episode loop.

* :class:`~harness.closedloop.parallel_env.PedVehParallelEnv` (its own module, on this one's
  machinery): a PettingZoo ``ParallelEnv`` whose two agents, ``pedestrian`` and ``vehicle``,
  are both learners;
* :class:`PedVehEnv`: a Gymnasium ``Env`` with one learner against an opponent drawn per
  episode from a pool of registered policies (:func:`harness.policies.resolve`), the
  opponent randomisation of Supp. Note 7.1.

Both drive one game of :class:`harness.game.episode.Episode`: the learners' slots are
:class:`~harness.game.episode.ExternalPolicy` slots whose actions are set before each step, and
the opponent is any :class:`~harness.types.Policy`, on its own decision clock.

Spaces (identical for both roles):

* action ``Discrete(3)``: index 0, 1, 2 = {con, acc, dec} (eq. S4), applied for one frame
  (dt = 0.05 s; RL policies decide every frame);
* observation ``Box(20, 10)`` float32: the student's window of Supp. Note 5.1 (eq. S3) from the
  agent's own perspective, **unscaled** (m, m/s, s; see
  :data:`harness.policies.student_net.STUDENT_FEATURES`). The min-max scaling of a student is
  part of the network that reads it (:mod:`harness.rl.policy`), so the environment does not
  depend on a student.

Reward: pluggable (:class:`Reward`, a function of one :class:`Transition`); by default
:class:`FinalScore`, the agent's own game score (eq. S1) at the terminal step and 0 before.
A game that ends (first passage, collision, or the game's own timeout cap) is ``terminated``;
``max_steps`` (``max_cycles`` for PettingZoo) ends it ``truncated``.

Initial conditions are uniform over the ranges of Supp. Note 1.3
(:func:`harness.game.random_conditions`); ``reset(options={"initial": (ped_x0, veh_y0, ped_v0,
veh_v0)})`` sets them.
"""

from __future__ import annotations

import asyncio
import copy
import inspect
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from harness.game import ACC, DEC, DEFAULT_CONFIG, HOLD, RUNNING, GameConfig, random_conditions
from harness.game.episode import Assignment, Episode, ExternalPolicy, GameBatch, Predictor
from harness.norms.svo import svo_angles
from harness.policies.student_net import N_STUDENT_FEATURES, WINDOW, student_features, window_frames
from harness.types import Policy, role_name

#: Action names in index order (eq. S4).
ACTIONS: tuple[str, str, str] = ("con", "acc", "dec")
#: Action index -> per-frame action code of the simulation.
ACTION_CODES = np.array([HOLD, ACC, DEC], dtype=np.int8)
#: PettingZoo agent names.
AGENTS: tuple[str, str] = ("pedestrian", "vehicle")
AGENT_ROLES = {"pedestrian": "ped", "vehicle": "veh"}


def observation_space(config: GameConfig = DEFAULT_CONFIG) -> spaces.Box:
    """The (20, 10) float32 box of the unscaled student window.

    Bounds per feature (Supp. Note 5.1 order): positions from minus twice the farthest average
    start (-60 m) to the farthest destination plus one frame at top speed (5.3 m); distances
    [0, 60] m; speeds [0, max v_max] (6 m/s); times to the intersection [0, 10] s; elapsed
    time [0, max_duration_s] (60 s); role {0, 1}.
    """
    far = 2.0 * max(abs(config.ped.start), abs(config.veh.start))
    vmax = max(config.ped.v_max, config.veh.v_max)
    top = max(config.ped.destination, config.veh.destination) + vmax * config.dt
    lo_f = [-far, 0.0, 0.0, 0.0, -far, 0.0, 0.0, 0.0, 0.0, 0.0]
    hi_f = [top, vmax, far, 10.0, top, vmax, far, 10.0, config.max_duration_s, 1.0]
    lo = np.broadcast_to(np.asarray(lo_f, np.float32), (WINDOW, N_STUDENT_FEATURES))
    hi = np.broadcast_to(np.asarray(hi_f, np.float32), (WINDOW, N_STUDENT_FEATURES))
    return spaces.Box(low=lo.copy(), high=hi.copy(), dtype=np.float32)


@dataclass(frozen=True)
class Transition:
    """One decision step of one agent: s_t, a_t, s_{t+1} and what rewards read (Supp. Note 7.2).

    Attributes:
        role_is_veh: the agent's role.
        action, prev_action: a_t and a_{t-1} as indices of :data:`ACTIONS` (a_{-1} = con).
        initial: (4,) the game's ``ped_x0, veh_y0, ped_v0, veh_v0`` (m, m/s).
        state, next_state: (4,) ``ped_x, ped_v, veh_y, veh_v`` at t and t + 1.
        t, next_t: their game times, s.
        probs, next_probs: (3,) outcome-model probabilities (P, V, C) of the windows ending at
            t and t + 1 (eq. S9); at a game's terminal frame the realised outcome, one-hot (the
            episode loop's rule); ``None`` without an outcome model.
        cum_entropy, next_cum_entropy: cumulative game entropy at t and t + 1, bit·s.
        terminal: whether the game ended at t + 1.
        outcome: the outcome code at t + 1 (``RUNNING`` while running).
        ego_score, opp_score: both scores (eq. S1) when terminal, else ``None``.
    """

    role_is_veh: bool
    action: int
    prev_action: int
    initial: np.ndarray
    state: np.ndarray
    next_state: np.ndarray
    t: float
    next_t: float
    probs: np.ndarray | None
    next_probs: np.ndarray | None
    cum_entropy: float | None
    next_cum_entropy: float | None
    terminal: bool
    outcome: int
    ego_score: float | None = None
    opp_score: float | None = None


class Reward(Protocol):
    """A reward function of one transition (stateless: everything it reads is in it).

    Attributes:
        name: shown in metadata.
        needs_outcomes: the transition must carry outcome-model probabilities.
    """

    name: str
    needs_outcomes: bool

    def __call__(self, tr: Transition) -> float:  # pragma: no cover - protocol
        ...


class FinalScore:
    """The agent's own final score (eq. S1, Table S4) at the terminal step; 0 before."""

    name = "score"
    needs_outcomes = False

    def __call__(self, tr: Transition) -> float:
        return float(tr.ego_score) if tr.terminal and tr.ego_score is not None else 0.0


@dataclass(frozen=True)
class _View:
    """What one slot sees after a step: the features and the quantities rewards read."""

    obs: np.ndarray
    state: np.ndarray
    t: float
    probs: np.ndarray | None
    cum_entropy: float | None


class _Match:
    """One game on the episode loop: learner slots set from outside, an optional opponent."""

    def __init__(self, initial: np.ndarray, learners: Sequence[bool], opponent: Policy | None,
                 opponent_seed: int, predictor: Predictor | None, config: GameConfig) -> None:
        self.initial = np.asarray(initial, float)
        self.config = config
        batch = GameBatch.from_initial(*[[v] for v in self.initial], game_id=["rl-000000"])
        self.learners = [bool(v) for v in learners]
        self.ext = [ExternalPolicy(AGENTS[int(v)], needs_outcomes=predictor is not None)
                    for v in self.learners]
        asg = [Assignment.role(e, v, 1) for e, v in zip(self.ext, self.learners, strict=True)]
        if opponent is not None:
            asg.append(Assignment.role(opponent, not self.learners[0], 1, seed=opponent_seed))
        self.ep = Episode(batch, asg, config=config, predictor=predictor)
        # players that answer asynchronously (LLM policies) are stepped on an event loop
        self._async = any(inspect.iscoroutinefunction(getattr(p, "act", None))
                          for p in self.ep.players)
        self._aloop = None

    def view(self, i: int) -> _View:
        o = self.ep.observation(i)
        veh = np.array([self.learners[i]])
        feats = student_features(o.window, window_frames(o.frame), veh, self.config)[0]
        probs = None if o.probs is None else np.asarray(o.probs[0, -1], float).copy()
        cum = None if o.cum_entropy is None else float(o.cum_entropy[0, -1])
        return _View(feats, np.asarray(o.state[0], float).copy(),
                     float(o.frame[0] * self.config.dt), probs, cum)

    def step(self, indices: Sequence[int]) -> None:
        for e, a in zip(self.ext, indices, strict=True):
            e.values[:] = ACTION_CODES[a]
        if self._async:
            if self._aloop is None:
                self._aloop = asyncio.new_event_loop()
            self._aloop.run_until_complete(self.ep.step())
        else:
            self.ep.step_sync()

    def close(self) -> None:
        if self._aloop is not None:
            self._aloop.close()
            self._aloop = None

    @property
    def outcome(self) -> int:
        return int(self.ep.game.outcome[0])

    def scores(self) -> tuple[float, float]:
        ps, vs = self.ep.game.scores()
        return float(ps[0]), float(vs[0])

    def svo_sum(self, view: _View, v_mean: float) -> float:
        s, i = view.state, self.initial
        return float(svo_angles(s[0], s[1], s[2], s[3], view.t, i[0], i[1], i[2], i[3],
                                self.config, v_mean)[2])


def _check_action(space: spaces.Discrete, action, who: str) -> int:
    try:
        a = int(np.asarray(action).reshape(()))
    except (TypeError, ValueError):
        raise ValueError(f"{who}: action {action!r} is not one index of {{0, 1, 2}} "
                         f"(= {', '.join(ACTIONS)})") from None
    if not space.contains(np.int64(a)):
        raise ValueError(f"{who}: action {a} outside {{0, 1, 2}} (= {', '.join(ACTIONS)})")
    return a


def _initial_from(options: dict | None, rng: np.random.Generator, config: GameConfig,
                  space: spaces.Box) -> np.ndarray:
    """Uniform initial conditions (Supp. Note 1.3), or ``options["initial"]`` (always drawn, so
    that the generator advances the same way either way)."""
    c = random_conditions(rng, 1, config)
    init = np.array([c["ped_x0"][0], c["veh_y0"][0], c["ped_v0"][0], c["veh_v0"][0]])
    if options and options.get("initial") is not None:
        given = np.asarray(options["initial"], float).reshape(-1)
        if given.shape != (4,):
            raise ValueError("options['initial']: expected 4 values ped_x0, veh_y0, ped_v0, "
                             f"veh_v0, got {given.tolist()}")
        lo = space.low[0]
        ok = (lo[0] <= given[0] < 0 and lo[0] <= given[1] < 0
              and 0 <= given[2] <= config.ped.v_max and 0 <= given[3] <= config.veh.v_max)
        if not ok:
            raise ValueError(f"options['initial'] {given.tolist()}: positions must lie in "
                             f"[{lo[0]:g}, 0) m and speeds within the roles' ranges")
        init = given
    return init


def _transition(veh: bool, a: int, prev: int, init: np.ndarray, before: _View, after: _View,
                match: _Match) -> Transition:
    outcome = match.outcome
    terminal = outcome != RUNNING
    ego = opp = None
    if terminal:
        ps, vs = match.scores()
        ego, opp = (vs, ps) if veh else (ps, vs)
    return Transition(veh, a, prev, init, before.state, after.state, before.t, after.t,
                      before.probs, after.probs, before.cum_entropy, after.cum_entropy,
                      terminal, outcome, ego, opp)


def _step_info(match: _Match, view: _View, v_mean: float) -> dict[str, Any]:
    info: dict[str, Any] = {"t": view.t, "svo_sum": match.svo_sum(view, v_mean)}
    if view.probs is not None:
        info["p_col"] = float(view.probs[2])
        info["cum_entropy"] = float(view.cum_entropy)
    return info


def _final_info(info: dict[str, Any], match: _Match, veh: bool) -> None:
    from harness.game.scoring import OUTCOME_NAMES

    outcome = match.outcome
    if outcome != RUNNING:
        ps, vs = match.scores()
        info["outcome"] = OUTCOME_NAMES[outcome]
        info["score"], info["opponent_score"] = (vs, ps) if veh else (ps, vs)


class PedVehEnv(gym.Env):
    """One learner against a registered policy, drawn per episode (Supp. Note 7.1).

    An opponent that answers asynchronously (``llm:`` policies, which wait for their provider
    in simulated time) is stepped on the environment's own event loop.

    Each :meth:`reset` draws, from the environment's generator: the opponent (uniform over
    the pool), the learner's role (``role="random"``: pedestrian or vehicle with probability
    1/2), the initial conditions (uniform, Supp. Note 1.3) and the opponent's seed. So a
    seeded reset fixes the whole episode. ``options`` may fix ``opponent`` (index or name),
    ``role`` and ``initial``.

    Args:
        opponents: the pool (one policy, or several).
        role: ``"ped"``, ``"veh"`` or ``"random"``.
        reward: the reward (default :class:`FinalScore`).
        predictor: outcome model on (n, 20, 4) state windows (needed by rewards and opponents
            that need outcomes; :func:`harness.openloop.session.make_predictor`).
        config: game constants.
        v_mean: v_mean of the SVO (eq. 2; the outcome model's ``v_mean``), m/s.
        max_steps: truncate an episode after this many steps (``None``: the game's own end).
    """

    metadata = {"render_modes": []}

    def __init__(self, opponents: Policy | Sequence[Policy], *, role: str = "random",
                 reward: Reward | None = None, predictor: Predictor | None = None,
                 config: GameConfig = DEFAULT_CONFIG, v_mean: float | None = None,
                 max_steps: int | None = None) -> None:
        pool = [opponents] if hasattr(opponents, "start") else list(opponents)
        if not pool:
            raise ValueError("PedVehEnv: the opponent pool is empty")
        if role not in ("ped", "veh", "random"):
            raise ValueError(f"PedVehEnv: role {role!r}; expected ped, veh or random")
        self.reward = reward if reward is not None else FinalScore()
        needs = [p.name for p in pool if p.needs_outcomes]
        if predictor is None and (self.reward.needs_outcomes or needs):
            who = ", ".join(needs) or f"reward {self.reward.name!r}"
            raise ValueError(f"PedVehEnv: {who} needs the outcome model (give predictor=)")
        self.pool, self.role, self.predictor, self.config = pool, role, predictor, config
        self.v_mean = config.svo_v_mean if v_mean is None else float(v_mean)
        self.max_steps = max_steps
        self.action_space = spaces.Discrete(len(ACTIONS))
        self.observation_space = observation_space(config)
        self.episodes = 0
        self._match: _Match | None = None
        self._episode_rng_state: dict | None = None
        self._options: dict | None = None
        self._actions: list[int] = []

    # -- episodes ------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._episode_rng_state = copy.deepcopy(self.np_random.bit_generator.state)
        return self._begin(options)

    def _begin(self, options: dict | None):
        rng = self.np_random
        k = int(rng.integers(len(self.pool)))
        veh = bool(rng.integers(2)) if self.role == "random" else self.role == "veh"
        init = _initial_from(options, rng, self.config, self.observation_space)
        opp_seed = int(rng.integers(2**31 - 1))
        if options:
            if options.get("opponent") is not None:
                k = self._opponent_index(options["opponent"])
            if options.get("role") is not None:
                if options["role"] not in ("ped", "veh"):
                    raise ValueError(f"options['role'] {options['role']!r}: expected ped or veh")
                veh = options["role"] == "veh"
        self._options = copy.deepcopy(options) if options else None
        self._veh, self._opponent = veh, self.pool[k]
        if self._match is not None:
            self._match.close()
        self._match = _Match(init, [veh], self._opponent, opp_seed, self.predictor, self.config)
        self._view = self._match.view(0)
        self._prev, self._actions, self._steps = 0, [], 0
        self.episodes += 1
        info = {"opponent": self._opponent.name, "role": role_name(veh),
                "initial": init.tolist()}
        info.update(_step_info(self._match, self._view, self.v_mean))
        return self._view.obs.copy(), info

    def _opponent_index(self, which) -> int:
        if isinstance(which, int | np.integer):
            if not 0 <= int(which) < len(self.pool):
                raise ValueError(f"options['opponent'] {which}: the pool has {len(self.pool)}")
            return int(which)
        names = [p.name.lower() for p in self.pool]
        if str(which).lower() not in names:
            raise ValueError(f"options['opponent'] {which!r} is not in the pool "
                             f"({', '.join(p.name for p in self.pool)})")
        return names.index(str(which).lower())

    def step(self, action):
        if self._match is None:
            raise RuntimeError("PedVehEnv.step() before reset()")
        if self._match.outcome != RUNNING:
            raise RuntimeError("PedVehEnv.step() after the episode ended: call reset()")
        a = _check_action(self.action_space, action, "PedVehEnv")
        before = self._view
        self._match.step([a])
        self._view = after = self._match.view(0)
        self._steps += 1
        self._actions.append(a)
        tr = _transition(self._veh, a, self._prev, self._match.initial, before, after,
                         self._match)
        self._prev = a
        reward = float(self.reward(tr))
        truncated = (not tr.terminal and self.max_steps is not None
                     and self._steps >= self.max_steps)
        info = _step_info(self._match, after, self.v_mean)
        info["opponent"] = self._opponent.name
        _final_info(info, self._match, self._veh)
        return after.obs.copy(), reward, tr.terminal, truncated, info

    def close(self) -> None:
        if self._match is not None:
            self._match.close()

    # -- exact resume (harness.rl checkpoints) ------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """What :meth:`restore` needs to rebuild the episode in progress exactly: the
        generator's state at its reset, its options and the learner's actions so far (the
        game, the opponents and the outcome model are deterministic given them)."""
        return {"rng_state": copy.deepcopy(self._episode_rng_state),
                "options": copy.deepcopy(self._options), "actions": list(self._actions),
                "episodes": self.episodes}

    def restore(self, snap: dict[str, Any]) -> np.ndarray:
        """Rebuild the episode of a :meth:`snapshot` by replaying it; returns the current
        observation."""
        if self._np_random is None:
            self.reset(seed=0)
        self.np_random.bit_generator.state = copy.deepcopy(snap["rng_state"])
        self._episode_rng_state = copy.deepcopy(snap["rng_state"])
        obs, _ = self._begin(snap["options"])
        for a in snap["actions"]:
            obs, *_ = self.step(a)
        self.episodes = int(snap["episodes"])
        return obs


__all__ = [
    "ACTIONS", "ACTION_CODES", "AGENTS", "FinalScore", "PedVehEnv", "Reward", "Transition",
    "observation_space",
]
