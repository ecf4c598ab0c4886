"""RL-Base against RL-HSN across seeds (docs/rl.md "Seeds"): training metrics, games against
reference opponents with Welch tests, and the HSN reward's terms per episode (the ablation).

* :func:`training_summary`: Fig. S12's metrics over the last updates of a run
  (``training.csv``): the outcome model's collision probability beside the real collision
  share, the SVO sum, the cumulative entropy, the score.
* :func:`play_against`: an agent ``rl:DIR`` against each reference opponent in both roles
  (uniform initial conditions, Supp. Note 1.3): per-game self-score, total score, outcome.
* :func:`episode_terms`: per-episode sums of each weighted term of the HSN reward (eq. S16,
  Table S9) for any actor (a trained agent, or a fixed action), at two values of E_0; what
  would have to separate the agents if HSN does not.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.closedloop.env import Transition
from harness.rl.metrics import read_rows
from harness.rl.rewards import NormReward, coefficients

#: Opponents of the evaluation: the robots, the imitation students and hold.
REFERENCE_OPPONENTS: tuple[str, ...] = ("robot-aggressive", "robot-neutral", "robot-yielding",
                                        "student:hum", "student:h1-2", "student:h1-4",
                                        "student:h1-6", "hold")


def training_summary(run_dir: str | Path, last: int = 25) -> dict[str, float]:
    """Means over the last ``last`` updates of ``training.csv`` (NaN-skipping).

    Raises:
        FileNotFoundError: no ``training.csv`` in ``run_dir``.
    """
    path = Path(run_dir) / "training.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no training.csv (not a training run?)")
    rows = read_rows(path)[-last:]
    out = {"updates": float(rows[-1]["update"]) if rows else math.nan,
           "timesteps": float(rows[-1]["timesteps"]) if rows else math.nan,
           "wall_s": float(rows[-1]["wall_s"]) if rows else math.nan}
    for k in ("collision_probability", "collision_share", "svo_sum", "cum_entropy", "score"):
        v = np.array([r[k] for r in rows], float)
        out[k] = float(np.nanmean(v)) if np.isfinite(v).any() else math.nan
    return out


@dataclass
class Games:
    """One agent's games against the reference opponents (its slot of each game)."""

    agent: str
    opponent: np.ndarray
    self_score: np.ndarray
    total_score: np.ndarray
    collision: np.ndarray

    def by_opponent(self) -> dict[str, dict[str, float]]:
        """Mean self-score, total score and collision share per opponent."""
        out = {}
        for o in dict.fromkeys(self.opponent.tolist()):
            m = self.opponent == o
            out[o] = {"self": float(self.self_score[m].mean()),
                      "total": float(self.total_score[m].mean()),
                      "collision": float(self.collision[m].mean())}
        return out


def play_against(agent: str, opponents: Sequence[str] = REFERENCE_OPPONENTS,
                 games: int = 100, seed: int = 0) -> Games:
    """``games`` games per role against each opponent (the same uniform initial conditions
    for every agent: ``condition_seed`` = ``seed``)."""
    from harness.closedloop.matches import play_pairing
    from harness.game.scoring import COLLISION
    from harness.policies import resolve

    me = resolve(agent)
    opp, s, t, c = [], [], [], []
    for name in opponents:
        o = resolve(name)
        a = asyncio.run(play_pairing(me, o, games, seed=seed, record=False))
        b = asyncio.run(play_pairing(o, me, games, seed=seed, record=False))
        for ep, mine in ((a.episode, a.episode.ped_score), (b.episode, b.episode.veh_score)):
            opp += [name] * len(mine)
            s.append(mine)
            t.append(ep.ped_score + ep.veh_score)
            c.append(ep.outcome == COLLISION)
    return Games(agent, np.array(opp, object), np.concatenate(s), np.concatenate(t),
                 np.concatenate(c))


class _TermRecorder:
    """A reward (:class:`harness.closedloop.env.Reward`) that returns RL-HSN's reward and
    keeps each weighted term's sum over the episode, with the entropy term also at a second
    E_0."""

    needs_outcomes = True

    def __init__(self, e0: float, e0_alt: float, v_mean: float) -> None:
        self.hsn = NormReward("hsn", coefficients("hsn", e0), v_mean=v_mean)
        self.alt = NormReward("hsn", coefficients("hsn", e0_alt), v_mean=v_mean)
        self.base = NormReward("base", coefficients("base"), v_mean=v_mean)
        self.name = "hsn-terms"
        self.sums: dict[str, float] = {}

    def __call__(self, tr: Transition) -> float:
        terms = self.hsn.terms(tr)
        extra = {"entropy_penalty_alt_e0": self.alt.terms(tr)["entropy_penalty"],
                 "base_return": self.base(tr)}
        for k, v in (terms | extra).items():
            self.sums[k] = self.sums.get(k, 0.0) + v
        return float(sum(terms.values()))


def episode_terms(actor: Callable[[np.ndarray], int], opponents: Sequence[str],
                  episodes: int, seed: int = 0, paper_e0: float = 5.27,
                  outcome_model: str | None = None) -> list[dict[str, float]]:
    """Per-episode sums of each weighted HSN term (and RL-Base's return) for ``actor``.

    Args:
        actor: observation (20, 10) -> action index (0 con, 1 acc, 2 dec).
        opponents: registry names, one drawn per episode.
        episodes: episodes to play (seeded resets ``seed`` .. ``seed + episodes - 1``).
        paper_e0: the second E_0 (the paper's 5.27) of ``entropy_penalty_alt_e0``.
        outcome_model: outcome-model directory (default: the shipped one, whose recomputed
            threshold is the first E_0).

    Returns:
        One dict per episode: each term's sum (``terminal`` = beta x own score), ``hsn_return``,
        ``base_return``, ``entropy_penalty_alt_e0``, ``collision`` (0/1), ``score``,
        ``opponent``.
    """
    from harness.closedloop.env import PedVehEnv
    from harness.norms.outcome_model import load_outcome_model
    from harness.openloop.session import make_predictor
    from harness.policies import resolve

    om = load_outcome_model(outcome_model)
    rec = _TermRecorder(om.entropy_threshold, paper_e0, om.v_mean)
    env = PedVehEnv([resolve(n) for n in opponents], reward=rec, predictor=make_predictor(om),
                    v_mean=om.v_mean)
    rows = []
    for k in range(episodes):
        obs, info = env.reset(seed=seed + k)
        rec.sums, total, done = {}, 0.0, False
        while not done:
            obs, r, term, trunc, info = env.step(int(actor(obs)))
            total += r
            done = term or trunc
        rows.append(rec.sums | {"hsn_return": total, "score": float(info["score"]),
                                "collision": float(info["outcome"] == "collision"),
                                "opponent": info["opponent"]})
    return rows


def sb3_actor(run_dir: str | Path) -> Callable[[np.ndarray], int]:
    """The trained agent of ``run_dir`` (``model.zip``), most probable action (as ``rl:``)."""
    from stable_baselines3 import PPO

    model = PPO.load(str(Path(run_dir) / "model.zip"), device="cpu")
    return lambda obs: int(model.predict(obs, deterministic=True)[0])


def welch(x, y) -> tuple[float, float]:
    """Welch's t and two-sided P (``scipy.stats.ttest_ind(equal_var=False)``)."""
    from scipy import stats

    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.size < 2 or y.size < 2:
        return math.nan, math.nan
    r = stats.ttest_ind(x, y, equal_var=False)
    return float(r.statistic), float(r.pvalue)


__all__ = ["Games", "REFERENCE_OPPONENTS", "episode_terms", "play_against", "sb3_actor",
           "training_summary", "welch"]
