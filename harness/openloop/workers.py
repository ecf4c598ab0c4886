"""Worker processes of one ``harness run`` (``--workers N``): chunks of keyframes played in
parallel, each worker with its own event loop and litellm client.

The parent plans the work (which agent plays which keyframes, in chunks), sends chunks to
the workers and commits every finished chunk to the run directory itself: the run directory
keeps its one writer. The workers' provider clients take their limits and write their
cassettes through the parent's :class:`~harness.providers.shared.Coordinator`, so each model's
concurrency, rpm and tpm hold for all workers together and every cassette has one writer;
the budget (``--max-cost``) is one shared total (:class:`~harness.openloop.accounting.SharedSpend`).

A chunk's results do not depend on the worker that plays it (the outcome model is
batch-invariant, :func:`~harness.openloop.session.make_predictor`), so a run gives the same
results with any number of workers. Kill safety is the single process's: a chunk counts once
its results line is committed by the parent; a killed parent takes its workers with it (they
exit when their link closes), a killed worker's chunks are played again by the others.

Workers are forked (they inherit the prepared data; each sets torch to one thread first:
a forked process that runs torch's OpenMP pool with more threads hangs), unless this process
has started litellm's native (Rust) runtime already, whose threads do not survive a fork (a
notebook or test process that used a Router): then they are spawned and rebuild what they
need. ``HARNESS_MP_START`` names another start method.
"""

from __future__ import annotations

import asyncio
import multiprocessing as mp
import os
import signal
import socket
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from harness.openloop.work import PlayerSpec, Unit, UnitOutcome, UnitPlayer

#: Environment variable choosing the multiprocessing start method (default: fork on Linux).
START_ENV = "HARNESS_MP_START"


@dataclass
class WorkerSpec:
    """Everything a worker builds its player from (inherited when forked, else pickled):
    the player's spec and, for LLM conditions, the cassettes' replay index read once by the
    parent (forked workers share it)."""

    player: PlayerSpec
    existed: dict[str, bool] = field(default_factory=dict)
    index: dict[str, dict[str, dict]] = field(default_factory=dict)  # model -> slim index


_FORKED: WorkerSpec | None = None
#: The parent's ends of the links made so far: a forked worker closes them (holding another
#: worker's parent end would keep that link open after the parent died).
_PARENT_FDS: list[int] = []


def start_method() -> str:
    """The multiprocessing start method of workers."""
    env = os.environ.get(START_ENV)
    if env:
        return env
    if not sys.platform.startswith("linux") or _native_runtime_started():
        return "spawn"
    return "fork"


def _native_runtime_started() -> bool:
    """Whether litellm's Rust runtime runs in this process (its threads die in a fork)."""
    native = sys.modules.get("litellm.rust_bridge._native")
    try:
        return bool(native is not None and native.process_state_started())
    except Exception:  # noqa: BLE001 - another litellm: assume the worst
        return True


# -- the worker process ----------------------------------------------------------------------

def _worker_main(index: int, sock: socket.socket, spec: WorkerSpec | None, spend: Any,
                 parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the workers
    _die_with_parent(parent)
    for fd in _PARENT_FDS:
        try:
            os.close(fd)
        except OSError:
            pass
    import torch

    torch.set_num_threads(1)  # first: a forked OpenMP pool of more threads hangs
    spec = spec if spec is not None else _FORKED
    assert spec is not None, "worker started without its spec"
    from harness.openloop.loop import run_loop

    code = 0
    try:
        run_loop(_serve(index, sock, spec, spend))
    except BaseException:  # noqa: BLE001 - reported on stderr, the parent replays the chunk
        import traceback

        traceback.print_exc()
        code = 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def _die_with_parent(parent: int) -> None:
    """Linux: the kernel kills this process when its parent dies (a kill -9 of ``harness
    run`` takes its workers with it at once, and with them the run directory's lock)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before we could ask
        os._exit(1)


def _worker_player(spec: WorkerSpec, spend: Any, link) -> tuple[UnitPlayer, Any]:
    """The worker's player; its clients take their limits from the parent and write their
    cassettes through it."""
    from harness.openloop.accounting import SharedSpend
    from harness.providers.retry import RetryBudget
    from harness.providers.shared import RemoteCassettes, RemoteLimits

    limits = RemoteLimits(link)  # before any unit: the leases come first

    def client(llm):
        return llm.client(retry_budget=RetryBudget(min_retries=100), limits=limits,
                          cassettes=RemoteCassettes(link, str(llm.cassette_dir), spec.existed,
                                                    spec.index))

    return UnitPlayer(spec.player, client=client,
                      spend=None if spend is None else SharedSpend(spend)), limits


async def _play(player: UnitPlayer, link, uid: int, unit: Unit) -> None:
    out = await player.play(unit)
    link.send(("outcome", uid, out))


async def _serve(index: int, sock: socket.socket, spec: WorkerSpec, spend: Any) -> None:
    from harness.providers.shared import Channel, Link

    channel = await Channel.open(sock)
    done = asyncio.get_running_loop().create_future()
    tasks: set[asyncio.Task] = set()

    def on_message(msg: tuple | None) -> None:
        if msg is None or msg[0] == "stop":
            if not done.done():
                done.set_result(msg[1] if msg else 0.0)
            return
        if limits.on_message(msg):  # a lease or a relayed cool-down
            return
        if msg[0] == "play":
            t = asyncio.ensure_future(_play(player, link, msg[1], msg[2]))
            tasks.add(t)
            t.add_done_callback(tasks.discard)

    link = Link(channel, on_message)
    player, limits = _worker_player(spec, spend, link)
    channel.send(("ready", index, os.getpid()))
    reader = asyncio.ensure_future(link.run())
    drain_s = await done
    # calls still in flight (the rest of a chunk stopped by the budget) may finish, so their
    # answers are recorded; then everything left is cancelled
    others = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()
              and t is not reader]
    if others and drain_s:
        await asyncio.wait(others, timeout=drain_s)
    for t in others:
        t.cancel()
    # what those calls counted after their chunk reported (the parent merges it)
    final = player.counters()
    if final:
        channel.send(("counters", 0, final))
    player.close()
    await channel.drain()
    reader.cancel()
    channel.close()


# -- the parent ------------------------------------------------------------------------------

class WorkerError(RuntimeError):
    """The workers could not play the run (every worker died)."""


class WorkerPool:
    """N worker processes and the parent's side of their links.

    Args:
        n: worker processes.
        spec: what they play with.
        coordinator: the parent's limits and cassette writer (``None`` without LLM
            conditions).
        spend: share a live-spend total between the workers (the budget).
    """

    def __init__(self, n: int, spec: WorkerSpec, coordinator=None, spend: bool = False) -> None:
        self.n, self.spec, self.coordinator = n, spec, coordinator
        self.share_spend = spend
        self.spend: Any = None  # the multiprocessing.Value("d") of the run's live spend
        #: called with a worker's last counter changes (calls that finished while it drained)
        self.on_counters: Callable[[dict[str, dict[str, Any]]], None] | None = None
        self.procs: list[Any] = []
        self.socks: list[socket.socket] = []
        self.channels: dict[int, Any] = {}
        self.exitcodes: dict[int, int | None] = {}
        self._readers: dict[int, asyncio.Task] = {}
        self._on_message: Callable[[int, tuple], None] | None = None
        self._on_gone: Callable[[int], None] | None = None

    def start(self) -> None:
        """Start the processes (before the parent's event loop, so forks copy no loop)."""
        global _FORKED
        method = start_method()
        ctx = mp.get_context(method)
        if self.share_spend:
            self.spend = ctx.Value("d", 0.0)
        _FORKED = self.spec if method == "fork" else None
        try:
            for i in range(self.n):
                parent_end, child_end = socket.socketpair()
                _PARENT_FDS[:] = [s.fileno() for s in self.socks] + [parent_end.fileno()]
                p = ctx.Process(target=_worker_main, daemon=True, name=f"harness-worker-{i}",
                                args=(i, child_end, None if method == "fork" else self.spec,
                                      self.spend, os.getpid()))
                p.start()
                child_end.close()
                self.procs.append(p)
                self.socks.append(parent_end)
        finally:
            _FORKED = None
            _PARENT_FDS.clear()

    async def _connect(self) -> None:
        from harness.providers.shared import Channel

        if self._readers:
            return
        for i, s in enumerate(self.socks):
            ch = self.channels[i] = await Channel.open(s)
            if self.coordinator is not None:
                self.coordinator.add_worker(i, ch)
            self._readers[i] = asyncio.ensure_future(self._read(i, ch))
        if self.coordinator is not None:
            self.coordinator.start_leases()

    async def _read(self, i: int, ch) -> None:
        """Every message of worker ``i``: the coordinator's, else the current play's."""
        while True:
            msg = await ch.recv()
            if msg is None:
                break
            if self.coordinator is not None and self.coordinator.handle(i, ch, msg):
                continue
            if msg[0] == "counters":  # a worker's last counts, after its chunks reported
                if self.on_counters is not None:
                    self.on_counters(msg[2])
                continue
            if msg[0] != "ready" and self._on_message is not None:
                self._on_message(i, msg)
        self.channels.pop(i, None)
        if self.coordinator is not None:
            self.coordinator.worker_gone(i)
        self.exitcodes[i] = self._exitcode(i)
        if self._on_gone is not None:
            self._on_gone(i)

    async def play(self, units: Sequence[Unit], ledger, *, per_worker: int,
                   hand_on_idle: bool = False) -> None:
        """Play ``units`` on the workers, at most ``per_worker`` in flight on each; every
        outcome goes to ``ledger`` (:class:`~harness.openloop.ledger.Ledger`).

        Args:
            hand_on_idle: once nothing is left to send, an idle worker hands its leased slots
                to the busiest (:meth:`~harness.providers.shared.Coordinator.retire`): the
                run's tail is played with the whole concurrency.

        Raises:
            WorkerError: every worker died.
        """
        await self._connect()
        queue = list(units)[::-1]  # pop() from the end: the first unit first
        inflight: dict[int, dict[int, Unit]] = {i: {} for i in self.channels}
        next_uid = 0
        finished = asyncio.get_running_loop().create_future()

        def fail(exc: BaseException) -> None:
            if not finished.done():
                finished.set_exception(exc)

        coord = self.coordinator
        retired = coord.retired if coord is not None else set()

        def feed() -> None:
            nonlocal next_uid
            for i in sorted(inflight, key=lambda w: len(inflight[w])):
                while queue and len(inflight[i]) < per_worker and i not in retired:
                    unit = queue.pop()
                    if ledger.stopped(unit):
                        ledger.finish(unit, None)
                        continue
                    next_uid += 1
                    inflight[i][next_uid] = unit
                    self.channels[i].send(("play", next_uid, unit))
            if hand_on_idle and coord is not None and not queue:
                busy = [w for w in inflight if inflight[w] and w not in retired]
                for i in [w for w in inflight if not inflight[w] and w not in retired]:
                    if busy:
                        coord.retire(i, max(busy, key=lambda w: (len(inflight[w]), -w)))
            if not inflight:
                fail(WorkerError(
                    f"every worker process died (exit codes "
                    f"{sorted(self.exitcodes.values(), key=str)}); finished chunks are saved: "
                    "run the same command to resume"))
            elif not any(inflight.values()) and not queue and not finished.done():
                finished.set_result(None)

        def on_message(i: int, msg: tuple) -> None:
            unit = inflight.get(i, {}).pop(msg[1], None)
            if unit is None:
                return
            try:
                ledger.finish(unit, msg[2])
                feed()
            except Exception as exc:  # noqa: BLE001 - the ledger refused: end the play with it
                fail(exc)

        def on_gone(i: int) -> None:  # a dead worker's units go to the others
            try:
                for unit in inflight.pop(i, {}).values():
                    unit.tries += 1
                    if unit.tries >= 2:
                        ledger.finish(unit, UnitOutcome(
                            "error", message=f"worker {i} died playing this chunk twice "
                            f"(exit code {self.exitcodes.get(i)})"))
                    else:
                        queue.append(unit)
                feed()
            except Exception as exc:  # noqa: BLE001
                fail(exc)

        self._on_message, self._on_gone = on_message, on_gone
        try:
            feed()
            await finished
        finally:
            self._on_message = self._on_gone = None

    def _exitcode(self, i: int) -> int | None:
        p = self.procs[i]
        p.join(timeout=2)
        return p.exitcode

    async def aclose(self, drain_s: float = 30.0) -> None:
        """Stop the workers. Calls still in flight (a chunk that stopped at the budget leaves
        some) may finish for ``drain_s`` seconds, so their answers reach the cassettes."""
        for ch in list(self.channels.values()):
            try:
                ch.send(("stop", drain_s))
            except (ConnectionError, RuntimeError):
                pass
        readers = list(self._readers.values())
        if readers:
            await asyncio.wait(readers, timeout=drain_s + 5)
        for r in readers:
            r.cancel()
        for ch in list(self.channels.values()):
            ch.close()
        self.channels.clear()

    def join(self, timeout: float = 10.0) -> None:
        """Wait for the processes; terminate the ones that do not exit."""
        for s in self.socks:
            try:
                s.close()
            except OSError:
                pass
        for p in self.procs:
            p.join(timeout=timeout)
            if p.is_alive():
                p.terminate()
                p.join(timeout=2)
        if self.coordinator is not None:
            self.coordinator.close()


class WorkerExecutor:
    """Players in ``n`` worker processes of this machine (``--workers N``).

    The parent commits every outcome (the ledger); the workers' clients take their limits
    and write their cassettes through the parent's coordinator, and share one spend total.

    Args:
        n: worker processes.
        cassettes: the run's cassettes (read once by the preflight; the coordinator writes
            them).
    """

    def __init__(self, n: int, cassettes: Any = None) -> None:
        self.n = n
        self.cassettes = cassettes
        self.description = f"{n} worker processes"

    def play(self, spec: PlayerSpec, ledger, units: list[Unit], *,
             chunks_in_flight: int) -> None:
        from harness.openloop.loop import DRAIN_S, run_loop

        refs = [u for u in units if u.condition is None]
        llm = [u for u in units if u.condition is not None]
        coordinator = None
        wspec = WorkerSpec(spec)
        if llm:
            from harness.providers.shared import Coordinator

            assert spec.llm is not None, "LLM units without the LLM options"
            coordinator = Coordinator(spec.llm.registry, spec.llm.cassette_dir,
                                      cassettes=self.cassettes)
            store = coordinator.cassettes
            models = sorted({u.condition.model for u in llm})
            wspec = WorkerSpec(spec, {m: store.existed(m) for m in models},
                               # the replay index, read once here (forked workers share it)
                               {m: store.cassette(m).index for m in models})
        pool = WorkerPool(self.n, wspec, coordinator, spend=bool(llm))
        import torch  # noqa: F401 - imported once here: the forked workers inherit it

        pool.start()  # forked before this process runs an event loop or a display thread

        async def main() -> None:
            ledger.stats.start_play()
            drain = 0.0
            try:
                if refs:
                    await pool.play(refs, ledger, per_worker=1)
                if llm:
                    pool.on_counters = ledger.counters
                    per_worker = max(1, -(-chunks_in_flight * len(ledger.conditions) // self.n))
                    await pool.play(llm, ledger, per_worker=per_worker, hand_on_idle=True)
                drain = DRAIN_S
            finally:
                await pool.aclose(drain)

        try:
            run_loop(main())
        finally:
            pool.join()
