"""``harness run``: the open-loop evaluation of Methods 4.2 across models, strategies and
reference agents, resumable, with a preflight and a live progress display.

The pieces (data, outcome model, keyframes, templates, provider client) are passed in by the
caller (``harness/commands/run.py`` wires the defaults), so this module is testable with
in-memory stand-ins.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness.openloop.rollout import KeyframeBatch, OpenLoopData, Predictor, play_keyframes
from harness.openloop.rundir import RunDir
from harness.types import DecisionRecord, KeyframeResult, Policy

REFERENCE_CHUNK = 512  # keyframes per chunk for the reference agents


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
    """Live counters for the progress display: run-wide totals and per condition."""

    started: float = field(default_factory=time.monotonic)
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

    def calls_per_s(self) -> float:
        """Decisions per second since the start."""
        return self.calls / max(time.monotonic() - self.started, 1e-9)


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


class ReferenceCache:
    """Results of the reference policies, reused across runs (they never change for the
    same data, outcome model, keyframe and code): ``DIR/<key>/<policy>.jsonl``, one line per
    keyframe with its result and decisions. The key is the run identity minus what only LLM
    conditions depend on (docs/decisions.md)."""

    def __init__(self, root: Path, key: str) -> None:
        self.dir = Path(root) / key

    def _path(self, name: str) -> Path:
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
        return self.dir / f"{safe}.jsonl"

    def load(self, name: str) -> dict[str, tuple[KeyframeResult, list[DecisionRecord]]]:
        """keyframe id -> (result, decisions) of one policy."""
        from dataclasses import fields

        from harness.openloop.rundir import read_jsonl

        rn = {f.name for f in fields(KeyframeResult)}
        dn = {f.name for f in fields(DecisionRecord)}
        out = {}
        for row in read_jsonl(self._path(name)):
            try:
                r = KeyframeResult(**{k: v for k, v in row["result"].items() if k in rn})
                ds = [DecisionRecord(**{k: v for k, v in d.items() if k in dn})
                      for d in row["decisions"]]
            except (KeyError, TypeError):
                continue  # an older layout: recompute
            out[r.keyframe_id] = (r, ds)
        return out

    def store(self, name: str, results: list[KeyframeResult],
              decisions: list[DecisionRecord]) -> None:
        """Append a played chunk."""
        from dataclasses import asdict

        from harness.openloop.rundir import JsonlWriter

        by_kf: dict[str, list[DecisionRecord]] = {}
        for d in decisions:
            by_kf.setdefault(d.keyframe_id, []).append(d)
        w = JsonlWriter(self._path(name))
        try:
            w.write_many({"result": asdict(r),
                          "decisions": [asdict(d) for d in by_kf.get(r.keyframe_id, [])]}
                         for r in results)
        finally:
            w.close()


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
        chunks_in_flight: chunks of LLM agents played concurrently.
        max_failures: share of a condition's decisions that may fail (provider errors) before
            the condition stops (checked once it has 50 decisions).
        reference_cache: directory of the reference-results cache (``None``: no cache).
        on_progress: called after every chunk with the stats.
    """

    def __init__(self, data: OpenLoopData, keyframes: Sequence[dict[str, Any]],
                 predict: Predictor, run_dir: RunDir, *, references: Sequence[Policy] = (),
                 conditions: Sequence[LLMCondition] = (),
                 policy_for: Callable[[LLMCondition], Policy] | None = None,
                 chunk_size: int = 128, chunks_in_flight: int = 4, max_failures: float = 0.02,
                 reference_cache: Path | None = None,
                 on_progress: Callable[[RunStats], None] | None = None) -> None:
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
        self.reference_cache = None
        if reference_cache is not None:
            m = run_dir.manifest
            key = hashlib.sha256(json.dumps(
                [m.get("data_hash"), m.get("outcome_model_hash"), m.get("game_hash"),
                 m.get("code_version")], default=str).encode()).hexdigest()[:16]
            self.reference_cache = ReferenceCache(reference_cache, key)
        ids = [k["keyframe_id"] for k in self.keyframes]
        for name in [*(p.name for p in self.references), *(c.agent for c in self.conditions)]:
            self.stats.keyframes_done[name] = len(run_dir.done.get(name, set()) & set(ids))

    def _todo(self, agent: str, chunk_size: int | None = None) -> list[list[dict[str, Any]]]:
        done = self.run_dir.done.get(agent, set())
        rest = [k for k in self.keyframes if k["keyframe_id"] not in done]
        n = chunk_size or self.chunk_size
        return [rest[i:i + n] for i in range(0, len(rest), n)]

    def _batch(self, chunk: list[dict[str, Any]]) -> KeyframeBatch:
        return keyframe_batch(chunk, self.data.dataset.index_of)

    def _commit(self, agent: str, results, decisions) -> None:
        self.run_dir.write(results, decisions)
        ok = sum(1 for r in results if not r.failed_decisions)
        self.stats.keyframes_done[agent] = self.stats.keyframes_done.get(agent, 0) + ok
        self.on_progress(self.stats)

    def run_references(self) -> None:
        """Play the reference policies (no network, no template); reuse cached results."""
        for policy in self.references:
            cached = (self.reference_cache.load(policy.name) if self.reference_cache
                      else {})
            todo = [k for chunk in self._todo(policy.name, 10**9) for k in chunk]
            hit = [k for k in todo if k["keyframe_id"] in cached]
            for i in range(0, len(hit), REFERENCE_CHUNK):
                # committed in the chunks and the order a fresh play writes: decision index,
                # then keyframe
                part = hit[i:i + REFERENCE_CHUNK]
                pos = {k["keyframe_id"]: j for j, k in enumerate(part)}
                res = [cached[k["keyframe_id"]][0] for k in part]
                dec = sorted((d for k in part for d in cached[k["keyframe_id"]][1]),
                             key=lambda d: (d.decision_index, pos[d.keyframe_id]))
                self._commit(policy.name, res, dec)
            rest = [k for k in todo if k["keyframe_id"] not in cached]
            # no provider to keep busy: bigger chunks, less per-chunk overhead
            step = max(self.chunk_size, REFERENCE_CHUNK)
            for i in range(0, len(rest), step):
                chunk = rest[i:i + step]
                res, dec = asyncio.run(play_keyframes(self.data, self._batch(chunk), policy,
                                                      self.predict))
                self._commit(policy.name, res, dec)
                if self.reference_cache is not None:
                    self.reference_cache.store(policy.name, res, dec)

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

    async def run_conditions(self) -> None:
        """Play every LLM condition; chunks of all conditions proceed concurrently."""
        if not self.conditions:
            return
        assert self.policy_for is not None
        sem = asyncio.Semaphore(self.chunks_in_flight * max(1, len(self.conditions)))
        stop: dict[str, str] = {}

        def halt(agent: str, why: str) -> None:
            if agent not in stop:
                stop[agent] = why
                self.stats.failed[agent] = why
                self.run_dir.event("condition_failed", agent=agent, error=why)

        async def one(cond: LLMCondition, policy: Policy, chunk) -> None:
            async with sem:
                if cond.agent in stop or "__budget__" in stop:
                    return
                kb = self._batch(chunk)
                try:
                    res, dec = await play_keyframes(self.data, kb, policy, self.predict,
                                                    agent=cond.agent, model=cond.model,
                                                    strategy=cond.strategy)
                except BudgetExceeded as exc:
                    stop["__budget__"] = str(exc)
                    return
                except Exception as exc:  # one condition failing does not stop the others
                    halt(cond.agent, f"{type(exc).__name__}: {exc}")
                    return
                self._commit(cond.agent, res, dec)
                why = self._account(cond.agent, res, dec)
                if why:
                    halt(cond.agent, why)

        tasks = []
        for cond in self.conditions:
            policy = self.policy_for(cond)
            tasks += [one(cond, policy, ch) for ch in self._todo(cond.agent)]
        await asyncio.gather(*tasks)
        if "__budget__" in stop:
            self.stats.failed["__budget__"] = stop["__budget__"]
            self.run_dir.event("budget_stop", error=stop["__budget__"])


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

    Costs are ``null`` where a price is unknown: unknown stays unknown."""
    from dataclasses import asdict

    path.write_text(json.dumps({
        "calls": stats.calls, "live_calls": stats.live_calls, "retries": stats.retries,
        "violations": stats.violations, "failed_decisions": stats.failed_decisions,
        "cost_usd": None if stats.cost_unknown else stats.cost_usd,
        "keyframes_done": stats.keyframes_done, "failed": stats.failed,
        "per_agent": {a: {**asdict(c), "cost_usd": None if c.cost_unknown else c.cost_usd}
                      for a, c in stats.per_agent.items()},
        "wall_s": time.monotonic() - stats.started,
    }, indent=2))
