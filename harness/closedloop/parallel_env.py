"""Both players as learners (Supp. Note 7.1): a PettingZoo ``ParallelEnv`` on the one episode
loop, sharing the spaces, rewards and game machinery of :mod:`harness.closedloop.env`
(its docstring describes them)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from harness.closedloop.env import (
    ACTIONS,
    AGENTS,
    FinalScore,
    Reward,
    _check_action,
    _final_info,
    _initial_from,
    _Match,
    _step_info,
    _transition,
    observation_space,
)
from harness.game import DEFAULT_CONFIG, GameConfig
from harness.game.episode import Predictor


class PedVehParallelEnv(ParallelEnv):
    """Both players as learners: a PettingZoo ``ParallelEnv`` (agents ``pedestrian``,
    ``vehicle``).

    Args:
        reward: one reward for both agents, each from its own perspective (default
            :class:`FinalScore`).
        predictor: outcome model on (n, 20, 4) state windows (rewards that need outcomes).
        config: game constants.
        v_mean: v_mean of the SVO in ``infos`` (eq. 2), m/s.
        max_cycles: truncate after this many steps (``None``: the game's own end).
    """

    metadata = {"name": "harness_pedestrian_vehicle_v0", "render_modes": []}

    def __init__(self, reward: Reward | None = None, predictor: Predictor | None = None,
                 config: GameConfig = DEFAULT_CONFIG, v_mean: float | None = None,
                 max_cycles: int | None = None) -> None:
        self.reward = reward if reward is not None else FinalScore()
        if self.reward.needs_outcomes and predictor is None:
            raise ValueError(f"PedVehParallelEnv: reward {self.reward.name!r} needs the outcome "
                             "model (give predictor=)")
        self.predictor, self.config = predictor, config
        self.v_mean = config.svo_v_mean if v_mean is None else float(v_mean)
        self.max_cycles = max_cycles
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        box = observation_space(config)
        self._obs_spaces = {a: box for a in AGENTS}
        self._act_spaces = {a: spaces.Discrete(len(ACTIONS)) for a in AGENTS}
        self._rng = np.random.default_rng()
        self._match: _Match | None = None

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self._act_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        init = _initial_from(options, self._rng, self.config, self._obs_spaces["pedestrian"])
        self._match = _Match(init, [False, True], None, 0, self.predictor, self.config)
        self.agents = list(AGENTS)
        self._views = [self._match.view(0), self._match.view(1)]
        self._prev = [0, 0]
        self._steps = 0
        obs = {a: v.obs.copy() for a, v in zip(AGENTS, self._views, strict=True)}
        infos = {a: _step_info(self._match, v, self.v_mean)
                 for a, v in zip(AGENTS, self._views, strict=True)}
        return obs, infos

    def step(self, actions: dict[str, Any]):
        if self._match is None or not self.agents:
            raise RuntimeError("PedVehParallelEnv.step() with no live agents: call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"PedVehParallelEnv.step(): no action for {', '.join(missing)}")
        idx = [_check_action(self._act_spaces[a], actions[a], a) for a in AGENTS]
        before = self._views
        self._match.step(idx)
        self._views = after = [self._match.view(0), self._match.view(1)]
        self._steps += 1
        obs, rew, term, trunc, infos = {}, {}, {}, {}, {}
        for i, a in enumerate(AGENTS):
            tr = _transition(bool(i), idx[i], self._prev[i], self._match.initial, before[i],
                             after[i], self._match)
            obs[a] = after[i].obs.copy()
            rew[a] = float(self.reward(tr))
            term[a] = tr.terminal
            trunc[a] = (not tr.terminal and self.max_cycles is not None
                        and self._steps >= self.max_cycles)
            infos[a] = _step_info(self._match, after[i], self.v_mean)
            _final_info(infos[a], self._match, bool(i))
        self._prev = idx
        if any(term.values()) or any(trunc.values()):
            self.agents = []
        return obs, rew, term, trunc, infos

    def state(self) -> np.ndarray:
        """The global state ``ped_x, ped_v, veh_y, veh_v`` (m, m/s), float32."""
        if self._match is None:
            raise RuntimeError("PedVehParallelEnv.state() before reset()")
        return self._match.ep.game.state()[0].astype(np.float32)

    def close(self) -> None:
        if self._match is not None:
            self._match.close()
        self._match = None


__all__ = ["PedVehParallelEnv"]
