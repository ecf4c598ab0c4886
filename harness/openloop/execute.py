"""Playing a planned run: in this process, or on worker processes (``--workers N``).

:func:`play_local` is what ``harness run`` does with the :class:`~harness.openloop.runner.Runner`
it built: commit the cached reference results, plan the chunks still to play, and play them
here (one worker, or too little work to share) or on a
:class:`~harness.openloop.workers.WorkerPool`. Either way the parent commits every chunk.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from harness.openloop.loop import run_loop
from harness.openloop.runner import DRAIN_S, Runner


@dataclass
class LLMOptions:
    """How the run's LLM conditions reach their models (for this process or the workers)."""

    registry: Any  # ModelRegistry, with the run's overrides
    templates: Any  # TemplateRegistry
    cassette_dir: Path
    record_mode: str
    offline: bool
    use_cache: bool
    max_cost: float | None
    strict_protocol: bool
    cassettes: Any = None  # LocalCassettes: read once (preflight), written by this process
    templates_dir: Path | None = None  # where ``templates`` came from (spawned workers)


_SAVED_THREADS: list[int] = []  # torch's thread count before set_torch_threads changed it


def set_torch_threads(n: int = 1) -> None:
    """One torch thread per process: a run's parallelism is processes. (Two OpenMP threads
    on a busy 2-core machine spin: 10x the CPU per window here, docs/benchmarks.md.)
    :func:`restore_torch_threads` gives the first changed count back."""
    import torch

    current = torch.get_num_threads()
    if current != n:
        if not _SAVED_THREADS:
            _SAVED_THREADS.append(current)
        torch.set_num_threads(n)


def restore_torch_threads() -> None:
    """Undo :func:`set_torch_threads` (the end of :func:`harness.run`); nothing if unchanged."""
    if _SAVED_THREADS:
        import torch

        torch.set_num_threads(_SAVED_THREADS.pop())


@contextlib.contextmanager
def frozen_heap() -> Iterator[None]:
    """Collect once, then exempt everything built so far (the data set, the outcome tables,
    the cassette index: millions of objects that live for the whole run) from the cyclic
    garbage collector while playing: each of its full passes would otherwise walk all of them
    and stall the event loop for 0.1-0.3 s (docs/benchmarks.md, "Throughput"). Forked workers
    inherit the frozen heap. Unfrozen afterwards (a process that runs many runs, a test suite
    or a notebook, gets its memory back); a process that froze its heap itself is left alone.
    """
    if gc.get_freeze_count() or not gc.isenabled():
        yield
        return
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def play_local(runner: Runner, *, workers: int, model: Any, llm: LLMOptions | None,
               display: Callable[[], contextlib.AbstractContextManager] | None = None) -> int:
    """Play everything ``runner`` still has to play; returns the worker processes used
    (1: this process).

    Args:
        workers: the most worker processes to use.
        model: the outcome model (workers build their predictor from it).
        llm: the LLM options (``None`` without LLM conditions).
        display: a context manager shown while playing (the progress bars).
    """
    display = display or contextlib.nullcontext
    references = runner.plan_references()
    conditions = runner.plan_conditions()
    n = min(workers, len(references) + len(conditions))
    if n == 0:  # everything came from the reference cache (a warm first run)
        return 1
    with frozen_heap():
        return _play(runner, references, conditions, n, model, llm, display)


def _play(runner: Runner, references, conditions, n: int, model: Any, llm: LLMOptions | None,
          display) -> int:
    if n <= 1:
        _play_here(runner, references, conditions, llm, display)
        return 1
    from harness.openloop.workers import LLMWorkerSpec, WorkerPool, WorkerSpec

    coordinator = None
    spend = False
    wspec = None
    if conditions:
        assert llm is not None
        from harness.providers.shared import Coordinator

        coordinator = Coordinator(llm.registry, llm.cassette_dir, cassettes=llm.cassettes)
        spend = True
        models = sorted({c.model for c in runner.conditions})
        store = coordinator.cassettes
        wspec = LLMWorkerSpec(llm.registry, llm.templates, str(llm.cassette_dir),
                              llm.record_mode, llm.offline, llm.use_cache, llm.max_cost,
                              llm.strict_protocol,
                              {m: store.existed(m) for m in models},
                              # the replay index, read once here (forked workers share it)
                              {m: store.cassette(m).index for m in models},
                              None if llm.templates_dir is None else str(llm.templates_dir))
    spec = WorkerSpec(runner.data, model, [p.name for p in runner.references], wspec)
    pool = WorkerPool(n, spec, coordinator, spend)
    import torch  # noqa: F401 - imported once here: the forked workers inherit it

    pool.start()  # forked before this process runs an event loop or a display thread

    async def main() -> None:
        runner.stats.start_play()
        drain = 0.0
        try:
            await runner.run_pooled(pool, references, conditions)
            drain = DRAIN_S
        finally:
            await pool.aclose(drain)

    try:
        set_torch_threads(1)
        with display():
            run_loop(main())
    finally:
        pool.join()
    return n


def _play_here(runner: Runner, references, conditions, llm: LLMOptions | None,
               display) -> None:
    set_torch_threads(1)
    client = None
    if conditions:
        assert llm is not None
        from harness.openloop.session import LLMSetup
        from harness.providers.client import ProviderClient

        client = ProviderClient(llm.registry, cassette_dir=llm.cassette_dir,
                                record_mode=llm.record_mode, offline=llm.offline,
                                use_cache=llm.use_cache, cassettes=llm.cassettes)
        setup = LLMSetup.for_data(llm.templates, client, runner.data, max_cost=llm.max_cost,
                                  strict_protocol=llm.strict_protocol, stats=runner.stats)
        runner.policy_for = lambda c: setup.llm_policy(c.model, c.strategy)
    runner.stats.start_play()
    try:
        with display():
            runner.run_references(references)
            if conditions:
                run_loop(runner.run_conditions(conditions))
    finally:
        if client is not None:
            client.close()
