"""Where a provider client takes its limits and writes its cassettes: in this process, or
through the process that coordinates a run's workers (:mod:`.shared`).

* :class:`Limits` gives, per model, a *slot* for every attempt: the model's concurrency and
  its rate limits (rpm / tpm, a 429's cool-down) are held while the attempt runs.
  :class:`LocalLimits` keeps them in this process's event loop (one semaphore and one
  :class:`~harness.providers.ratelimit.RateLimiter` per model).
* :class:`CassetteStore` answers replays and takes new exchanges write-ahead: ``append``
  returns once the record is in the cassette file (fsync'd when asked), so the caller never
  sees an answer that a kill could lose. :class:`LocalCassettes` is the cassette files of
  this process (:class:`~harness.providers.cassette.Cassette`).

Both have a cross-process twin in :mod:`harness.providers.shared` with the same behaviour,
so the budget, the limits and the one-writer rule hold across worker processes.
"""

from __future__ import annotations

import asyncio
import os
import weakref
from pathlib import Path
from typing import Any, Protocol

from harness.providers.cassette import Cassette, cassette_path
from harness.providers.errors import CassetteDamagedError, ProviderConfigError
from harness.providers.ratelimit import RateLimiter
from harness.providers.registry import ModelSpec


class Slot(Protocol):
    """One attempt's hold on a model's limits (an async context manager)."""

    async def __aenter__(self) -> Slot: ...

    async def __aexit__(self, *exc: object) -> None: ...


class ModelLimits(Protocol):
    """The limits of one model."""

    def slot(self) -> Slot:
        """Wait for concurrency and rate limits, hold them for one attempt."""

    def add_tokens(self, n: int) -> None:
        """Count an answer's tokens (tpm)."""

    def cool_down(self, seconds: float) -> None:
        """Hold new attempts of the model for ``seconds`` (a 429's Retry-After)."""


class Limits(Protocol):
    """Limits of every model of a client."""

    def for_model(self, spec: ModelSpec) -> ModelLimits: ...


class _LocalSlot:
    def __init__(self, sem: asyncio.Semaphore, limiter: RateLimiter) -> None:
        self.sem, self.limiter = sem, limiter

    async def __aenter__(self) -> _LocalSlot:
        await self.sem.acquire()
        try:
            await self.limiter.acquire()
        except BaseException:
            self.sem.release()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.sem.release()


class LocalModelLimits:
    """A model's concurrency (a semaphore) and rate limits, in one event loop."""

    def __init__(self, spec: ModelSpec) -> None:
        if spec.concurrency < 1:
            raise ProviderConfigError(f"model {spec.name!r}: concurrency must be >= 1, not "
                                      f"{spec.concurrency}", model=spec.name)
        self.sem = asyncio.Semaphore(spec.concurrency)
        self.limiter = RateLimiter(spec.rpm, spec.tpm)

    def slot(self) -> _LocalSlot:
        return _LocalSlot(self.sem, self.limiter)

    def add_tokens(self, n: int) -> None:
        self.limiter.add_tokens(n)

    def cool_down(self, seconds: float) -> None:
        self.limiter.cool_down(seconds)


class LocalLimits:
    """Per-model limits of this process (asyncio primitives belong to one loop: a new loop
    gets new ones)."""

    def __init__(self) -> None:
        self._by_model: dict[str, tuple[Any, LocalModelLimits]] = {}

    def for_model(self, spec: ModelSpec) -> LocalModelLimits:
        loop = asyncio.get_running_loop()
        got = self._by_model.get(spec.name)
        if got is None or got[0] is not loop:
            got = (loop, LocalModelLimits(spec))
            self._by_model[spec.name] = got
        return got[1]


class CassetteStore(Protocol):
    """The cassettes a client replays from and records into."""

    def get(self, model: str, key: str) -> dict[str, Any] | None:
        """The recorded exchange of ``key``, or ``None``."""

    def existed(self, model: str) -> bool:
        """Whether the model's cassette existed when first opened (record mode ``once``)."""

    async def append(self, model: str, record: dict[str, Any]) -> None:
        """Write one exchange; in the file (and fsync'd when the store syncs) on return."""

    async def claim(self, model: str, key: str) -> dict[str, Any] | None:
        """Before a live call: ``None`` to go ahead, or the answer another process recorded
        for ``key`` meanwhile (one live call per key across a run's workers)."""

    def unclaim(self, model: str, key: str) -> None:
        """A claimed live call failed: let the next process waiting for ``key`` try."""

    def close(self) -> None: ...


class LocalCassettes:
    """The cassette files of one directory, opened on first use, written by this process.

    Args:
        directory: the cassette directory.
        fsync: fsync every record (off the event loop: the caller waits, the loop does not).
        slim: keep only the answer fields of recorded exchanges in memory
            (:data:`~harness.providers.cassette.ANSWER_FIELDS`).
    """

    def __init__(self, directory: str | os.PathLike[str], *, fsync: bool = True,
                 slim: bool = True) -> None:
        self.directory = Path(directory)
        self.fsync = fsync
        self.slim = slim
        self._cassettes: dict[str, Cassette] = {}
        self._refused: dict[str, CassetteDamagedError] = {}

    def cassette(self, model: str) -> Cassette:
        """The (loaded once) cassette of a model."""
        c = self._cassettes.get(model)
        if c is None:
            refused = self._refused.get(model)
            if refused is not None:  # read once: every later call meets the same refusal
                raise refused
            try:
                c = Cassette(cassette_path(self.directory, model), fsync=self.fsync,
                             slim=self.slim)
            except CassetteDamagedError as exc:
                exc.model = model
                self._refused[model] = exc
                raise
            self._cassettes[model] = c
        return c

    def get(self, model: str, key: str) -> dict[str, Any] | None:
        return self.cassette(model).get(key)

    def existed(self, model: str) -> bool:
        return self.cassette(model).existed

    def append_now(self, model: str, record: dict[str, Any]) -> int | None:
        """Write one exchange into the OS; returns the descriptor to fsync (or ``None``)."""
        return self.cassette(model).append(record, sync=False)

    async def claim(self, model: str, key: str) -> dict[str, Any] | None:
        return None  # one process: the client's own in-flight table shares answers

    def unclaim(self, model: str, key: str) -> None:
        pass

    async def append(self, model: str, record: dict[str, Any]) -> None:
        fd = self.append_now(model, record)
        if fd is not None:  # durable across power loss too, without blocking the event loop
            await group_fsync(fd)

    def sync(self) -> None:
        """fsync every cassette written to."""
        for c in self._cassettes.values():
            c.sync()

    def close(self) -> None:
        for c in self._cassettes.values():
            c.close()


class _GroupSync:
    """The fsyncs of one descriptor in one event loop: a group commit.

    An append waits for the first fsync that *starts* after its write, so it is durable when
    its wait ends, as with one fsync per record; but the records written while an fsync runs
    share the next one (one thread hop and one fsync for a group instead of one each).
    """

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.running = False
        self.next: asyncio.Future[None] | None = None  # the fsync that starts next

    async def sync(self) -> None:
        if self.next is None:
            self.next = asyncio.get_running_loop().create_future()
        fut = self.next
        if not self.running:
            self._start()
        await asyncio.shield(fut)  # a cancelled waiter does not cancel the group's fsync

    def _start(self) -> None:
        fut, self.next = self.next, None
        assert fut is not None
        self.running = True
        task = asyncio.ensure_future(asyncio.to_thread(fsync_quietly, self.fd))

        def done(t: asyncio.Future[None]) -> None:
            self.running = False
            if t.cancelled():
                fut.cancel()
            elif t.exception() is not None:
                fut.set_exception(t.exception())  # type: ignore[arg-type]
            else:
                fut.set_result(None)
            if self.next is not None:  # written while this fsync ran: one more for them
                self._start()

        task.add_done_callback(done)


#: event loop -> fd -> its group commit (an idle one holds no reference to its loop, so the
#: entries of a finished loop go with it)
_SYNCS: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, dict[int, _GroupSync]] = \
    weakref.WeakKeyDictionary()


async def group_fsync(fd: int) -> None:
    """Wait until everything written to ``fd`` before this call is fsync'd (off the event
    loop; concurrent callers share fsyncs, see :class:`_GroupSync`)."""
    per_loop = _SYNCS.setdefault(asyncio.get_running_loop(), {})
    g = per_loop.get(fd)
    if g is None:
        g = per_loop[fd] = _GroupSync(fd)
    await g.sync()


def fsync_quietly(fd: int) -> None:
    """fsync, ignoring a descriptor closed meanwhile."""
    try:
        os.fsync(fd)
    except OSError:
        pass
