"""Where a run's units are played: one interface, three places (compare SB3's ``VecEnv`` over
``DummyVecEnv`` and ``SubprocVecEnv``).

An :class:`Executor` takes the :class:`~harness.openloop.work.PlayerSpec` and the
:class:`~harness.openloop.ledger.Ledger` of a planned run, plays the ledger's units with
:class:`~harness.openloop.work.UnitPlayer`\\ s and hands every outcome back to the ledger,
which commits in plan order. The implementations differ only in where players run and how the
providers' limits and the cassette writes are coordinated:

* :class:`InProcessExecutor`: one player in this process (its client holds the limits and
  writes the cassettes);
* :class:`~harness.openloop.workers.WorkerExecutor`: players in worker processes of this
  machine; the limits and cassette writes go through this process's coordinator;
* :class:`~harness.openloop.raybackend.RayExecutor`: players in Ray tasks; limits split
  statically, cassette records returned to this process, which writes them.

Results are identical whichever executor plays (tests/openloop/test_openloop_executors.py).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from typing import Any, Protocol

from harness.openloop.ledger import Ledger
from harness.openloop.loop import DRAIN_S, drain_calls, run_loop
from harness.openloop.runtime import frozen_heap, set_torch_threads
from harness.openloop.work import PlayerSpec, Unit, UnitPlayer

Display = Callable[[], contextlib.AbstractContextManager]


class Executor(Protocol):
    """Plays a ledger's units somewhere."""

    #: what the progress display says of it ("this process", "2 worker processes", ...)
    description: str

    def play(self, spec: PlayerSpec, ledger: Ledger, units: list[Unit], *,
             chunks_in_flight: int) -> None:
        """Play ``units`` (all of the ledger's, non-empty) and give every outcome to
        ``ledger.finish`` (``None`` for a unit skipped because ``ledger.stopped``).

        Args:
            chunks_in_flight: LLM units in flight per condition (the providers' concurrency
                kept saturated, :func:`chunks_for_concurrency`).
        """
        ...


def execute(executor: Executor, spec: PlayerSpec, ledger: Ledger, *, chunks_in_flight: int,
            display: Display | None = None) -> bool:
    """Play everything ``ledger`` still has to play with ``executor``; returns whether
    anything was played (``False``: everything came from the caches).

    Torch runs one thread in every player (the run's parallelism is processes), the
    long-lived heap is frozen while playing (:func:`frozen_heap`), and the play clock starts
    once the executor is set up.
    """
    units = ledger.units()
    if not units:
        return False
    set_torch_threads(1)
    with frozen_heap(), (display or contextlib.nullcontext)():
        executor.play(spec, ledger, units, chunks_in_flight=chunks_in_flight)
    return True


class InProcessExecutor:
    """One player in this process: reference units one after the other, the LLM units of
    all conditions concurrently (``chunks_in_flight`` per condition).

    Args:
        cassettes: the run's cassettes (:class:`~harness.providers.limits.LocalCassettes`,
            read once by the preflight), written by this process's client.
        llm_policy: ``condition -> Policy`` instead of the registry models' LLM policies
            (:class:`~harness.openloop.work.UnitPlayer`).
    """

    description = "this process"

    def __init__(self, cassettes: Any = None, *,
                 llm_policy: Callable[[Any], Any] | None = None) -> None:
        self.cassettes = cassettes
        self.llm_policy = llm_policy

    def play(self, spec: PlayerSpec, ledger: Ledger, units: list[Unit], *,
             chunks_in_flight: int) -> None:
        player = UnitPlayer(spec, client=lambda llm: llm.client(cassettes=self.cassettes),
                            llm_policy=self.llm_policy)
        ledger.stats.start_play()
        try:
            run_loop(self._play(player, ledger, units, chunks_in_flight))
        finally:
            player.close()

    async def _play(self, player: UnitPlayer, ledger: Ledger, units: list[Unit],
                    chunks_in_flight: int) -> None:
        refs = [u for u in units if u.condition is None]
        llm = [u for u in units if u.condition is not None]
        for u in refs:  # no provider to wait for: one after the other
            ledger.finish(u, await player.play(u))
        if not llm:
            return
        sem = asyncio.Semaphore(max(1, chunks_in_flight) * max(1, len(ledger.conditions)))

        async def one(unit: Unit) -> None:
            async with sem:
                if ledger.stopped(unit):
                    ledger.finish(unit, None)
                    return
                ledger.finish(unit, await player.play(unit))

        await asyncio.gather(*(one(u) for u in llm))
        await drain_calls(DRAIN_S)
        ledger.counters(player.counters())


def make_executor(backend: str, *, workers: int, units: int, address: str | None = None,
                  cassettes: Any = None) -> Executor:
    """The executor of a run: Ray (``backend="ray"``), worker processes (more than one worker
    and more than one unit), or this process."""
    if backend == "ray":
        from harness.openloop.raybackend import RayExecutor

        return RayExecutor(address=address, tasks=workers, cassettes=cassettes)
    n = min(workers, units)
    if n > 1:
        from harness.openloop.workers import WorkerExecutor

        return WorkerExecutor(n, cassettes=cassettes)
    return InProcessExecutor(cassettes)


def chunks_for_concurrency(concurrency: int, chunk_size: int) -> int:
    """Chunks in flight per condition so that the provider's concurrency stays saturated.

    A chunk waits for all its decisions of a phase before simulating the next 0.5 s, so one
    chunk alone leaves the provider idle at every phase's tail; several chunks out of step fill
    those gaps. Four times the concurrency in outstanding decisions keeps it busy.
    """
    return max(2, -(-4 * concurrency // max(chunk_size, 1)))


def llm_chunk_size(concurrency: int) -> int:
    """Keyframes per chunk for LLM conditions: one provider 'wave' (its concurrency), at least
    8 keyframes so that the outcome model still gets batches of hundreds of windows."""
    return max(8, min(128, concurrency // 4))
