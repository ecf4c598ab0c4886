"""Statistics of closed-loop games (Methods 4.4; Figs. 4a-c, 5b, S13, S14).

A policy's *self-score* in a game is its own score, its *total score* the sum of both players'
scores (the paper's "mean total score"). Every slot a policy holds counts once: a self-play game
gives the policy two observations, one per role. Policies are ranked by mean self-score; adjacent
policies of the ranking are compared by Welch's t-test (``scipy.stats.ttest_ind(equal_var=False)``)
for both metrics, with the stars of Fig. 4 (* P < 0.05, ** P < 0.01, *** P < 0.001, n.s.).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from harness.stats.significance import stars


@dataclass(frozen=True)
class PolicyScores:
    """One policy's closed-loop summary (every slot it held).

    Attributes:
        name: the policy.
        n: slots (games x roles held).
        self_mean, self_sd: mean and s.d. (ddof 1) of its own scores.
        total_mean, total_sd: likewise of the games' total scores.
        collision_share, timeout_share: shares of its games that ended so.
    """

    name: str
    n: int
    self_mean: float
    self_sd: float
    total_mean: float
    total_sd: float
    collision_share: float
    timeout_share: float


@dataclass(frozen=True)
class WelchTest:
    """Welch's t-test between two adjacent policies of a ranking for one metric."""

    left: str
    right: str
    metric: str  # "self" | "total"
    diff: float  # left mean - right mean
    t: float
    p: float

    @property
    def stars(self) -> str:
        """Fig. 4's marks."""
        return stars(self.p)


def slot_scores(ped: np.ndarray, veh: np.ndarray, ped_score: np.ndarray, veh_score: np.ndarray,
                outcome: np.ndarray, name: str):
    """(self scores, total scores, outcomes) of every slot ``name`` held."""
    ps, vs = np.asarray(ped_score, float), np.asarray(veh_score, float)
    as_ped = np.asarray(ped) == name
    as_veh = np.asarray(veh) == name
    self_s = np.concatenate([ps[as_ped], vs[as_veh]])
    total = np.concatenate([(ps + vs)[as_ped], (ps + vs)[as_veh]])
    out = np.concatenate([np.asarray(outcome)[as_ped], np.asarray(outcome)[as_veh]])
    return self_s, total, out


def _sd(x: np.ndarray) -> float:
    return float(np.std(x, ddof=1)) if x.size > 1 else float("nan")


def policy_scores(names: Sequence[str], ped, veh, ped_score, veh_score, outcome
                  ) -> list[PolicyScores]:
    """Per-policy summaries, ranked by mean self-score (highest first, then name)."""
    rows = []
    for name in names:
        s, t, o = slot_scores(ped, veh, ped_score, veh_score, outcome, name)
        if s.size == 0:
            continue
        rows.append(PolicyScores(name, int(s.size), float(s.mean()), _sd(s), float(t.mean()),
                                 _sd(t), float(np.mean(o == "collision")),
                                 float(np.mean(o == "timeout"))))
    return sorted(rows, key=lambda r: (-r.self_mean, r.name))


def welch(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Welch's t statistic and two-sided p (``scipy.stats.ttest_ind(equal_var=False)``)."""
    from scipy import stats

    if x.size < 2 or y.size < 2:
        return float("nan"), float("nan")
    r = stats.ttest_ind(x, y, equal_var=False)
    return float(r.statistic), float(r.pvalue)


def adjacent_tests(ranking: Sequence[PolicyScores], ped, veh, ped_score, veh_score,
                   outcome) -> list[WelchTest]:
    """Welch's t-tests between neighbours of the ranking, self-score and total score."""
    out = []
    for a, b in zip(ranking, ranking[1:], strict=False):
        sa, ta, _ = slot_scores(ped, veh, ped_score, veh_score, outcome, a.name)
        sb, tb, _ = slot_scores(ped, veh, ped_score, veh_score, outcome, b.name)
        for metric, x, y in (("self", sa, sb), ("total", ta, tb)):
            t, p = welch(x, y)
            out.append(WelchTest(a.name, b.name, metric, float(x.mean() - y.mean()), t, p))
    return out


@dataclass(frozen=True)
class JointMatrix:
    """Mean pedestrian and vehicle scores per pairing (Figs. 4c, S14): rows = the pedestrian
    policy, columns = the vehicle policy; NaN where the pairing did not play."""

    names: tuple[str, ...]
    ped_mean: np.ndarray
    veh_mean: np.ndarray
    n: np.ndarray


def joint_matrix(names: Sequence[str], ped, veh, ped_score, veh_score) -> JointMatrix:
    """The joint-score matrix."""
    k = len(names)
    pm, vm = np.full((k, k), np.nan), np.full((k, k), np.nan)
    n = np.zeros((k, k), np.int64)
    ped, veh = np.asarray(ped), np.asarray(veh)
    ps, vs = np.asarray(ped_score, float), np.asarray(veh_score, float)
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            m = (ped == a) & (veh == b)
            if m.any():
                pm[i, j], vm[i, j], n[i, j] = ps[m].mean(), vs[m].mean(), int(m.sum())
    return JointMatrix(tuple(names), pm, vm, n)


@dataclass(frozen=True)
class SelfPlay:
    """A policy against an identical copy of itself (Fig. 5b)."""

    name: str
    n: int
    ped_mean: float
    veh_mean: float

    @property
    def total_mean(self) -> float:
        """Mean total score of the self-play games."""
        return self.ped_mean + self.veh_mean


def self_play(names: Sequence[str], ped, veh, ped_score, veh_score) -> list[SelfPlay]:
    """Self-play scores per role, ordered by increasing total score (Fig. 5b)."""
    jm = joint_matrix(names, ped, veh, ped_score, veh_score)
    out = [SelfPlay(a, int(jm.n[i, i]), float(jm.ped_mean[i, i]), float(jm.veh_mean[i, i]))
           for i, a in enumerate(names) if jm.n[i, i] > 0]
    return sorted(out, key=lambda s: (s.total_mean, s.name))


def without_self_play(ped, veh, *columns) -> tuple[np.ndarray, ...]:
    """The games between two different policies: ``(ped, veh, *columns)`` without the rows
    where one policy holds both slots (the pairwise games of Figs. 4b and S13; self-play is
    Fig. 5b's)."""
    ped, veh = np.asarray(ped), np.asarray(veh)
    keep = ped != veh
    return (ped[keep], veh[keep], *(np.asarray(c)[keep] for c in columns))


def summarise(name: str, self_scores, total_scores, outcomes) -> PolicyScores:
    """A :class:`PolicyScores` from slot arrays (e.g. the human-human baseline Hum.)."""
    s, t, o = (np.asarray(x) for x in (self_scores, total_scores, outcomes))
    return PolicyScores(name, int(s.size), float(s.mean()), _sd(s.astype(float)),
                        float(t.mean()), _sd(t.astype(float)), float(np.mean(o == "collision")),
                        float(np.mean(o == "timeout")))
