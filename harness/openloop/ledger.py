"""The run's one writer: what is still to play, and every played unit committed in plan order.

Executors (:mod:`harness.openloop.executors`) play the :class:`~harness.openloop.work.Unit`\\ s
that :meth:`Ledger.units` lists and hand each :class:`~harness.openloop.work.UnitOutcome` to
:meth:`Ledger.finish`, wherever it was played. The ledger commits units in the order of the
plan (a unit that finishes early waits for the ones before it), so the run directory's files
are the same bytes whichever executor played them and in whatever order units finished; it
stops a condition whose failures pass ``--max-failures``, records the budget stop, and keeps
the reference-results cache. Only this process writes the run directory.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from harness.openloop.counters import RunStats, merge_counters
from harness.openloop.refcache import ReferenceCache
from harness.openloop.rundir import RunDir
from harness.openloop.work import LLMCondition, Unit, UnitOutcome

REFERENCE_CHUNK = 512  # keyframes per chunk for the reference agents


class Ledger:
    """The to-do list and the commits of one invocation of a run.

    Args:
        run_dir: the run directory (opened).
        keyframes: the run's ordered keyframes (dicts with game_id, frame, role, kind,
            keyframe_id).
        references: the reference policies' names.
        conditions: the LLM conditions.
        chunk_size: keyframes per unit of an LLM condition.
        max_failures: share of a condition's decisions that may fail (provider errors) before
            the condition stops (checked once it has 50 decisions).
        reference_cache: the reference-results cache (``None``: no cache).
        shard: ``(K, N)``: play only shard K of N of every agent's keyframes.
        identities: agent -> its identity hash; a reference policy's cached results are kept
            under it (another code version or set of weights never reuses them).
        on_progress: called with the stats after every commit.
        max_cost: the run's budget (USD over every invocation; ``None``: none).
        spent_before: USD the run directory spent before this invocation
            (:func:`~harness.openloop.accounting.spent_in_run`); at or over ``max_cost``, no
            unit of a live condition is played (the budget stop is said at once).

    Every change of the live spend that reaches the ledger (a unit's counters, calls that
    finished while a player drained) is appended to ``events.jsonl`` as a ``spend`` event
    (:func:`~harness.openloop.accounting.spend_event`) before anything else: the run's own
    record of what it spent, read back by the next invocation.
    """

    def __init__(self, run_dir: RunDir, keyframes: Sequence[dict[str, Any]], *,
                 references: Sequence[str] = (), conditions: Sequence[LLMCondition] = (),
                 chunk_size: int = 128, max_failures: float = 0.02,
                 reference_cache: ReferenceCache | None = None,
                 shard: tuple[int, int] | None = None,
                 identities: dict[str, str] | None = None,
                 on_progress: Callable[[RunStats], None] | None = None,
                 max_cost: float | None = None, spent_before: float = 0.0) -> None:
        from harness.openloop.shards import shard_keyframes

        self.run_dir = run_dir
        self.references = list(references)
        self.conditions = list(conditions)
        self.chunk_size = chunk_size
        self.max_failures = max_failures
        self.reference_cache = reference_cache
        self.identities = dict(identities or {})
        self.stats = RunStats()
        self.on_progress = on_progress or (lambda s: None)
        #: agent -> the keyframes this run plays for it (its shard's, or all), in order
        self.planned: dict[str, list[dict[str, Any]]] = {}
        for name in [*self.references, *(c.agent for c in self.conditions)]:
            mine = shard_keyframes(name, keyframes, shard)
            self.planned[name] = mine
            ids = {k["keyframe_id"] for k in mine}
            self.stats.keyframes_done[name] = len(run_dir.done.get(name, set()) & ids)
        self._units: list[Unit] | None = None
        self._pending: dict[int, tuple[Unit, UnitOutcome | None]] = {}
        self._next = 0
        #: stops seen in outcomes not committed yet (no new unit of theirs starts meanwhile)
        self._stopping: set[str] = set()
        self._budget_seen = False
        self.stats.spent_before, self.stats.max_cost = spent_before, max_cost
        from harness.openloop.accounting import SpendRecord, budget_check

        self._spend = SpendRecord(self.stats, self.run_dir.append_events)  # spend events

        why = budget_check(spent_before, max_cost)
        if why and any(c.mode == "live" for c in self.conditions):
            self.budget(why)

    # -- planning ----------------------------------------------------------------------------

    def _todo(self, agent: str) -> list[dict[str, Any]]:
        done = self.run_dir.done.get(agent, set())
        return [k for k in self.planned[agent] if k["keyframe_id"] not in done]

    def units(self) -> list[Unit]:
        """The units still to play, numbered in plan order: the reference policies' (their
        cached results committed first), then the LLM conditions' interleaved over
        conditions (the order in which one process starts them). Planned once."""
        if self._units is None:
            refs = [u for name in self.references for u in self._reference_units(name)]
            per_cond = [self._chunks(c.agent, self.chunk_size, c) for c in self.conditions]
            conds = [u for group in itertools.zip_longest(*per_cond) for u in group if u]
            self._units = refs + conds
            for i, u in enumerate(self._units):
                u.seq = i
        return self._units

    def _chunks(self, agent: str, size: int, condition: LLMCondition | None = None
                ) -> list[Unit]:
        rest = self._todo(agent)
        return [Unit(agent, rest[i:i + size], condition) for i in range(0, len(rest), size)]

    def _cache_name(self, name: str) -> str:
        ident = self.identities.get(name)
        return name if ident is None else f"{name}-{ident}"

    def _reference_units(self, name: str) -> list[Unit]:
        cached = self.reference_cache.load(self._cache_name(name)) if self.reference_cache \
            else {}
        todo = self._todo(name)
        hit = [k for k in todo if k["keyframe_id"] in cached]
        for i in range(0, len(hit), REFERENCE_CHUNK):
            # committed in the chunks and the order a fresh play writes: decision index,
            # then keyframe
            part = [cached[k["keyframe_id"]] for k in hit[i:i + REFERENCE_CHUNK]]
            pos = {c.result.keyframe_id: j for j, c in enumerate(part)}
            pairs = sorted((p for c in part for p in zip(c.decisions, c.decision_lines,
                                                          strict=True)),
                           key=lambda p: (p[0].decision_index, pos[p[0].keyframe_id]))
            rl = [c.result_line for c in part]
            dl = [t for _, t in pairs]
            lines = None if None in rl or None in dl else (rl, dl)
            self._commit(name, [c.result for c in part], [d for d, _ in pairs], lines)
        rest = [k for k in todo if k["keyframe_id"] not in cached]
        # no provider to keep busy: bigger chunks, less per-chunk overhead
        step = max(self.chunk_size, REFERENCE_CHUNK)
        return [Unit(name, rest[i:i + step]) for i in range(0, len(rest), step)]

    # -- committing --------------------------------------------------------------------------

    def stopped(self, unit: Unit) -> bool:
        """Whether ``unit`` is not to be played any more (its condition stopped, or the
        budget); an executor asks before it starts a unit, and tells :meth:`finish` with
        ``None`` if it skips it."""
        return unit.condition is not None and (
            self._budget_seen or unit.agent in self._stopping or unit.agent in self.stats.failed
            or self.stats.budget_stop is not None)

    def finish(self, unit: Unit, outcome: UnitOutcome | None) -> None:
        """Take a played unit's outcome (``None``: skipped); commits it and every unit after
        it that is waiting, in plan order.

        Raises:
            RuntimeError: a reference policy failed (a bug: references make no calls).
        """
        if outcome is not None:
            merge_counters(self.stats, outcome.counters)
            self._spend.flush()
            self._write_events()
            if outcome.kind == "budget":
                self._budget_seen = True
            elif outcome.kind == "error":
                self._stopping.add(unit.agent)
        self._pending[unit.seq] = (unit, outcome)
        while self._next in self._pending:
            u, out = self._pending.pop(self._next)
            self._next += 1
            if out is not None:
                self._apply(u, out)

    def counters(self, counters: dict[str, dict[str, Any]]) -> None:
        """Counter changes reported outside a unit's outcome (calls that finished while a
        player drained)."""
        merge_counters(self.stats, counters)
        self._spend.flush()
        self._write_events()

    def _write_events(self) -> None:
        """The failure events reported so far (each failed attempt, each failed decision;
        :func:`harness.openloop.accounting.failure_event`) into events.jsonl."""
        events = self.stats.take_events()
        if events:
            self.run_dir.append_events(events)

    def _apply(self, unit: Unit, out: UnitOutcome) -> None:
        if out.kind == "budget":
            self.budget(out.message)
        elif out.kind == "error":
            if unit.condition is None:
                raise RuntimeError(f"reference agent {unit.agent}: {out.message}")
            self.halt(unit.agent, out.message)
        elif unit.condition is None:
            self._commit(unit.agent, out.results, out.decisions)
            if self.reference_cache is not None:
                self.reference_cache.store(self._cache_name(unit.agent), out.results,
                                           out.decisions)
        elif unit.agent not in self.stats.failed:
            self._commit(unit.agent, out.results, out.decisions)
            why = self._account(unit.agent, out.decisions)
            if why:
                self.halt(unit.agent, why)

    def _commit(self, agent: str, results, decisions, prefixes=None) -> None:
        self.run_dir.write(results, decisions, prefixes=prefixes)
        ok = sum(1 for r in results if not r.failed_decisions)
        self.stats.keyframes_done[agent] = self.stats.keyframes_done.get(agent, 0) + ok
        self.on_progress(self.stats)

    def _account(self, agent: str, decisions) -> str | None:
        """Count a chunk's decisions; a reason to stop the condition, or ``None``."""
        c = self.stats.agent(agent)
        c.decisions += len(decisions)
        failed = sum(1 for d in decisions if d.violation == "provider_error")
        c.failed += failed
        self.stats.failed_decisions += failed
        if c.decisions >= 50 and c.failed > self.max_failures * c.decisions:
            return (f"{c.failed} of {c.decisions} decisions failed "
                    f"({100 * c.failed / c.decisions:.1f}% > --max-failures "
                    f"{100 * self.max_failures:.1f}%); the last error: "
                    + next((d.error or "" for d in reversed(decisions)
                            if d.violation == "provider_error"), ""))
        return None

    def halt(self, agent: str, why: str) -> None:
        """Stop a condition (logged once)."""
        if agent not in self.stats.failed:
            self.stats.failed[agent] = why
            self.run_dir.event("condition_failed", agent=agent, error=why)

    def settle(self) -> None:
        """The end of the invocation: the spend not yet recorded is recorded, and a budget
        stop's line says the run's final spend (calls in flight when it stopped included:
        one figure, the summary's)."""
        from harness.openloop.accounting import budget_check

        self._spend.flush()
        if self.stats.budget_stop is not None:
            self.stats.budget_stop = (budget_check(self.stats.run_spent(), self.stats.max_cost)
                                      or self.stats.budget_stop)

    def budget(self, why: str) -> None:
        """``--max-cost`` stopped the live calls (logged once)."""
        if self.stats.budget_stop is None:
            self.stats.budget_stop = why
            self.run_dir.event("budget_stop", error=why)


def reference_cache(directory: Path | None, key: str) -> ReferenceCache | None:
    """The reference-results cache under ``directory`` for a run of identity ``key``."""
    return None if directory is None else ReferenceCache(directory, key)
