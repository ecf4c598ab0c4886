"""Worker processes of one ``harness run`` (``--workers N``): chunks of keyframes played in
parallel, each worker with its own event loop and litellm client.

The parent plans the work (which agent plays which keyframes, in chunks), sends chunks to
the workers and commits every finished chunk to the run directory itself: the run directory
keeps its one writer. The workers' provider clients take their limits and write their
cassettes through the parent's :class:`~harness.providers.shared.Coordinator`, so each model's
concurrency, rpm and tpm hold for all workers together and every cassette has one writer;
the budget (``--max-cost``) is one shared total (:class:`~harness.openloop.session.SharedSpend`).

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
from dataclasses import dataclass, field, fields
from typing import Any

from harness.openloop.rollout import OpenLoopData
from harness.openloop.runner import AgentCounters, BudgetExceeded, Unit, keyframe_batch
from harness.types import DecisionRecord, KeyframeResult

#: Environment variable choosing the multiprocessing start method (default: fork on Linux).
START_ENV = "HARNESS_MP_START"
#: The counters a worker reports per condition (summed by the parent).
COUNTER_FIELDS = tuple(f.name for f in fields(AgentCounters) if f.name not in
                       ("decisions", "failed"))


@dataclass
class LLMWorkerSpec:
    """What a worker needs for LLM conditions: the provider client's options."""

    registry: Any  # ModelRegistry (concurrency overrides applied)
    templates: Any  # TemplateRegistry (not picklable: a spawned worker loads templates_dir)
    cassette_dir: str
    record_mode: str
    offline: bool
    use_cache: bool
    max_cost: float | None
    strict_protocol: bool
    existed: dict[str, bool] = field(default_factory=dict)
    index: dict[str, dict[str, dict]] = field(default_factory=dict)  # model -> slim index
    templates_dir: str | None = None  # the run's extra template directory

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "templates": None}

    def template_registry(self) -> Any:
        """The templates (loaded here when this spec was pickled)."""
        if self.templates is None:
            from harness.prompts import load_registry

            self.templates = load_registry(self.templates_dir)
        return self.templates


@dataclass
class WorkerSpec:
    """Everything a worker builds its players from (inherited when forked, else pickled)."""

    data: OpenLoopData
    model: Any  # OutcomeModel
    references: list[str]
    llm: LLMWorkerSpec | None = None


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


class _Worker:
    def __init__(self, index: int, spec: WorkerSpec, spend: Any, link) -> None:
        from harness.openloop.session import make_predictor
        from harness.policies import PolicyContext, resolve
        from harness.providers.shared import RemoteLimits

        self.index, self.spec, self.link = index, spec, link
        self.limits = RemoteLimits(link)  # before any chunk: the leases come first
        self.predict = make_predictor(spec.model)
        ctx = PolicyContext(config=spec.data.config, dataset=spec.data.dataset)
        self.refs = {n: resolve(n, ctx) for n in spec.references}
        self.spend = spend
        self.setup = None
        self.client = None
        self.policies: dict[str, Any] = {}
        self.sent: dict[str, AgentCounters] = {}
        self.tasks: set[asyncio.Task] = set()

    def _llm(self):
        if self.setup is None:
            from harness.openloop.session import LLMSetup, SharedSpend
            from harness.providers.client import ProviderClient
            from harness.providers.registry import registry_from_dict
            from harness.providers.retry import RetryBudget
            from harness.providers.shared import RemoteCassettes

            llm = self.spec.llm
            assert llm is not None, "an LLM chunk for a worker without LLM conditions"
            # registering the registry's secrets in this process too (spawned workers)
            reg = registry_from_dict({"models": [m.model_dump() for m in llm.registry.models]},
                                     source=llm.registry.source or "registry")
            self.client = ProviderClient(
                reg, cassette_dir=llm.cassette_dir, record_mode=llm.record_mode,
                offline=llm.offline, use_cache=llm.use_cache,
                retry_budget=RetryBudget(min_retries=100),
                limits=self.limits,
                cassettes=RemoteCassettes(self.link, llm.cassette_dir, llm.existed,
                                          llm.index))
            self.setup = LLMSetup.for_data(llm.template_registry(), self.client, self.spec.data,
                                           max_cost=llm.max_cost,
                                           strict_protocol=llm.strict_protocol,
                                           spend=SharedSpend(self.spend))
        return self.setup

    def policy(self, unit: Unit):
        if unit.condition is None:
            return self.refs[unit.agent]
        p = self.policies.get(unit.agent)
        if p is None:
            c = unit.condition
            p = self.policies[unit.agent] = self._llm().llm_policy(c.model, c.strategy)
        return p

    def counters(self) -> dict[str, dict[str, Any]]:
        """Counter changes per condition since the last report."""
        if self.setup is None:
            return {}
        out: dict[str, dict[str, Any]] = {}
        for agent, c in self.setup.stats.per_agent.items():
            last = self.sent.setdefault(agent, AgentCounters())
            delta = {f: getattr(c, f) - getattr(last, f) for f in COUNTER_FIELDS
                     if f != "cost_unknown"}
            delta["cost_unknown"] = c.cost_unknown
            if any(v for v in delta.values()):
                out[agent] = delta
            for f in COUNTER_FIELDS:
                setattr(last, f, getattr(c, f))
        return out

    async def play(self, uid: int, unit: Unit) -> None:
        from harness.openloop.rollout import play_keyframes

        try:
            policy = self.policy(unit)
            keyframes = keyframe_batch(unit.keyframes, self.spec.data.dataset.index_of)
            c = unit.condition
            res, dec = await play_keyframes(self.spec.data, keyframes, policy, self.predict,
                                            agent=unit.agent, model=c and c.model,
                                            strategy=c and c.strategy)
        except BudgetExceeded as exc:
            self.link.send(("budget", uid, str(exc), self.counters()))
        except Exception as exc:  # noqa: BLE001 - the condition fails, as in one process
            self.link.send(("error", uid, f"{type(exc).__name__}: {exc}", self.counters()))
        else:
            self.link.send(("done", uid, res, dec, self.counters()))

    def close(self) -> None:
        if self.client is not None:
            self.client.close()


async def _serve(index: int, sock: socket.socket, spec: WorkerSpec, spend: Any) -> None:
    from harness.providers.shared import Channel, Link

    channel = await Channel.open(sock)
    done = asyncio.get_running_loop().create_future()
    worker: _Worker | None = None

    def on_message(msg: tuple | None) -> None:
        if msg is None or msg[0] == "stop":
            if not done.done():
                done.set_result(msg[1] if msg else 0.0)
            return
        if worker.limits.on_message(msg):  # a lease or a relayed cool-down
            return
        if msg[0] == "play":
            t = asyncio.ensure_future(worker.play(msg[1], msg[2]))
            worker.tasks.add(t)
            t.add_done_callback(worker.tasks.discard)

    link = Link(channel, on_message)
    worker = _Worker(index, spec, spend, link)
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
    final = worker.counters()
    if final:
        channel.send(("counters", 0, final))
    worker.close()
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

    async def play(self, units: Sequence[Unit], *, per_worker: int,
                   on_done: Callable[[Unit, list[KeyframeResult], list[DecisionRecord],
                                      dict], None],
                   on_failed: Callable[[Unit, str, str, dict], bool],
                   skip: Callable[[Unit], bool] | None = None,
                   hand_on_idle: bool = False) -> None:
        """Play ``units`` on the workers, at most ``per_worker`` chunks in flight on each.

        Args:
            on_done: ``(unit, results, decisions, counters)`` for every finished chunk.
            on_failed: ``(unit, kind, message, counters)`` for a chunk that raised (kind
                ``budget`` or ``error``); returns whether to go on sending chunks.
            skip: units for which it returns True when their turn comes are not played (a
                condition stopped meanwhile).
            hand_on_idle: once nothing is left to send, a worker with no chunk in flight
                hands its leased slots to the worker with the most chunks in flight
                (:meth:`~harness.providers.shared.Coordinator.retire`): the run's tail is
                played with the whole concurrency, not with each worker's share.

        Raises:
            WorkerError: every worker died.
        """
        await self._connect()
        queue = list(units)[::-1]  # pop() from the end: the first unit first
        inflight: dict[int, dict[int, Unit]] = {i: {} for i in self.channels}
        next_uid = 0
        stopped = False
        finished = asyncio.get_running_loop().create_future()

        def fail(exc: BaseException) -> None:
            if not finished.done():
                finished.set_exception(exc)

        coord = self.coordinator
        retired = coord.retired if coord is not None else set()

        def feed() -> None:
            nonlocal next_uid
            for i in sorted(inflight, key=lambda w: len(inflight[w])):
                while (not stopped and queue and len(inflight[i]) < per_worker
                       and i not in retired):
                    unit = queue.pop()
                    if skip is not None and skip(unit):
                        continue
                    next_uid += 1
                    inflight[i][next_uid] = unit
                    self.channels[i].send(("play", next_uid, unit))
            if hand_on_idle and coord is not None and not stopped and not queue:
                busy = [w for w in inflight if inflight[w] and w not in retired]
                for i in [w for w in inflight if not inflight[w] and w not in retired]:
                    if busy:
                        coord.retire(i, max(busy, key=lambda w: (len(inflight[w]), -w)))
            if not inflight:
                fail(WorkerError(
                    f"every worker process died (exit codes "
                    f"{sorted(self.exitcodes.values(), key=str)}); finished chunks are saved: "
                    "run the same command to resume"))
            elif not any(inflight.values()) and (stopped or not queue) and not finished.done():
                finished.set_result(None)

        def on_message(i: int, msg: tuple) -> None:
            nonlocal stopped
            unit = inflight.get(i, {}).pop(msg[1], None)
            if unit is None:
                return
            try:
                if msg[0] == "done":
                    on_done(unit, msg[2], msg[3], msg[4])
                elif not on_failed(unit, msg[0], msg[2], msg[3]):
                    stopped = True
                feed()
            except Exception as exc:  # noqa: BLE001 - a callback failed: end the play with it
                fail(exc)

        def on_gone(i: int) -> None:  # a dead worker's chunks go to the others
            try:
                for unit in inflight.pop(i, {}).values():
                    unit.tries += 1
                    if unit.tries >= 2:
                        on_failed(unit, "error", f"worker {i} died playing this chunk twice "
                                  f"(exit code {self.exitcodes.get(i)})", {})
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


def merge_counters(stats, counters: dict[str, dict[str, Any]]) -> None:
    """Add a worker's counter changes to the run's :class:`~harness.openloop.runner.RunStats`."""
    for agent, delta in counters.items():
        c = stats.agent(agent)
        for f, v in delta.items():
            if f == "cost_unknown":
                if v:
                    c.cost_unknown = stats.cost_unknown = True
                continue
            setattr(c, f, getattr(c, f) + v)
            if hasattr(stats, f):
                setattr(stats, f, getattr(stats, f) + v)
