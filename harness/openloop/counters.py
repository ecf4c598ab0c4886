"""A run's counters: run-wide totals and per condition, for the progress display and
``summary.json``.

Whoever plays a unit (this process, a worker process, a Ray task) counts into its own
:class:`RunStats` and reports the changes since its last report (:func:`counter_deltas`); the
run's stats add them up (:func:`merge_counters`). One way to count, wherever units run.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any


@dataclass
class AgentCounters:
    """One condition's counters (the progress display shows each condition its own)."""

    calls: int = 0
    live_calls: int = 0
    retries: int = 0
    violations: int = 0
    failed: int = 0  # decisions lost to provider errors
    decisions: int = 0
    cost_usd: float = 0.0
    cost_unknown: bool = False
    prompt_tokens: int = 0
    completion_tokens: int = 0
    #: failed attempts (and failed calls that made none) by kind
    #: (:data:`harness.providers.retry.FAILURE_KINDS`)
    failures: dict[str, int] = field(default_factory=dict)


#: The counters a player reports per condition (``decisions`` and ``failed`` are counted by
#: the run from the committed records; ``failures`` is reported as its events).
COUNTER_FIELDS = tuple(f.name for f in fields(AgentCounters) if f.name not in
                       ("decisions", "failed", "failures"))
#: Failure events a player keeps at most before reporting them (older ones are counted only).
MAX_PENDING_EVENTS = 10_000


@dataclass
class RunStats:
    """Live counters: run-wide totals and per condition.

    Two clocks: ``started`` when the stats were made, ``play_started`` when playing began,
    once everything it plays with is loaded (torch, the provider client, worker processes).
    Rates are calls over play time.

    Attributes:
        budget_stop: why ``--max-cost`` stopped the live calls (``None``: it did not).
        spent_before: USD the run directory had spent before this invocation
            (:func:`~harness.openloop.accounting.spent_in_run`); ``max_cost``: the run's
            budget (``None``: none). :meth:`run_spent` is the run's total.
        failed: condition -> why it was stopped.
    """

    started: float = field(default_factory=time.monotonic)
    play_started: float | None = None
    calls: int = 0
    live_calls: int = 0
    retries: int = 0
    violations: int = 0
    failed_decisions: int = 0
    cost_usd: float = 0.0
    cost_unknown: bool = False
    prompt_tokens: int = 0
    completion_tokens: int = 0
    keyframes_done: dict[str, int] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)
    budget_stop: str | None = None
    spent_before: float = 0.0
    max_cost: float | None = None
    per_agent: dict[str, AgentCounters] = field(default_factory=dict)
    #: failed attempts by kind, run-wide (per condition: ``per_agent[a].failures``)
    failures: dict[str, int] = field(default_factory=dict)
    #: failure events not yet reported (a player) or not yet written (the run's ledger)
    pending_events: list[dict[str, Any]] = field(default_factory=list)

    def run_spent(self) -> float:
        """USD the run has spent live over all its invocations (this one's included)."""
        return self.spent_before + self.cost_usd

    def agent(self, name: str) -> AgentCounters:
        """The counters of one condition."""
        return self.per_agent.setdefault(name, AgentCounters())

    def failure(self, agent: str, event: dict[str, Any], *, count: bool = True) -> None:
        """Count a failure of ``agent`` by its ``event["kind"]`` (unless ``count`` is off)
        and keep the event for events.jsonl (at most :data:`MAX_PENDING_EVENTS` unreported:
        beyond that, counted only)."""
        if count:
            self.count_failures(agent, {str(event.get("kind", "other")): 1})
        if len(self.pending_events) < MAX_PENDING_EVENTS:
            self.pending_events.append({**event, "agent": agent})

    def count_failures(self, agent: str, kinds: dict[str, int]) -> None:
        """Add failures by kind to ``agent``'s counts and the run-wide ones."""
        c = self.agent(agent)
        for kind, n in kinds.items():
            c.failures[kind] = c.failures.get(kind, 0) + n
            self.failures[kind] = self.failures.get(kind, 0) + n

    def take_events(self) -> list[dict[str, Any]]:
        """The pending failure events, removed."""
        out, self.pending_events = self.pending_events, []
        return out

    def start_play(self) -> None:
        """Start the play clock (the first time only)."""
        if self.play_started is None:
            self.play_started = time.monotonic()

    def play_s(self) -> float:
        """Seconds of play so far (0 before it began)."""
        return 0.0 if self.play_started is None else time.monotonic() - self.play_started

    def calls_per_s(self) -> float:
        """Decisions per second of play."""
        return self.calls / max(self.play_s(), 1e-9)


class DeltaCounter:
    """The changes of a player's :class:`RunStats` since the last call (what it reports)."""

    def __init__(self, stats: RunStats) -> None:
        self.stats = stats
        self._sent: dict[str, AgentCounters] = {}

    def __call__(self) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        events: dict[str, list[dict[str, Any]]] = {}
        for ev in self.stats.take_events():
            events.setdefault(ev.pop("agent"), []).append(ev)
        for agent, c in self.stats.per_agent.items():
            last = self._sent.setdefault(agent, AgentCounters())
            delta: dict[str, Any] = {f: getattr(c, f) - getattr(last, f) for f in COUNTER_FIELDS
                                     if f != "cost_unknown"}
            delta["cost_unknown"] = c.cost_unknown
            if any(delta.values()):
                out[agent] = delta
            for f in COUNTER_FIELDS:
                setattr(last, f, getattr(c, f))
            kinds = {k: n - last.failures.get(k, 0) for k, n in c.failures.items()
                     if n != last.failures.get(k, 0)}
            last.failures = dict(c.failures)
            if kinds:
                out.setdefault(agent, {})["failures"] = kinds
        for agent, evs in events.items():
            out.setdefault(agent, {})["events"] = evs
        return out


def merge_counters(stats: RunStats, counters: dict[str, dict[str, Any]]) -> None:
    """Add a player's counter changes (:class:`DeltaCounter`) to the run's stats."""
    for agent, delta in counters.items():
        c = stats.agent(agent)
        for f, v in delta.items():
            if f == "events":  # counted by "failures"
                for ev in v:
                    stats.failure(agent, ev, count=False)
                continue
            if f == "failures":
                stats.count_failures(agent, v)
                continue
            if f == "cost_unknown":
                if v:
                    c.cost_unknown = stats.cost_unknown = True
                continue
            setattr(c, f, getattr(c, f) + v)
            if hasattr(stats, f):
                setattr(stats, f, getattr(stats, f) + v)


def write_summary(path: Path, stats: RunStats) -> None:
    """A small JSON summary of the run's counters (overwritten at the end of each invocation).

    The counters are this invocation's; ``spent_usd`` is the run's live spend over every
    invocation (against ``max_cost``, the run's budget).

    Costs are ``null`` where a price is unknown: unknown stays unknown. ``wall_s`` counts from
    the stats' start, ``play_s`` from the start of play (:class:`RunStats`)."""
    path.write_text(json.dumps({
        "calls": stats.calls, "live_calls": stats.live_calls, "retries": stats.retries,
        "violations": stats.violations, "failed_decisions": stats.failed_decisions,
        "prompt_tokens": stats.prompt_tokens, "completion_tokens": stats.completion_tokens,
        "cost_usd": None if stats.cost_unknown else stats.cost_usd,
        "keyframes_done": stats.keyframes_done, "failed": stats.failed,
        "budget_stop": stats.budget_stop, "failures": stats.failures,
        "spent_usd": stats.run_spent(), "max_cost": stats.max_cost,
        "per_agent": {a: {**asdict(c), "cost_usd": None if c.cost_unknown else c.cost_usd}
                      for a, c in stats.per_agent.items()},
        "wall_s": time.monotonic() - stats.started,
        "play_s": stats.play_s(),
    }, indent=2))
