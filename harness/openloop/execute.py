"""How a planned run executes: open its directory, play what is left, keep what was played.

:func:`execute_plan` takes a :class:`~harness.openloop.plan.RunPlan`, opens (or resumes) its
run directory under the lock, commits the cached reference results, and hands the rest to the
executor the configuration names (:func:`~harness.openloop.executors.make_executor`). The
counters are written to ``summary.json`` however play ends; an interrupt (Ctrl-C) propagates
after that, with every finished unit committed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from harness.openloop.counters import RunStats, write_summary
from harness.openloop.display import Display, SilentDisplay
from harness.openloop.executors import execute, make_executor
from harness.openloop.identity import reference_key
from harness.openloop.ledger import Ledger, reference_cache
from harness.openloop.plan import RunPlan
from harness.openloop.rundir import RunDir, RunRecords


@dataclass
class Played:
    """A run directory after an invocation played into it.

    Attributes:
        run_dir: the directory.
        stats: the invocation's counters (``stats.failed``: stopped conditions;
            ``stats.budget_stop``: why ``--max-cost`` stopped the live calls).
        records: the directory's committed records.
        executor: where the units were played (``None``: nothing was left to play).
    """

    run_dir: Path
    stats: RunStats
    records: RunRecords
    executor: str | None


def execute_plan(plan: RunPlan, display: Display | None = None) -> Played:
    """Play what ``plan`` still has to play into its run directory.

    Raises:
        RunDirError: the directory is locked by another process, holds another run, or a
            condition's identity differs.
        WorkerError: every worker process died (finished units are committed).
        KeyboardInterrupt: interrupted (finished units are committed; the same command
            resumes).
    """
    display = display or SilentDisplay()
    cfg = plan.config
    try:
        rd = RunDir(plan.run_dir, plan.manifest)
    except BaseException:
        plan.cassettes.close()
        raise
    cache = None
    if plan.references:
        from harness.paths import cache_dir

        cache = reference_cache(cache_dir() / "reference-results", reference_key(plan.identity))
    from harness.openloop.accounting import spent_in_run

    spent_before = spent_in_run(rd.path)  # the budget is the run's: under the lock
    ledger = Ledger(rd, plan.keyframes, references=plan.references,
                    conditions=plan.conditions, chunk_size=plan.chunk_size(),
                    max_failures=cfg.max_failures, reference_cache=cache,
                    shard=cfg.shard_spec(), identities={a: e["identity"]
                                                         for a, e in plan.entries.items()},
                    max_cost=cfg.max_cost, spent_before=spent_before)
    display.note(f"run directory: {rd.path}")
    if cfg.max_cost is not None and plan.live:  # before the first live call (issue 31)
        from harness.openloop.accounting import budget_check, budget_reach

        short = None if budget_check(spent_before, cfg.max_cost) else budget_reach(
            plan.estimate(), cfg.max_cost, spent_before,
            per_keyframe=plan.cadence.n_decisions)  # (a spent budget: the stop says it)
        if short:
            display.warn(short)
    executor_name = None
    try:
        if plan.live and cfg.backend == "local":
            with display.task("loading the provider client (litellm)") as update:
                update(0, 1)
                _warm_up(plan)
                update(1, 1)
        units = _units(plan, ledger, display)
        if units:
            executor = make_executor(cfg.backend, workers=cfg.effective_workers(),
                                     units=len(units), address=cfg.address,
                                     cassettes=plan.cassettes)
            spec = plan.player_spec()
            if spec.llm is not None:
                spec.llm.spent_before = spent_before
            execute(executor, spec, ledger,
                    chunks_in_flight=plan.chunks_in_flight(),
                    display=lambda: display.playing(plan, ledger))
            executor_name = executor.description
    finally:
        ledger.settle()
        write_summary(rd.path / "summary.json", ledger.stats)
        rd.close()
        plan.cassettes.close()
    return Played(rd.path, ledger.stats, rd.records(), executor_name)


def _units(plan: RunPlan, ledger: Ledger, display: Display) -> list:
    """The ledger's units to play; the reference results it commits from the cache first are
    shown as a progress bar (opened with the first committed chunk: none when nothing is
    cached)."""
    base = {r: ledger.stats.keyframes_done.get(r, 0) for r in plan.references}
    total = sum(len(ledger.planned[r]) - base[r] for r in plan.references)
    bar: list = []  # [context manager, update] once opened
    previous = ledger.on_progress

    def progress(stats) -> None:
        if not bar:
            cm = display.task("reference results from the cache", unit="keyframes")
            bar.extend([cm, cm.__enter__()])
        bar[1](sum(stats.keyframes_done.get(r, 0) - base[r] for r in plan.references), total)

    ledger.on_progress = progress
    try:
        return ledger.units()
    finally:
        ledger.on_progress = previous
        if bar:
            bar[0].__exit__(None, None, None)


def _warm_up(plan: RunPlan) -> None:
    """litellm's import (about 3 s) and its first-call work, once: before the play clock
    starts and before any worker is forked (workers inherit both instead of each doing them
    again)."""
    from harness.providers.lite import warm_up

    live = {c.model for c in plan.conditions if c.mode == "live"}
    warm_up(sorted({m for s in plan.registry.models if s.name in live
                    for m in (s.litellm_model, *(d.litellm_model or s.litellm_model
                                                 for d in s.deployments))}))
