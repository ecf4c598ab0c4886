"""Limits and cassettes shared by the worker processes of one run, through its parent.

A run with worker processes has one **coordinator** (in the parent) and one **link** per
worker (a socket pair, length-prefixed pickles). Workers make the calls; the coordinator

* holds every model's concurrency and rate limits for all workers together: a worker asks
  for a slot before every attempt (``acq``) and gives it back after (``rel``); tokens
  (``tok``) and a 429's cool-down (``cool``) count for everyone; a worker that dies gives
  back what it held. A model without rpm and tpm limits is **leased** instead
  (:mod:`harness.providers.leases`): its concurrency is split over the workers once, each
  takes its slots in its own event loop with no message per call;
* is the one writer of every cassette: a worker sends a new exchange (``cas``) and gets its
  answer only once the record is in the file and fsync'd, as a single process does; an
  exchange whose key is already recorded is not written twice;
* makes one live call per request key for the whole run, as one process's in-flight table
  does: a worker claims a key before calling (``claim``); a second worker asking for the same
  key waits for the first one's answer (or, if that call fails, ``unclaim``, takes its turn).

Workers replay from their own read-only index of the cassette files (answer fields only:
the prompts stay on disk), updated with the exchanges they record. Everything that is not a
provider message passes through to the run's own handler (chunks to play, their results).
"""

from __future__ import annotations

import asyncio
import os
import pickle
import struct
from collections import Counter
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

from harness.providers.cassette import Cassette, cassette_path
from harness.providers.leases import LeasedModelLimits, Leases, WorkerLeases
from harness.providers.limits import LocalCassettes, LocalModelLimits, group_fsync
from harness.providers.registry import ModelRegistry, ModelSpec

_LEN = struct.Struct(">I")
#: Message kinds the coordinator answers itself.
PROVIDER_KINDS = frozenset({"acq", "rel", "tok", "cool", "cas", "claim", "unclaim",
                            "returned"})


class Channel:
    """Length-prefixed pickled messages over an asyncio stream pair (one per worker)."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer

    @classmethod
    async def open(cls, sock) -> Channel:
        """A channel over a connected socket (one end of a ``socket.socketpair()``)."""
        reader, writer = await asyncio.open_connection(sock=sock, limit=1 << 20)
        return cls(reader, writer)

    def send(self, msg: tuple) -> None:
        """Queue one message (never blocks: the transport buffers it)."""
        blob = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
        self.writer.write(_LEN.pack(len(blob)) + blob)

    async def drain(self) -> None:
        """Wait until the buffered messages are handed to the OS (nothing to wait for when the
        other side has gone: a parent that stopped reading, a worker that died)."""
        try:
            await self.writer.drain()
        except ConnectionError:
            pass

    async def recv(self) -> tuple | None:
        """The next message, or ``None`` at the end of the stream (the other side is gone)."""
        try:
            head = await self.reader.readexactly(_LEN.size)
            (n,) = _LEN.unpack(head)
            return pickle.loads(await self.reader.readexactly(n))
        except (asyncio.IncompleteReadError, ConnectionError):
            return None

    def close(self) -> None:
        """Close the stream."""
        try:
            self.writer.close()
        except RuntimeError:  # the loop is closed already
            pass


# -- the parent's side -----------------------------------------------------------------------

class Coordinator:
    """The parent's half: the limits of every model and the one writer of every cassette.

    Args:
        registry: the run's models (their concurrency, rpm, tpm).
        cassette_dir: the cassette directory.
        fsync: fsync every record before answering the worker.
        cassettes: the cassettes, if this process has them open already.
    """

    def __init__(self, registry: ModelRegistry, cassette_dir: str | os.PathLike[str], *,
                 fsync: bool = True, cassettes: LocalCassettes | None = None) -> None:
        self.registry = registry
        self.cassettes = cassettes or LocalCassettes(cassette_dir, fsync=fsync)
        self._limits: dict[str, LocalModelLimits] = {}
        self._held: dict[int, Counter[str]] = {}  # live workers -> slots they hold
        # (model, key) -> [owner worker, waiting (channel, request id)...]
        self._claims: dict[tuple[str, str], list[Any]] = {}
        self._tasks: set[asyncio.Task] = set()
        self._links: dict[int, Channel] = {}
        self.lease_book = Leases(self._links)

    def add_worker(self, worker: int, channel: Channel | None = None) -> None:
        """Register a worker (and its channel) before it sends anything."""
        self._held.setdefault(worker, Counter())
        if channel is not None:
            self._links[worker] = channel

    def start_leases(self) -> None:
        """Lease the concurrency of every model without rpm/tpm to the registered workers
        (:meth:`Leases.start`); sent before any chunk."""
        self.lease_book.start(self.registry)

    def retire(self, worker: int, heir: int) -> bool:
        """``worker`` has no chunk left: its leased slots go to ``heir``
        (:meth:`Leases.retire`)."""
        return self.lease_book.retire(worker, heir)

    @property
    def retired(self) -> set[int]:
        """Workers that handed their leases on (no chunk is sent to them while so)."""
        return self.lease_book.retired

    def leases(self, model: str) -> dict[int, int]:
        """The slots of a leased model per worker (empty: not leased)."""
        return self.lease_book.of(model)

    def _model(self, name: str) -> LocalModelLimits:
        lim = self._limits.get(name)
        if lim is None:
            lim = self._limits[name] = LocalModelLimits(self.registry.get(name))
        return lim

    def handle(self, worker: int, channel: Channel, msg: tuple) -> bool:
        """Answer a provider message of ``worker``; ``False`` if ``msg`` is not one."""
        kind = msg[0]
        if kind not in PROVIDER_KINDS:
            return False
        if kind == "acq":
            self._spawn(self._grant(worker, channel, msg[1], msg[2]))
        elif kind == "rel":
            held = self._held.get(worker, Counter())
            if held[msg[1]] > 0:
                held[msg[1]] -= 1
                self._model(msg[1]).sem.release()
        elif kind == "tok":
            self._model(msg[1]).add_tokens(int(msg[2]))
        elif kind == "cool":
            self._model(msg[1]).cool_down(float(msg[2]))
            self.lease_book.relay_cool(worker, msg[1], float(msg[2]))
        elif kind == "cas":
            self._spawn(self._append(channel, msg[1], msg[2], msg[3]))
        elif kind == "claim":
            self._claim(worker, channel, msg[1], msg[2], msg[3])
        elif kind == "unclaim":
            self._release_claim((msg[1], msg[2]), None)
        elif kind == "returned":  # a retiree's slots, free now: to its heir
            self.lease_book.returned(worker)
        return True

    def _claim(self, worker: int, channel: Channel, rid: int, model: str, key: str) -> None:
        rec = self.cassettes.cassette(model).get(key)
        if rec is not None:  # recorded by another worker meanwhile
            channel.send(("ok", rid, rec))
            return
        claim = self._claims.get((model, key))
        if claim is None:
            self._claims[(model, key)] = [worker]
            channel.send(("ok", rid, None))  # go ahead
        else:
            claim.append((channel, rid))

    def _release_claim(self, mk: tuple[str, str], record: dict | None) -> None:
        """The claimed call ended: its waiters get the answer, or the next one goes."""
        claim = self._claims.pop(mk, None)
        if claim is None:
            return
        waiters = claim[1:]
        if record is not None:
            for ch, rid in waiters:
                ch.send(("ok", rid, record))
        elif waiters:
            (ch, rid), rest = waiters[0], waiters[1:]
            owner = next((w for w, c in self._links.items() if c is ch), -1)
            self._claims[mk] = [owner, *rest]
            ch.send(("ok", rid, None))

    def _spawn(self, coro: Awaitable[None]) -> None:
        t = asyncio.ensure_future(coro)
        self._tasks.add(t)
        t.add_done_callback(self._tasks.discard)

    async def _grant(self, worker: int, channel: Channel, rid: int, model: str) -> None:
        lim = self._model(model)
        await lim.sem.acquire()
        try:
            await lim.limiter.acquire()
        except BaseException:
            lim.sem.release()
            raise
        held = self._held.get(worker)
        if held is None:  # the worker died meanwhile
            lim.sem.release()
            return
        held[model] += 1
        channel.send(("ok", rid, None))

    async def _append(self, channel: Channel, rid: int, model: str, record: dict) -> None:
        try:
            cas = self.cassettes.cassette(model)
            fd = None if record["key"] in cas else self.cassettes.append_now(model, record)
            if fd is not None:
                await group_fsync(fd)
        except Exception as exc:  # noqa: BLE001 - the worker's call fails with it
            channel.send(("err", rid, f"{type(exc).__name__}: {exc}"))
            self._release_claim((model, record.get("key")), None)
            return
        channel.send(("ok", rid, None))
        self._release_claim((model, record["key"]), cas.get(record["key"]))

    def worker_gone(self, worker: int) -> None:
        """Give back every slot and claim a worker held (it died or was stopped)."""
        for model, n in (self._held.pop(worker, None) or Counter()).items():
            for _ in range(n):
                self._model(model).sem.release()
        self.lease_book.gone(worker)  # its leases go to live workers: its calls are over
        dead = self._links.get(worker)
        for mk, claim in list(self._claims.items()):
            claim[1:] = [(ch, rid) for ch, rid in claim[1:] if ch is not dead]  # its waits
            if claim[0] == worker:
                self._release_claim(mk, None)
        self._links.pop(worker, None)

    def close(self) -> None:
        """Close the cassette files."""
        for t in list(self._tasks):
            t.cancel()
        self.cassettes.close()


# -- a worker's side -------------------------------------------------------------------------

class Link:
    """A worker's half of its channel: requests with answers, and a dispatch loop.

    Args:
        channel: the channel to the parent.
        on_message: called with every message that is not an answer (``None`` at the end).
    """

    def __init__(self, channel: Channel, on_message: Callable[[tuple | None], None]) -> None:
        self.channel = channel
        self.on_message = on_message
        self._pending: dict[int, asyncio.Future] = {}
        self._next = 0

    def send(self, msg: tuple) -> None:
        """Send one message."""
        self.channel.send(msg)

    async def request(self, kind: str, *args: Any) -> Any:
        """Send ``(kind, id, *args)`` and wait for the parent's answer."""
        self._next += 1
        rid = self._next
        fut = asyncio.get_running_loop().create_future()
        self._pending[rid] = fut
        self.channel.send((kind, rid, *args))
        try:
            return await fut
        finally:
            self._pending.pop(rid, None)

    async def run(self) -> None:
        """Dispatch incoming messages until the parent closes the channel."""
        while True:
            msg = await self.channel.recv()
            if msg is None:
                for fut in self._pending.values():
                    if not fut.done():
                        fut.set_exception(ConnectionError("the run's parent process is gone"))
                self.on_message(None)
                return
            kind = msg[0]
            if kind in ("ok", "err"):
                fut = self._pending.get(msg[1])
                if fut is not None and not fut.done():
                    if kind == "ok":
                        fut.set_result(msg[2])
                    else:
                        fut.set_exception(OSError(msg[2]))
                continue
            self.on_message(msg)


class _RemoteSlot:
    def __init__(self, link: Link, model: str) -> None:
        self.link, self.model = link, model

    async def __aenter__(self) -> _RemoteSlot:
        await self.link.request("acq", self.model)
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.link.send(("rel", self.model))


class RemoteModelLimits:
    """One model's limits, held by the coordinator for every worker."""

    def __init__(self, link: Link, model: str, *, counts_tokens: bool = True) -> None:
        self.link, self.model = link, model
        self.counts_tokens = counts_tokens  # False: no tpm limit, nothing to tell

    def slot(self) -> _RemoteSlot:
        return _RemoteSlot(self.link, self.model)

    def add_tokens(self, n: int) -> None:
        if n > 0 and self.counts_tokens:
            self.link.send(("tok", self.model, int(n)))

    def cool_down(self, seconds: float) -> None:
        if seconds > 0:
            self.link.send(("cool", self.model, float(seconds)))


class RemoteLimits:
    """:class:`~harness.providers.limits.Limits` held by the coordinator, or leased to this
    worker (:class:`~harness.providers.leases.WorkerLeases`: :meth:`on_message` takes the
    coordinator's ``lease``, ``unlease`` and ``cool`` messages)."""

    def __init__(self, link: Link) -> None:
        self.link = link
        self._by_model: dict[str, RemoteModelLimits | LeasedModelLimits] = {}
        self.leased = WorkerLeases(link, self._by_model)

    def for_model(self, spec: ModelSpec) -> RemoteModelLimits | LeasedModelLimits:
        got = self._by_model.get(spec.name)
        if got is None:
            got = self.leased.limits(spec) or RemoteModelLimits(
                self.link, spec.name, counts_tokens=spec.tpm is not None)
            self._by_model[spec.name] = got
        return got

    def on_message(self, msg: tuple) -> bool:
        """A lease message taken (``False``: any other message)."""
        return self.leased.on_message(msg)


class RemoteCassettes:
    """A worker's cassettes: a read-only index of the files; new exchanges are written by
    the coordinator (:class:`Coordinator`) before the caller sees them.

    Args:
        link: the link to the parent.
        directory: the cassette directory.
        existed: model -> whether its cassette existed before the run.
        index: model -> the slim index the parent read (``None``: read the files here).
    """

    def __init__(self, link: Link, directory: str | os.PathLike[str],
                 existed: dict[str, bool], index: dict[str, dict] | None = None) -> None:
        self.link = link
        self.directory = Path(directory)
        self._existed = dict(existed)
        self._index: dict[str, dict[str, dict[str, Any]]] = dict(index or {})

    def _model(self, model: str) -> dict[str, dict[str, Any]]:
        idx = self._index.get(model)
        if idx is None:
            c = Cassette(cassette_path(self.directory, model), fsync=False, slim=True)
            idx = self._index[model] = c.index
            self._existed.setdefault(model, c.existed)
        return idx

    def get(self, model: str, key: str) -> dict[str, Any] | None:
        return self._model(model).get(key)

    def existed(self, model: str) -> bool:
        self._model(model)
        return self._existed[model]

    async def append(self, model: str, record: dict[str, Any]) -> None:
        await self.link.request("cas", model, record)
        self._model(model).setdefault(record["key"], record)

    async def claim(self, model: str, key: str) -> dict[str, Any] | None:
        rec = await self.link.request("claim", model, key)
        if rec is not None:
            self._model(model).setdefault(key, rec)
        return rec

    def unclaim(self, model: str, key: str) -> None:
        self.link.send(("unclaim", model, key))

    def close(self) -> None:
        self._index.clear()
