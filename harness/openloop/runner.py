"""``harness run``: the open-loop evaluation of Methods 4.2 across models, strategies and
reference agents, resumable, with a preflight and a live progress display.

The pieces (data, outcome model, keyframes, templates, provider client) are passed in by the
caller (``harness/commands/run.py`` wires the defaults), so this module is testable with
in-memory stand-ins.
"""

from __future__ import annotations

import asyncio
import hashlib
import itertools
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness.openloop.refcache import ReferenceCache
from harness.openloop.rollout import KeyframeBatch, OpenLoopData, Predictor, play_keyframes
from harness.openloop.rundir import RunDir
from harness.types import Policy

REFERENCE_CHUNK = 512  # keyframes per chunk for the reference agents
#: Seconds calls still in flight when play ends (a chunk stopped at the budget leaves some)
#: may take to finish, so that what they cost reaches the cassettes.
DRAIN_S = 30.0


class BudgetExceeded(RuntimeError):
    """The run reached --max-cost."""


@dataclass
class LLMCondition:
    """One model x strategy condition of the run."""

    model: str
    strategy: str
    mode: str  # "live" | "replay"

    @property
    def agent(self) -> str:
        """Agent name in results: ``model/strategy``."""
        return f"{self.model}/{self.strategy}"


@dataclass
class Unit:
    """A chunk of work: one agent on consecutive keyframes of its to-do list."""

    agent: str
    keyframes: list[dict[str, Any]]
    condition: LLMCondition | None = None  # None: a reference agent
    tries: int = 0


@dataclass
class PreflightRow:
    """One model's line in the preflight table."""

    model: str
    credentials: str  # "present", "not needed" or "missing VAR"
    coverage: int  # cassette exchanges recorded for this model and the selected templates
    mode: str  # live | replay | skip
    planned_calls: int
    estimated_cost_usd: float | None
    reason: str = ""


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


@dataclass
class RunStats:
    """Live counters for the progress display: run-wide totals and per condition.

    Two clocks: ``started`` when the runner was made, ``play_started`` when playing began,
    once everything it plays with is loaded (torch, the provider client, worker processes:
    :func:`~harness.openloop.execute.play_local`). Rates are calls over play time.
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
    keyframes_done: dict[str, int] = field(default_factory=dict)
    failed: dict[str, str] = field(default_factory=dict)
    per_agent: dict[str, AgentCounters] = field(default_factory=dict)

    def agent(self, name: str) -> AgentCounters:
        """The counters of one condition."""
        return self.per_agent.setdefault(name, AgentCounters())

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


def keyframe_batch(keyframes: Sequence[dict[str, Any]], index_of: Callable[[str], int]
                   ) -> KeyframeBatch:
    """Arrays for keyframes given as dicts with game_id, frame, role, kind (and id)."""
    return KeyframeBatch(
        game=np.array([index_of(k["game_id"]) for k in keyframes], dtype=np.int64),
        frame=np.array([int(k["frame"]) for k in keyframes], dtype=np.int64),
        role_is_veh=np.array([k["role"] == "veh" for k in keyframes], dtype=bool),
        kind=np.array([k["kind"] for k in keyframes], dtype=object),
        keyframe_id=np.array([k.get("keyframe_id") or f"{k['game_id']}:{k['frame']}:{k['role']}"
                              for k in keyframes], dtype=object),
    )


class Runner:
    """Plays every selected policy on every selected keyframe and logs to a run directory.

    Args:
        data: the prepared open-loop data.
        keyframes: ordered keyframes (dicts with game_id, frame, role, kind, keyframe_id).
        predict: outcome-model predictor on (B, 20, 4) state windows.
        run_dir: the run directory (opened).
        references: reference policies to play (no network: played first, in big chunks);
            their results are named by the policy's name.
        conditions: LLM conditions to play.
        policy_for: condition -> its policy (an :class:`~harness.policies.llm.LLMPolicy`).
        chunk_size: keyframes per lockstep chunk.
        chunks_in_flight: chunks of LLM agents played concurrently (per condition).
        max_failures: share of a condition's decisions that may fail (provider errors) before
            the condition stops (checked once it has 50 decisions).
        reference_cache: directory of the reference-results cache (``None``: no cache).
        on_progress: called after every chunk with the stats.
        shard: ``(K, N)``: play only shard K of N of every agent's keyframes
            (:mod:`harness.openloop.shards`).
    """

    def __init__(self, data: OpenLoopData, keyframes: Sequence[dict[str, Any]],
                 predict: Predictor, run_dir: RunDir, *, references: Sequence[Policy] = (),
                 conditions: Sequence[LLMCondition] = (),
                 policy_for: Callable[[LLMCondition], Policy] | None = None,
                 chunk_size: int = 128, chunks_in_flight: int = 4, max_failures: float = 0.02,
                 reference_cache: Path | None = None,
                 on_progress: Callable[[RunStats], None] | None = None,
                 shard: tuple[int, int] | None = None) -> None:
        from harness.openloop.shards import shard_keyframes

        self.data = data
        self.keyframes = list(keyframes)
        self.predict = predict
        self.run_dir = run_dir
        self.references = list(references)
        self.conditions = list(conditions)
        self.policy_for = policy_for
        self.chunk_size = chunk_size
        self.chunks_in_flight = max(1, chunks_in_flight)
        self.max_failures = max_failures
        self.stats = RunStats()
        self.on_progress = on_progress or (lambda s: None)
        self.shard = shard
        self.reference_cache = None
        if reference_cache is not None:
            m = run_dir.manifest
            key = hashlib.sha256(json.dumps(
                [m.get("data_hash"), m.get("outcome_model_hash"), m.get("game_hash"),
                 m.get("code_version"), *([m["cadence"]] if m.get("cadence") else [])],
                default=str).encode()).hexdigest()[:16]
            self.reference_cache = ReferenceCache(reference_cache, key)
        #: agent -> the keyframes this run plays for it (its shard's, or all), in order
        self.planned: dict[str, list[dict[str, Any]]] = {}
        for name in [*(p.name for p in self.references), *(c.agent for c in self.conditions)]:
            mine = shard_keyframes(name, self.keyframes, shard)
            self.planned[name] = mine
            ids = {k["keyframe_id"] for k in mine}
            self.stats.keyframes_done[name] = len(run_dir.done.get(name, set()) & ids)

    def _todo(self, agent: str, chunk_size: int | None = None) -> list[list[dict[str, Any]]]:
        done = self.run_dir.done.get(agent, set())
        rest = [k for k in self.planned[agent] if k["keyframe_id"] not in done]
        n = chunk_size or self.chunk_size
        return [rest[i:i + n] for i in range(0, len(rest), n)]

    def _batch(self, chunk: list[dict[str, Any]]) -> KeyframeBatch:
        return keyframe_batch(chunk, self.data.dataset.index_of)

    def _commit(self, agent: str, results, decisions, prefixes=None) -> None:
        self.run_dir.write(results, decisions, prefixes=prefixes)
        ok = sum(1 for r in results if not r.failed_decisions)
        self.stats.keyframes_done[agent] = self.stats.keyframes_done.get(agent, 0) + ok
        self.on_progress(self.stats)

    def plan_references(self) -> list[Unit]:
        """Commit the reference policies' cached results; the chunks still to play."""
        units = []
        for policy in self.references:
            cached = (self.reference_cache.load(policy.name) if self.reference_cache
                      else {})
            todo = [k for chunk in self._todo(policy.name, 10**9) for k in chunk]
            hit = [k for k in todo if k["keyframe_id"] in cached]
            for i in range(0, len(hit), REFERENCE_CHUNK):
                # committed in the chunks and the order a fresh play writes: decision index,
                # then keyframe
                part = [cached[k["keyframe_id"]] for k in hit[i:i + REFERENCE_CHUNK]]
                pos = {c.result.keyframe_id: j for j, c in enumerate(part)}
                pairs = sorted((p for c in part
                                for p in zip(c.decisions, c.decision_lines, strict=True)),
                               key=lambda p: (p[0].decision_index, pos[p[0].keyframe_id]))
                res = [c.result for c in part]
                dec = [d for d, _ in pairs]
                rl = [c.result_line for c in part]
                dl = [t for _, t in pairs]
                lines = None if None in rl or None in dl else (rl, dl)
                self._commit(policy.name, res, dec, prefixes=lines)
            rest = [k for k in todo if k["keyframe_id"] not in cached]
            # no provider to keep busy: bigger chunks, less per-chunk overhead
            step = max(self.chunk_size, REFERENCE_CHUNK)
            units += [Unit(policy.name, rest[i:i + step]) for i in range(0, len(rest), step)]
        return units

    def plan_conditions(self) -> list[Unit]:
        """The LLM conditions' chunks still to play, interleaved over conditions (the order in
        which one process starts them)."""
        per_cond = [[Unit(c.agent, chunk, c) for chunk in self._todo(c.agent)]
                    for c in self.conditions]
        return [u for group in itertools.zip_longest(*per_cond) for u in group if u]

    def _reference_done(self, name: str, res, dec) -> None:
        self._commit(name, res, dec)
        if self.reference_cache is not None:
            self.reference_cache.store(name, res, dec)

    def run_references(self, units: list[Unit] | None = None) -> None:
        """Play the reference policies here (no network, no template); reuse cached results.

        Args:
            units: what :meth:`plan_references` returned (default: plan now).
        """
        units = self.plan_references() if units is None else units
        by_name = {p.name: p for p in self.references}
        for u in units:
            res, dec = asyncio.run(play_keyframes(self.data, self._batch(u.keyframes),
                                                  by_name[u.agent], self.predict))
            self._reference_done(u.agent, res, dec)

    def _account(self, agent: str, results, decisions) -> str | None:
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

    def _halt(self, stop: dict[str, str], agent: str, why: str) -> None:
        if agent not in stop:
            stop[agent] = why
            self.stats.failed[agent] = why
            self.run_dir.event("condition_failed", agent=agent, error=why)

    def _condition_done(self, stop: dict[str, str], agent: str, res, dec) -> None:
        self._commit(agent, res, dec)
        why = self._account(agent, res, dec)
        if why:
            self._halt(stop, agent, why)

    def _budget_stop(self, stop: dict[str, str]) -> None:
        if "__budget__" in stop:
            self.stats.failed["__budget__"] = stop["__budget__"]
            self.run_dir.event("budget_stop", error=stop["__budget__"])

    async def run_conditions(self, units: list[Unit] | None = None) -> None:
        """Play every LLM condition here; chunks of all conditions proceed concurrently.

        Args:
            units: what :meth:`plan_conditions` returned (default: plan now).
        """
        if not self.conditions:
            return
        assert self.policy_for is not None
        units = self.plan_conditions() if units is None else units
        sem = asyncio.Semaphore(self.chunks_in_flight * max(1, len(self.conditions)))
        stop: dict[str, str] = {}
        policies = {c.agent: self.policy_for(c) for c in self.conditions}

        async def one(unit: Unit) -> None:
            cond = unit.condition
            assert cond is not None
            async with sem:
                if cond.agent in stop or "__budget__" in stop:
                    return
                kb = self._batch(unit.keyframes)
                try:
                    res, dec = await play_keyframes(self.data, kb, policies[cond.agent],
                                                    self.predict, agent=cond.agent,
                                                    model=cond.model, strategy=cond.strategy)
                except BudgetExceeded as exc:
                    stop["__budget__"] = str(exc)
                    return
                except Exception as exc:  # one condition failing does not stop the others
                    self._halt(stop, cond.agent, f"{type(exc).__name__}: {exc}")
                    return
                self._condition_done(stop, cond.agent, res, dec)

        await asyncio.gather(*(one(u) for u in units))
        await drain_calls(DRAIN_S)
        self._budget_stop(stop)

    async def run_pooled(self, pool, references: list[Unit], conditions: list[Unit]) -> None:
        """Play the planned units on a :class:`~harness.openloop.workers.WorkerPool`:
        references, then conditions (same chunks and results as in one process); this process
        commits every chunk."""
        from harness.openloop.workers import merge_counters

        def ref_done(unit, res, dec, counters) -> None:
            self._reference_done(unit.agent, res, dec)

        def ref_failed(unit, kind, why, counters) -> bool:
            raise RuntimeError(f"reference agent {unit.agent}: {why}")

        if references:
            await pool.play(references, per_worker=1, on_done=ref_done, on_failed=ref_failed)
        if not conditions:
            return
        stop: dict[str, str] = {}
        pool.on_counters = lambda counters: merge_counters(self.stats, counters)

        def done(unit, res, dec, counters) -> None:
            merge_counters(self.stats, counters)
            if unit.agent not in stop:
                self._condition_done(stop, unit.agent, res, dec)

        def failed(unit, kind, why, counters) -> bool:
            merge_counters(self.stats, counters)
            if kind == "budget":
                stop["__budget__"] = why
                return False
            self._halt(stop, unit.agent, why)
            return True

        per_worker = max(1, math.ceil(self.chunks_in_flight * len(self.conditions)
                                      / max(1, pool.n)))
        await pool.play(conditions, per_worker=per_worker, on_done=done, on_failed=failed,
                        skip=lambda u: u.agent in stop or "__budget__" in stop,
                        hand_on_idle=True)
        self._budget_stop(stop)


async def drain_calls(timeout_s: float) -> None:
    """Let the loop's other tasks (calls of a chunk that stopped at the budget: a gather
    does not cancel its siblings) finish for up to ``timeout_s``, then cancel them."""
    others = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
    if others:
        _, pending = await asyncio.wait(others, timeout=timeout_s)
        for t in pending:
            t.cancel()


def estimate_cost(n_calls: int, prompt_tokens: int, completion_tokens: int,
                  price_in_per_mtok: float | None, price_out_per_mtok: float | None
                  ) -> float | None:
    """Estimated USD for ``n_calls`` calls of the given token sizes; None without prices."""
    if price_in_per_mtok is None or price_out_per_mtok is None:
        return None
    return n_calls * (prompt_tokens * price_in_per_mtok + completion_tokens * price_out_per_mtok
                      ) / 1e6


def chunks_for_concurrency(concurrency: int, chunk_size: int) -> int:
    """Chunks in flight per condition so that the provider's concurrency stays saturated.

    A chunk waits for all its decisions of a phase before simulating the next 0.5 s, so one
    chunk alone leaves the provider idle at every phase's tail; several chunks out of step fill
    those gaps. Four times the concurrency in outstanding decisions keeps it busy.
    """
    return max(2, math.ceil(4 * concurrency / max(chunk_size, 1)))


def llm_chunk_size(concurrency: int) -> int:
    """Keyframes per chunk for LLM conditions: one provider 'wave' (its concurrency), at least
    16 keyframes so that the outcome model still gets batches of hundreds of windows."""
    return max(8, min(128, concurrency // 4))


def write_summary(path: Path, stats: RunStats) -> None:
    """A small JSON summary of the run's counters (overwritten at the end of each invocation).

    Costs are ``null`` where a price is unknown: unknown stays unknown. ``wall_s`` counts from
    the runner's start, ``play_s`` from the start of play (:class:`RunStats`)."""
    from dataclasses import asdict

    path.write_text(json.dumps({
        "calls": stats.calls, "live_calls": stats.live_calls, "retries": stats.retries,
        "violations": stats.violations, "failed_decisions": stats.failed_decisions,
        "cost_usd": None if stats.cost_unknown else stats.cost_usd,
        "keyframes_done": stats.keyframes_done, "failed": stats.failed,
        "per_agent": {a: {**asdict(c), "cost_usd": None if c.cost_unknown else c.cost_usd}
                      for a, c in stats.per_agent.items()},
        "wall_s": time.monotonic() - stats.started,
        "play_s": stats.play_s(),
    }, indent=2))
