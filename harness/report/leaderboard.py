"""Per-model leaderboards of the open-loop evaluation (Fig. 2, Fig. 5a, Fig. S9).

One row per LLM condition (``<model>/<strategy>``) and per reference agent (``human``,
``hold``, ``robot-*``; ``model is None``). Each row carries p̄C and p̄F (Methods 4.2), their
difference from the human baseline with the significance marks of Fig. 2, the action shares of
Supp. Note 4 (at the keyframe decisions, like the human reference: docs/decisions.md "Fig. S9
reference"), the protocol-violation rate and provider usage (over every decision).

Ranking rule (the paper's reading of Fig. 2: the best condition is the safest one that does not
pay for safety with assertiveness):

1. Tier 1: the baseline itself and every row whose p̄F is *not significantly below* the
   baseline's (two-sided permutation test, P ≥ 0.05 — Holm-adjusted when ``holm=True`` — or a
   difference ≥ 0). Tier 2: rows whose p̄F is significantly below the baseline's, and rows that
   could not be tested (no keyframe in common with the baseline).
2. Within a tier: lower mean p̄C first; ties by higher mean p̄F, then by agent name.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any, TypedDict

import numpy as np

from harness.stats.behaviour import (
    TransitionMatrix,
    action_shares,
    group_by_agent,
    human_action_shares,
    keyframe_decisions,
    transition_matrix,
    usage_summary,
    violation_rate,
)
from harness.stats.comparisons import (
    METRICS,
    Comparison,
    ablation_comparisons,
    apply_holm,
    compare_scores,
    scores_by_agent,
)
from harness.stats.permutation import N_BOOT, N_RESAMPLES, bootstrap_ci
from harness.types import DecisionRecord, KeyframeResult

SYNTHETIC_DISCLAIMER = (
    "SYNTHETIC DATA: these figures come from synthetic human-proxy data (a simulated "
    "participant population), not from the paper's human recordings."
)


class RunInfo(TypedDict, total=False):
    """What a report says about the data behind it.

    Keys: ``data_name`` (data set name), ``synthetic`` (True for the synthetic human-proxy
    population), ``data_hash``, ``n_keyframes``, ``run_id`` (several joined by ``", "`` when
    runs are combined).
    """

    data_name: str
    synthetic: bool
    data_hash: str
    n_keyframes: int
    run_id: str
    n_planned: int
    skipped: dict[str, str]


def dataset_line(run_info: RunInfo | None) -> str:
    """One line naming the data set, hash, keyframes and run, e.g. for a report header."""
    info = run_info or {}
    parts = [f"data set: {info.get('data_name', 'unknown')}"]
    if info.get("synthetic"):
        parts.append("(synthetic human-proxy)")
    if info.get("data_hash"):  # 12 hex digits name it; the full hash is in the JSON run info
        parts.append("hash " + ", ".join(h.strip()[:12] for h in str(info["data_hash"]).split(",")))
    if info.get("n_keyframes") is not None:
        parts.append(f"{info['n_keyframes']} keyframes")
    if info.get("run_id"):
        parts.append(f"run {info['run_id']}")
    return " · ".join(parts)


def disclaimer(run_info: RunInfo | None) -> str | None:
    """The synthetic-data disclaimer when ``run_info['synthetic']``, else ``None``."""
    return SYNTHETIC_DISCLAIMER if (run_info or {}).get("synthetic") else None


@dataclass(slots=True)
class LeaderboardRow:
    """One condition of the leaderboard.

    ``p_c`` / ``p_f`` are the mean p̄C / p̄F over the row's ``n_keyframes`` keyframes, with
    95 % percentile-bootstrap CIs. ``*_diff`` = row − baseline over the ``n_paired`` keyframes
    both have (paired test) or over all keyframes of each (unpaired); ``*_p`` the two-sided
    permutation p (Holm-adjusted when the leaderboard says so), ``*_mark`` stars + arrow of
    Fig. 2. The baseline's own comparison fields are ``None``. Usage fields are ``None`` for
    reference agents; ``cost_usd`` is also ``None`` for a model whose price is unknown (its
    ``calls`` are set: the reports show ``?``, JSON ``null``; unknown is never 0).
    """

    rank: int
    agent: str
    model: str | None
    strategy: str | None
    n_keyframes: int
    n_paired: int | None
    p_c: float
    p_c_ci_low: float
    p_c_ci_high: float
    p_c_diff: float | None
    p_c_diff_ci_low: float | None
    p_c_diff_ci_high: float | None
    p_c_p: float | None
    p_c_effect: float | None
    p_c_mark: str
    p_f: float
    p_f_ci_low: float
    p_f_ci_high: float
    p_f_diff: float | None
    p_f_diff_ci_low: float | None
    p_f_diff_ci_high: float | None
    p_f_p: float | None
    p_f_effect: float | None
    p_f_mark: str
    acc: float | None
    con: float | None
    dec: float | None
    n_decisions: int
    violation_rate: float | None
    calls: int | None
    tokens: int | None
    cost_usd: float | None
    latency_p50_s: float | None
    latency_p95_s: float | None
    tier: int = 1
    n_planned: int | None = None
    complete: bool = True
    failed_decisions: int = 0
    status: str = ""  # "incomplete (80 of 96 keyframes)", "skipped: <reason>", ...


COLUMNS: tuple[str, ...] = tuple(f.name for f in fields(LeaderboardRow))


@dataclass(slots=True)
class Leaderboard:
    """A ranked leaderboard plus what the reports draw.

    Attributes:
        rows: ranked rows (see the module docstring for the rule).
        run_info: the data set / run the numbers come from.
        baseline: the reference agent of the comparisons ("human").
        paired, holm, n_resamples, seed: how the tests were run.
        ablation: ``model -> adjacent-condition comparisons`` of Fig. 5a.
        transitions: ``agent -> human → agent transition matrix`` of Fig. S9.
        human_shares: Acc / Con / Dec shares of the recorded humans at the keyframes (the
            balanced reference of Supp. Note 4; docs/decisions.md "Fig. S9 reference").
        scores: ``agent -> metric -> per-keyframe values`` (for the plots; not serialised).
    """

    rows: list[LeaderboardRow]
    run_info: RunInfo
    baseline: str
    paired: bool
    holm: bool
    n_resamples: int
    seed: int
    ablation: dict[str, list[Comparison]] = field(default_factory=dict)
    transitions: dict[str, TransitionMatrix] = field(default_factory=dict)
    human_shares: dict[str, float] = field(default_factory=dict)
    scores: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    @property
    def disclaimer(self) -> str | None:
        """Synthetic-data disclaimer, or ``None`` for real data."""
        return disclaimer(self.run_info)

    @property
    def dataset_line(self) -> str:
        """The line naming the data set."""
        return dataset_line(self.run_info)

    def sorted_by(self, column: str, descending: bool | None = None) -> list[LeaderboardRow]:
        """Rows sorted by ``column`` (a :data:`COLUMNS` name); ``None`` values last.

        ``descending`` defaults to True for ``p_f`` (higher is better) and False for every
        other column (ascending: lower p̄C, cost, latency first; ``rank`` in rank order).

        Raises:
            ValueError: unknown column.
        """
        if column not in COLUMNS:
            raise ValueError(f"unknown sort column {column!r}; choose one of {', '.join(COLUMNS)}")
        desc = (column == "p_f") if descending is None else descending

        def present(r: LeaderboardRow) -> bool:
            v = getattr(r, column)
            return v is not None and not (isinstance(v, float) and math.isnan(v))

        have = [r for r in self.rows if present(r)]
        missing = [r for r in self.rows if not present(r)]
        have.sort(key=lambda r: (getattr(r, column), r.rank), reverse=desc)
        return have + missing

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: run info, disclaimer, settings, rows, ablation tests, transitions."""
        return {
            "run_info": dict(self.run_info),
            "dataset": self.dataset_line,
            "synthetic": bool(self.run_info.get("synthetic", False)),
            "disclaimer": self.disclaimer,
            "baseline": self.baseline,
            "test": "paired sign-flip" if self.paired else "unpaired two-sample",
            "holm": self.holm,
            "n_resamples": self.n_resamples,
            "seed": self.seed,
            "ranking_rule": RANKING_RULE,
            "rows": [asdict(r) for r in self.rows],
            "ablation": {
                model: [_comparison_dict(c) for c in comps]
                for model, comps in self.ablation.items()
            },
            "transitions": {
                agent: {
                    "classes": list(tm.classes),
                    "counts": tm.counts.tolist(),
                    "proportions": _nan_to_none(tm.proportions.tolist()),
                }
                for agent, tm in self.transitions.items()
            },
            "human_shares": self.human_shares,
        }


RANKING_RULE = (
    "Tier 1 = the baseline and rows whose p̄F is not significantly below the baseline's "
    "(two-sided permutation test, P >= 0.05, or a non-negative difference); tier 2 = the rest "
    "(p̄F significantly below, or untestable). Within a tier: lower p̄C first, then higher p̄F, "
    "then agent name."
)


def _nan_to_none(obj: Any) -> Any:
    if isinstance(obj, float) and math.isnan(obj):
        return None
    if isinstance(obj, list):
        return [_nan_to_none(o) for o in obj]
    return obj


def _comparison_dict(c: Comparison) -> dict[str, Any]:
    return {
        "reference": c.reference,
        "condition": c.condition,
        "metric": c.metric,
        "diff": c.diff,
        "p_value": c.p_value,
        "p_adjusted": c.p_adjusted,
        "mark": c.stars + c.arrow,
        "n": c.n,
        "effect_size": _nan_to_none(c.test.effect_size),
    }


def _f(v: float) -> float | None:
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def rank_rows(rows: Sequence[LeaderboardRow], baseline: str) -> list[LeaderboardRow]:
    """Assign ``tier`` and ``rank`` by the documented rule; returns the rows in rank order.

    Skipped models (no results) come last, in tier 3."""
    for r in rows:
        if r.status.startswith("skipped"):
            r.tier = 3
        elif r.agent == baseline:
            r.tier = 1
        elif r.p_f_p is None or r.p_f_diff is None:
            r.tier = 2
        else:
            below = r.p_f_p < 0.05 and r.p_f_diff < 0
            r.tier = 2 if below else 1

    def key(r: LeaderboardRow):
        pc = r.p_c if not math.isnan(r.p_c) else math.inf
        pf = -r.p_f if not math.isnan(r.p_f) else math.inf
        return (r.tier, pc, pf, r.agent)

    ordered = sorted(rows, key=key)
    for i, r in enumerate(ordered, start=1):
        r.rank = i
    return ordered


def _human_shares(
    decisions: Sequence[DecisionRecord], baseline: str, by_agent: dict[str, list[DecisionRecord]]
) -> dict[str, float]:
    """The human reference of Fig. S9: the recorded decisions at the keyframes (balanced 1:1:1
    by the sampling of Methods 4.2), not the later decision points of the window."""
    if baseline in by_agent:
        return action_shares(keyframe_decisions(by_agent[baseline]))
    # the recorded human's class at each keyframe, counted once per keyframe
    seen: dict[str, DecisionRecord] = {}
    for d in keyframe_decisions(decisions):
        seen.setdefault(d.keyframe_id, d)
    return human_action_shares(seen.values())


def _baseline_tests(by_agent: dict[str, dict[str, KeyframeResult]], baseline: str,
                    tested: list[str], holm: bool, **test: Any
                    ) -> dict[tuple[str, str], Comparison]:
    """``(agent, metric) -> test against the baseline`` (Fig. 2), Holm-corrected over the
    family of every (agent, metric) when asked."""
    base = by_agent[baseline]
    comps = [c for a in tested for m in METRICS
             if (c := compare_scores(by_agent[a], base, m, condition_name=a,
                                     reference_name=baseline, **test)) is not None]
    if holm:
        comps = apply_holm(comps)
    return {(c.condition, c.metric): c for c in comps}


def _metric_fields(vals: dict[str, np.ndarray], n: int, comps: list[Comparison | None],
                   paired: bool, n_boot: int, rng: np.random.Generator
                   ) -> tuple[dict[str, Any], int | None]:
    """A row's p̄C / p̄F columns (mean, CI, the test against the baseline) and its paired n."""
    fields_: dict[str, Any] = {}
    n_paired = None
    for m, key, c in zip(METRICS, ("p_c", "p_f"), comps, strict=True):
        if c is not None and c.test.paired and c.n == n:
            ci = c.test.ci_x
        else:
            ci = bootstrap_ci(vals[m], n_boot=n_boot, seed=rng)
        fields_[key] = float(vals[m].mean())
        fields_[f"{key}_ci_low"], fields_[f"{key}_ci_high"] = _f(ci[0]), _f(ci[1])
        if c is None:
            for s in ("diff", "diff_ci_low", "diff_ci_high", "p", "effect"):
                fields_[f"{key}_{s}"] = None
            fields_[f"{key}_mark"] = ""
            continue
        n_paired = c.n if paired else None
        fields_.update({f"{key}_diff": c.diff, f"{key}_diff_ci_low": _f(c.test.ci_low),
                        f"{key}_diff_ci_high": _f(c.test.ci_high), f"{key}_p": c.p_adjusted,
                        f"{key}_effect": _f(c.test.effect_size),
                        f"{key}_mark": c.stars + c.arrow})
    return fields_, n_paired


def _usage_fields(ds: Sequence[DecisionRecord]) -> dict[str, Any]:
    """Calls, tokens, cost and latency of an LLM agent's decisions (``None`` without any)."""
    if not ds:
        return dict(calls=None, tokens=None, cost_usd=None, latency_p50_s=None,
                    latency_p95_s=None)
    u = usage_summary(ds)
    return dict(calls=u.calls, tokens=u.tokens, cost_usd=u.cost_usd,
                latency_p50_s=_f(u.latency_p50_s), latency_p95_s=_f(u.latency_p95_s))


def _decision_fields(ds: Sequence[DecisionRecord], no_decisions: dict[str, Any]
                     ) -> dict[str, Any]:
    """A row's action shares (Fig. S9's right nodes: the keyframe decisions; ``no_decisions``
    without any), decision count and violation rate (every decision)."""
    kds = keyframe_decisions(ds)
    sh = action_shares(kds) if kds else no_decisions
    return dict(acc=_f(sh["acc"]), con=_f(sh["con"]), dec=_f(sh["dec"]), n_decisions=len(ds),
                violation_rate=violation_rate(ds) if ds else None)


def _status(n: int, planned: int | None, incomplete: bool, include_incomplete: bool) -> str:
    """A row's status: incomplete (tested or not)."""
    if not incomplete:
        return ""
    return f"incomplete ({n} of {planned} keyframes)" + ("" if include_incomplete
                                                          else ": not tested")


def _agent_row(per: dict[str, KeyframeResult], ds: Sequence[DecisionRecord],
               no_decisions: dict[str, Any], status: str, **columns: Any) -> LeaderboardRow:
    """An agent's row from its results, decisions and the score ``columns``; failed decisions
    (provider errors) are counted and added to ``status``."""
    first = next(iter(per.values()))
    n_failed = sum(1 for d in ds if d.violation == "provider_error")
    if n_failed:
        status = (status + "; " if status else "") + f"{n_failed} failed decisions"
    return LeaderboardRow(
        rank=0, agent=first.agent, model=first.model, strategy=first.strategy,
        n_keyframes=len(per), **columns, **_decision_fields(ds, no_decisions),
        **_usage_fields(ds if first.model is not None else []), failed_decisions=n_failed,
        status=status)


def _skipped_row(model: str, why: str, planned: int | None) -> LeaderboardRow:
    """The row of a model the run skipped (no key, no cassette): no scores, the reason."""
    nan = float("nan")
    none = {f"{k}_{s}": None for k in ("p_c", "p_f")
            for s in ("diff", "diff_ci_low", "diff_ci_high", "p", "effect")}
    return LeaderboardRow(
        rank=0, agent=model, model=model, strategy=None, n_keyframes=0, n_paired=None,
        p_c=nan, p_c_ci_low=nan, p_c_ci_high=nan, p_c_mark="", p_f=nan, p_f_ci_low=nan,
        p_f_ci_high=nan, p_f_mark="", **none, acc=None, con=None, dec=None, n_decisions=0,
        violation_rate=None, **_usage_fields([]), n_planned=planned, complete=False,
        status=f"skipped: {why}")


def build_leaderboard(results: Iterable[KeyframeResult],
                      decisions: Iterable[DecisionRecord] = (), *,
                      run_info: RunInfo | None = None, baseline: str = "human", seed: int = 0,
                      n_resamples: int = N_RESAMPLES, n_boot: int | None = None,
                      holm: bool = False, paired: bool = True, ablation: bool = True,
                      include_incomplete: bool = False) -> Leaderboard:
    """Build the ranked leaderboard of an open-loop run (Fig. 2 / Fig. 5a / Fig. S9).

    Args:
        results: per-keyframe scores, every agent including the baseline.
        decisions: per-decision records (for shares, violations, usage, transitions).
        run_info: data set / run description shown in every output.
        baseline: reference agent of the Fig. 2 comparisons.
        seed: seed of every permutation / bootstrap draw.
        n_resamples: permutation resamples (10,000 in the paper).
        n_boot: bootstrap resamples for the CIs (default 2,000, :data:`~harness.stats.permutation.N_BOOT`).
        holm: Holm-Bonferroni correction; the family is every (row, metric) baseline test, and
            separately each model's ablation edges × metrics.
        paired: paired sign-flip tests on common keyframes (default) or unpaired tests.
        ablation: also run the adjacent-condition tests of Fig. 5a.
        include_incomplete: test conditions that miss some of the run's planned keyframes
            (``run_info['n_planned']``) too; by default they are marked incomplete and left
            out of the comparisons (their keyframes are not a random subset: what is missing
            is what failed or was not reached).

    Returns:
        The Leaderboard.

    Raises:
        ValueError: no results, or the baseline has none.
    """
    res = list(results)
    decs = list(decisions)
    if not res:
        raise ValueError("no keyframe results to rank")
    by_agent = scores_by_agent(res)
    if baseline not in by_agent:
        raise ValueError(f"baseline agent {baseline!r} has no results; agents: {sorted(by_agent)}")
    info: RunInfo = dict(run_info or {})  # type: ignore[assignment]
    info.setdefault("n_keyframes", len({r.keyframe_id for r in res}))
    dec_by_agent = group_by_agent(decs)
    hum_shares = _human_shares(decs, baseline, dec_by_agent) if decs else {}

    planned = info.get("n_planned")
    incomplete = {a for a, per in by_agent.items()
                  if planned is not None and len(per) < planned and a != baseline}
    tested = [a for a in sorted(by_agent) if a != baseline
              and (a not in incomplete or include_incomplete)]
    comp_of = _baseline_tests(by_agent, baseline, tested, holm, paired=paired,
                              n_resamples=n_resamples, seed=seed, n_boot=n_boot)

    nb = N_BOOT if n_boot is None else n_boot
    rows: list[LeaderboardRow] = []
    scores: dict[str, dict[str, np.ndarray]] = {}
    no_shares = {"acc": None, "con": None, "dec": None}
    for agent, per in sorted(by_agent.items()):
        scores[agent] = {m: np.array([getattr(r, m) for r in per.values()]) for m in METRICS}
        fields_, n_paired = _metric_fields(
            scores[agent], len(per), [comp_of.get((agent, m)) for m in METRICS], paired, nb,
            np.random.default_rng([seed, len(rows)]))
        rows.append(_agent_row(
            per, dec_by_agent.get(agent, []), hum_shares if agent == baseline and decs
            else no_shares, _status(len(per), planned, agent in incomplete, include_incomplete),
            n_paired=n_paired, **fields_, n_planned=planned, complete=agent not in incomplete))
    rows += [_skipped_row(model, why, planned)
             for model, why in sorted((info.get("skipped") or {}).items())]
    ordered = rank_rows(rows, baseline)
    abl = ablation_comparisons(
        [r for r in res if include_incomplete or r.agent not in incomplete], paired=paired,
        n_resamples=n_resamples, seed=seed, n_boot=0, holm_correction=holm) if ablation else {}
    transitions = {a: transition_matrix(keyframe_decisions(ds))
                   for a, ds in sorted(dec_by_agent.items())
                   if a != baseline and keyframe_decisions(ds)}
    return Leaderboard(rows=ordered, run_info=info, baseline=baseline, paired=paired, holm=holm,
                       n_resamples=n_resamples, seed=seed, ablation=abl,
                       transitions=transitions, human_shares=hum_shares, scores=scores)
