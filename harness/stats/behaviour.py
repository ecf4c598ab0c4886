"""Action distributions, human → agent transitions, protocol violations and usage (Supp. Note 4).

Inputs are :class:`harness.types.DecisionRecord` (one per decision of one agent at one keyframe:
decision 0 at the keyframe itself, 1-3 every 0.5 s after it, Methods 4.2).

The Fig. S9 comparison (action shares, the human reference, transitions) uses the keyframe
decision only (:func:`keyframe_decisions`): Supp. Note 4 replays "each recorded human decision
point" — the keyframes, "uniformly sampled [...] to provide a balanced reference distribution"
— and compares the model's decision "for the same interaction states". Only at the keyframe is
the state the one the human saw; later points follow the agent's own trajectory (docs/
decisions.md "Fig. S9 reference"). Violations and usage count every decision.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from harness.types import DecisionRecord

#: Action classes in display order (Fig. S9: Acc, Con, Dec).
CLASSES: tuple[str, str, str] = ("acc", "con", "dec")
_INDEX = {c: i for i, c in enumerate(CLASSES)}
#: The decision at the keyframe itself (the recorded human decision point of Supp. Note 4).
KEYFRAME_DECISION = 0


def keyframe_decisions(decisions: Iterable[DecisionRecord]) -> list[DecisionRecord]:
    """The decisions taken at the keyframe itself (``decision_index == 0``): the points of the
    Fig. S9 comparison, where the agent faces exactly the state the recorded human faced."""
    return [d for d in decisions if d.decision_index == KEYFRAME_DECISION]


def _check_class(value: str, what: str, rec: DecisionRecord) -> int:
    try:
        return _INDEX[value]
    except KeyError:
        raise ValueError(
            f"{what} {value!r} of agent {rec.agent!r}, keyframe {rec.keyframe_id!r}, decision "
            f"{rec.decision_index} is not one of {CLASSES}"
        ) from None


def group_by_agent(decisions: Iterable[DecisionRecord]) -> dict[str, list[DecisionRecord]]:
    """``agent -> its decision records`` (input order kept)."""
    out: dict[str, list[DecisionRecord]] = {}
    for d in decisions:
        out.setdefault(d.agent, []).append(d)
    return out


def action_shares(decisions: Iterable[DecisionRecord]) -> dict[str, float]:
    """Share of Acc / Con / Dec among one agent's decisions (Supp. Note 4, Fig. S9 right nodes).

    Returns:
        ``{"acc": .., "con": .., "dec": ..}`` summing to 1; NaN each when there is no decision.
    """
    counts = np.zeros(3)
    for d in decisions:
        counts[_check_class(d.agent_class, "agent_class", d)] += 1
    total = counts.sum()
    shares = counts / total if total else np.full(3, np.nan)
    return dict(zip(CLASSES, shares.tolist(), strict=True))


def human_action_shares(decisions: Iterable[DecisionRecord]) -> dict[str, float]:
    """Share of Acc / Con / Dec of the recorded humans at the same decision points (left nodes)."""
    counts = np.zeros(3)
    for d in decisions:
        counts[_check_class(d.human_class, "human_class", d)] += 1
    total = counts.sum()
    shares = counts / total if total else np.full(3, np.nan)
    return dict(zip(CLASSES, shares.tolist(), strict=True))


@dataclass(frozen=True, slots=True)
class TransitionMatrix:
    """Human → agent action correspondence of Fig. S9.

    ``counts[i, j]`` = decisions where the human chose ``CLASSES[i]`` and the agent
    ``CLASSES[j]``; ``proportions`` is row-normalised (each row with data sums to 1; a row
    without data is NaN). ``overall`` is the proportion of all decisions (sums to 1).
    """

    counts: np.ndarray
    proportions: np.ndarray
    overall: np.ndarray
    classes: tuple[str, str, str] = CLASSES


def transition_matrix(decisions: Iterable[DecisionRecord]) -> TransitionMatrix:
    """3×3 human → agent transition matrix (rows = human class, columns = agent class)."""
    counts = np.zeros((3, 3), dtype=np.int64)
    for d in decisions:
        counts[_check_class(d.human_class, "human_class", d),
               _check_class(d.agent_class, "agent_class", d)] += 1
    rows = counts.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        props = np.where(rows > 0, counts / np.where(rows > 0, rows, 1), np.nan)
    total = counts.sum()
    overall = counts / total if total else np.full((3, 3), np.nan)
    return TransitionMatrix(counts=counts, proportions=props, overall=overall)


def violation_rate(decisions: Iterable[DecisionRecord]) -> float:
    """Output-protocol violations (Fig. S8) per decision; NaN without decisions."""
    ds = list(decisions)
    if not ds:
        return float("nan")
    return sum(d.violation is not None for d in ds) / len(ds)


@dataclass(frozen=True, slots=True)
class UsageSummary:
    """Provider usage of one LLM agent.

    ``calls`` counts decisions (one request each; ``retries`` counts extra attempts);
    latency percentiles are in seconds over every decision, whatever its source
    (live / cache / cassette: the recorded latency). ``cost_usd`` is ``None`` (unknown) when
    any decision's price is unknown: a partial sum would pass for the whole cost;
    ``unknown_cost_calls`` says how many decisions have no price.
    """

    calls: int
    prompt_tokens: int
    completion_tokens: int
    cost_usd: float | None
    latency_p50_s: float
    latency_p95_s: float
    retries: int
    unknown_cost_calls: int = 0

    @property
    def tokens(self) -> int:
        """Prompt + completion tokens."""
        return self.prompt_tokens + self.completion_tokens


def usage_summary(decisions: Iterable[DecisionRecord]) -> UsageSummary:
    """Calls, tokens, cost (USD; ``None`` if any price is unknown) and latency p50 / p95 (s) of
    one agent's decisions.

    Meaningful only for agents backed by a model; callers skip reference agents.
    """
    ds = list(decisions)
    unknown = sum(1 for d in ds if d.cost_usd is None)
    lat = np.array([d.latency_s for d in ds], dtype=np.float64)
    p50, p95 = (np.percentile(lat, [50, 95]).tolist() if lat.size else [float("nan")] * 2)
    return UsageSummary(
        calls=len(ds),
        prompt_tokens=int(sum(d.prompt_tokens for d in ds)),
        completion_tokens=int(sum(d.completion_tokens for d in ds)),
        cost_usd=None if unknown else float(sum(d.cost_usd for d in ds)),
        latency_p50_s=float(p50),
        latency_p95_s=float(p95),
        retries=int(sum(d.retries for d in ds)),
        unknown_cost_calls=unknown,
    )
