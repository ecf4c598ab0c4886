"""Condition-vs-baseline (Fig. 2) and adjacent-ablation (Fig. 5a) comparisons.

Scores are the per-keyframe metrics of :class:`harness.types.KeyframeResult`:
``collision_probability`` (p̄C) and ``first_passage_probability`` (p̄F) (Methods 4.2).
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from harness.stats.permutation import (
    N_RESAMPLES,
    PermutationResult,
    paired_permutation_test,
    unpaired_permutation_test,
)
from harness.stats.significance import arrow, holm, stars
from harness.types import KeyframeResult

#: The two open-loop metrics of Methods 4.2.
METRICS: tuple[str, str] = ("collision_probability", "first_passage_probability")
METRIC_LABELS: dict[str, str] = {
    "collision_probability": "p̄C",
    "first_passage_probability": "p̄F",
}

#: Ablation order of Fig. 5a (strategy ids are lower-case; 'va' = +AV, 'pa' = +AP, 'pv' = +PV).
ABLATION_ORDER: tuple[str, ...] = ("base", "a", "v", "p", "va", "pa", "pv", "hsn")
ABLATION_LABELS: dict[str, str] = {
    "base": "Base",
    "a": "+A",
    "v": "+V",
    "p": "+P",
    "va": "+AV",
    "pa": "+AP",
    "pv": "+PV",
    "hsn": "HSN",
}
#: Adjacent conditions of Fig. 5a: the Hasse diagram of the subset lattice of {A, V, P}
#: (an edge adds exactly one principle; HSN = {A, V, P}).
ABLATION_EDGES: tuple[tuple[str, str], ...] = (
    ("base", "a"),
    ("base", "v"),
    ("base", "p"),
    ("a", "va"),
    ("v", "va"),
    ("a", "pa"),
    ("p", "pa"),
    ("v", "pv"),
    ("p", "pv"),
    ("va", "hsn"),
    ("pa", "hsn"),
    ("pv", "hsn"),
)


@dataclass(frozen=True, slots=True)
class Comparison:
    """One test: ``condition`` against ``reference`` on one metric.

    ``diff`` = mean(condition) − mean(reference) over the keyframes used (``n`` pairs for the
    paired test). ``p_adjusted`` is the Holm-adjusted p when correction was requested, else the
    raw p. ``stars`` / ``arrow`` are computed from ``p_adjusted``.
    """

    reference: str
    condition: str
    metric: str
    diff: float
    p_value: float
    p_adjusted: float
    stars: str
    arrow: str
    n: int
    test: PermutationResult

    @property
    def significant(self) -> bool:
        """P (adjusted) < 0.05."""
        return bool(self.p_adjusted < 0.05)


def scores_by_agent(results: Iterable[KeyframeResult]) -> dict[str, dict[str, KeyframeResult]]:
    """Index results as ``agent -> keyframe_id -> KeyframeResult``.

    Raises:
        ValueError: if an (agent, keyframe_id) pair occurs twice.
    """
    out: dict[str, dict[str, KeyframeResult]] = {}
    for r in results:
        per = out.setdefault(r.agent, {})
        if r.keyframe_id in per:
            raise ValueError(f"duplicate result for agent {r.agent!r}, keyframe {r.keyframe_id!r}")
        per[r.keyframe_id] = r
    return out


def _seed_for(seed: int, *names: str) -> np.random.Generator:
    key = zlib.crc32("|".join(names).encode())
    return np.random.default_rng(np.random.SeedSequence([seed, key]))


def compare_scores(
    condition: dict[str, KeyframeResult],
    reference: dict[str, KeyframeResult],
    metric: str,
    *,
    condition_name: str = "condition",
    reference_name: str = "reference",
    paired: bool = True,
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
    n_boot: int | None = None,
) -> Comparison | None:
    """Test ``condition`` against ``reference`` on ``metric``.

    Paired: keyframes present in both, sorted by id. Unpaired: every keyframe of each.
    ``n_boot`` bootstrap resamples for the CIs (default ``N_BOOT`` = 2,000; 0 skips them).
    The generator is seeded from ``seed`` and the two names and the metric, so a test's
    result does not depend on which other tests run. Returns ``None`` when there is nothing
    to compare (no common keyframe).
    """
    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}; expected one of {METRICS}")
    rng = _seed_for(seed, reference_name, condition_name, metric)
    if paired:
        common = sorted(condition.keys() & reference.keys())
        if not common:
            return None
        x = np.array([getattr(condition[k], metric) for k in common])
        y = np.array([getattr(reference[k], metric) for k in common])
        res = paired_permutation_test(x, y, n_resamples=n_resamples, seed=rng, n_boot=n_boot)
        n = len(common)
    else:
        if not condition or not reference:
            return None
        x = np.array([getattr(r, metric) for r in condition.values()])
        y = np.array([getattr(r, metric) for r in reference.values()])
        res = unpaired_permutation_test(x, y, n_resamples=n_resamples, seed=rng, n_boot=n_boot)
        n = min(x.size, y.size)
    return Comparison(
        reference=reference_name,
        condition=condition_name,
        metric=metric,
        diff=res.statistic,
        p_value=res.p_value,
        p_adjusted=res.p_value,
        stars=stars(res.p_value),
        arrow=arrow(res.p_value, res.statistic),
        n=n,
        test=res,
    )


def apply_holm(comparisons: Sequence[Comparison]) -> list[Comparison]:
    """Holm-adjust one family of comparisons; stars and arrows are recomputed."""
    adj = holm([c.p_value for c in comparisons])
    out = []
    for c, p in zip(comparisons, adj, strict=True):
        out.append(
            Comparison(
                reference=c.reference,
                condition=c.condition,
                metric=c.metric,
                diff=c.diff,
                p_value=c.p_value,
                p_adjusted=p,
                stars=stars(p),
                arrow=arrow(p, c.diff),
                n=c.n,
                test=c.test,
            )
        )
    return out


def compare_to_baseline(
    results: Iterable[KeyframeResult],
    *,
    baseline: str = "human",
    metrics: Sequence[str] = METRICS,
    paired: bool = True,
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
    holm_correction: bool = False,
    n_boot: int | None = None,
) -> list[Comparison]:
    """Every other agent against the baseline on each metric (Fig. 2).

    The family for Holm's correction is every (agent, metric) test returned.

    Raises:
        ValueError: if the baseline agent has no results.
    """
    by_agent = scores_by_agent(results)
    if baseline not in by_agent:
        raise ValueError(f"baseline agent {baseline!r} has no results; agents: {sorted(by_agent)}")
    pairs = [(agent, baseline) for agent in sorted(by_agent) if agent != baseline]
    out = _compare_pairs(by_agent, pairs, metrics, paired=paired, n_resamples=n_resamples,
                         seed=seed, n_boot=n_boot)
    return apply_holm(out) if holm_correction else out


def _compare_pairs(by_agent, pairs: Iterable[tuple[str, str]], metrics: Sequence[str], *,
                   paired: bool, n_resamples: int, seed: int, n_boot: int | None
                   ) -> list[Comparison]:
    """``compare_scores`` of every (condition, reference) agent pair on every metric (pairs
    without a common keyframe left out)."""
    out: list[Comparison] = []
    for condition, reference in pairs:
        for m in metrics:
            c = compare_scores(by_agent[condition], by_agent[reference], m,
                               condition_name=condition, reference_name=reference,
                               paired=paired, n_resamples=n_resamples, seed=seed,
                               n_boot=n_boot)
            if c is not None:
                out.append(c)
    return out


def ablation_edges_present(strategies: Iterable[str]) -> list[tuple[str, str]]:
    """The edges of :data:`ABLATION_EDGES` whose both ends are in ``strategies``."""
    s = set(strategies)
    return [(a, b) for a, b in ABLATION_EDGES if a in s and b in s]


def ablation_comparisons(
    results: Iterable[KeyframeResult],
    *,
    metrics: Sequence[str] = METRICS,
    paired: bool = True,
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
    holm_correction: bool = False,
    n_boot: int | None = None,
) -> dict[str, list[Comparison]]:
    """Adjacent-condition tests of Fig. 5a, per model.

    For each model, every edge (left, right) of :data:`ABLATION_EDGES` with both strategies
    present is tested as right − left. Holm's family is one model's edges × metrics.

    Returns:
        ``model -> comparisons`` (``reference`` = left agent, ``condition`` = right agent).
    """
    res = list(results)
    by_agent = scores_by_agent(res)
    agent_of: dict[tuple[str, str], str] = {}
    for r in res:
        if r.model is not None and r.strategy is not None:
            agent_of[(r.model, r.strategy)] = r.agent
    models = sorted({m for m, _ in agent_of})
    out: dict[str, list[Comparison]] = {}
    for model in models:
        strategies = [s for (m, s) in agent_of if m == model]
        pairs = [(agent_of[(model, right)], agent_of[(model, left)])
                 for left, right in ablation_edges_present(strategies)]
        comps = _compare_pairs(by_agent, pairs, metrics, paired=paired,
                               n_resamples=n_resamples, seed=seed, n_boot=n_boot)
        if comps:
            out[model] = apply_holm(comps) if holm_correction else comps
    return out
