"""Closed-loop games between two policies (Methods 4.4): initial conditions, one pairing, data.

A closed-loop game is the episode loop (:func:`harness.game.episode.play`) from frame 0 to the
game's end, both slots held by policies, scored by the game's own scores (eq. S1, Table S4).

Initial conditions:

* ``paper``: the nine factorial conditions of Table S3 (position x speed), cycled in order;
* ``uniform``: positions and speeds uniform over their ranges (Supp. Note 1.3, as the paper's
  round robin does), ``harness.game.random_conditions``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from harness.data.dataset import Dataset, dataset_from_actions
from harness.game import DEFAULT_CONFIG, GameConfig, factorial_conditions, random_conditions
from harness.game.episode import EpisodeResult, GameBatch, Predictor, pairing, play
from harness.game.scoring import COLLISION, OUTCOME_NAMES, RUNNING, TIMEOUT
from harness.types import Policy, role_name

Conditions = Literal["paper", "uniform"]
CONDITION_SETS: tuple[str, str] = ("paper", "uniform")


def initial_conditions(kind: str, n: int, seed: int,
                       config: GameConfig = DEFAULT_CONFIG) -> dict[str, np.ndarray]:
    """``n`` initial conditions: (n,) arrays ``ped_x0, veh_y0, ped_v0, veh_v0`` and the
    Table S3 level names ``position_condition`` / ``speed_condition`` ("" for uniform draws).

    Raises:
        ValueError: an unknown kind.
    """
    if kind == "paper":
        conds = factorial_conditions()
        pick = [conds[i % len(conds)] for i in range(n)]
        return {"ped_x0": np.array([c.ped_x0 for c in pick]),
                "veh_y0": np.array([c.veh_y0 for c in pick]),
                "ped_v0": np.array([c.ped_v0 for c in pick]),
                "veh_v0": np.array([c.veh_v0 for c in pick]),
                "position_condition": np.array([c.position_condition for c in pick], object),
                "speed_condition": np.array([c.speed_condition for c in pick], object)}
    if kind == "uniform":
        d = random_conditions(np.random.default_rng(seed), n, config)
        return {k: d[k] for k in ("ped_x0", "veh_y0", "ped_v0", "veh_v0")} | {
            "position_condition": np.full(n, "", object),
            "speed_condition": np.full(n, "", object)}
    raise ValueError(f"unknown initial conditions {kind!r}; expected one of "
                     f"{', '.join(CONDITION_SETS)}")


@dataclass
class PairingResult:
    """N games of one pairing (``ped`` policy as the pedestrian, ``veh`` as the vehicle).

    Attributes:
        ped, veh: the policies' names.
        initial: (N, 4) ``ped_x0, veh_y0, ped_v0, veh_v0``.
        episode: the loop's result (outcomes, scores, recorded actions).
        game_id: (N,) ids.
        meta: per-game text columns (conditions, players).
    """

    ped: str
    veh: str
    initial: np.ndarray
    episode: EpisodeResult
    game_id: np.ndarray
    meta: dict[str, np.ndarray]

    @property
    def outcome_names(self) -> list[str]:
        """Outcome per game (``running`` if the game's cap was not reached: never here)."""
        return [OUTCOME_NAMES[o] if o != RUNNING else "running" for o in self.episode.outcome]

    def dataset(self, name: str | None = None, synthetic: bool = True,
                config: GameConfig = DEFAULT_CONFIG) -> Dataset:
        """The games in the documented data format (``harness data verify`` re-simulates
        them exactly: a target-speed player's targets are kept with its actions, since a frame
        that lands on a target is no key press)."""
        ep, i = self.episode, self.initial
        return dataset_from_actions(i[:, 0], i[:, 1], i[:, 2], i[:, 3], ep.ped_actions,
                                    ep.veh_actions, game_id=self.game_id, meta=self.meta,
                                    name=name or f"closed loop: {self.ped} vs {self.veh}",
                                    synthetic=synthetic, config=config,
                                    ped_targets=ep.ped_targets, veh_targets=ep.veh_targets)

    def summary(self) -> dict[str, float]:
        """Means over the games: scores, total, collision and timeout shares, duration (s)."""
        ep = self.episode
        return {"games": int(len(ep.outcome)),
                "ped_score": float(np.mean(ep.ped_score)),
                "veh_score": float(np.mean(ep.veh_score)),
                "total_score": float(np.mean(ep.ped_score + ep.veh_score)),
                "collision_share": float(np.mean(ep.outcome == COLLISION)),
                "timeout_share": float(np.mean(ep.outcome == TIMEOUT)),
                "ped_first_share": float(np.mean(ep.outcome == 0)),
                "mean_duration_s": float(np.mean(ep.terminal_frame) * DEFAULT_CONFIG.dt)}


async def play_pairing(ped: Policy, veh: Policy, n_games: int, *, seed: int = 0,
                       conditions: str = "uniform", condition_seed: int | None = None,
                       config: GameConfig = DEFAULT_CONFIG, predictor: Predictor | None = None,
                       id_prefix: str = "", record: bool = True,
                       on_step: Callable[[int, np.ndarray], None] | None = None,
                       decision_log: list[dict] | None = None) -> PairingResult:
    """``n_games`` complete games of ``ped`` (pedestrian) against ``veh`` (vehicle).

    Args:
        ped, veh: the policies (the same object twice = self-play, one player in both slots).
        n_games: games to play.
        seed: seeds the policies' randomness (``Seats.seed``).
        conditions: ``paper`` or ``uniform``.
        condition_seed: seed of the uniform draws (default ``seed``); the same seed gives
            every pairing of a tournament the same initial conditions.
        predictor: the outcome model, for policies that need it (LLMs).
        id_prefix: prefix of the game ids.
        record: keep the actions (needed for :meth:`PairingResult.dataset`).
        on_step: progress hook of the loop.
        decision_log: if given, every detailed decision (an LLM's answers) is appended as a
            dict: game id, frame, role, policy, target speed, raw answer, violation, usage.
    """
    ic = initial_conditions(conditions, n_games, seed if condition_seed is None
                            else condition_seed, config)
    ids = np.array([f"{id_prefix}g{i:05d}" for i in range(n_games)], dtype=object)
    meta = {"position_condition": ic["position_condition"],
            "speed_condition": ic["speed_condition"],
            "ped_player": np.full(n_games, ped.name, object),
            "veh_player": np.full(n_games, veh.name, object)}
    batch = GameBatch.from_initial(ic["ped_x0"], ic["veh_y0"], ic["ped_v0"], ic["veh_v0"],
                                   game_id=ids, meta=dict(meta))
    seats = pairing(ped, veh, n_games, seed)

    def log(i: int, step: int, obs, choice) -> None:
        if choice.decisions is None or decision_log is None:
            return
        a = seats[i]
        for j, d in enumerate(choice.decisions):
            if d is None:
                continue
            veh_slot = bool(a.role_is_veh[j])
            u = d.usage
            decision_log.append({
                "policy": a.policy.name, "game_id": str(ids[a.game[j]]),
                "frame": int(obs.frame[j]), "role": role_name(veh_slot),
                "current_speed": float(obs.current_speed[j]), "target_speed": d.target_speed,
                "raw_answer": d.raw_answer, "violation": d.violation,
                "prompt_hash": d.prompt_hash, "prompt_tokens": u.prompt_tokens,
                "completion_tokens": u.completion_tokens, "cost_usd": u.cost_usd,
                "latency_s": u.latency_s, "source": d.source})

    ep = await play(batch, seats, config=config, predictor=predictor, record=record,
                    on_step=on_step, on_choice=log if decision_log is not None else None)
    return PairingResult(ped.name, veh.name, batch.initial, ep, ids, meta)
