"""Leased concurrency: a model's slots split over a run's worker processes.

A model with neither an rpm nor a tpm limit needs no global count per call: its concurrency
is split over the workers once (:meth:`Leases.start`, 5 over two workers is 3 + 2; a
concurrency below the worker count is not leased), and each worker takes its slots in its
own event loop (:class:`LeasedModelLimits`) with no message to the parent per call. The
parent's :class:`Leases` (held by :class:`~harness.providers.shared.Coordinator`) keeps the
split and moves it:

* a 429's cool-down in one worker is relayed to every other (``cool``);
* a dead worker's share goes to a live worker, preferring one that is not retired;
* a worker with no chunk left *retires*: its share goes to the busiest worker through the
  retiree, which takes its slots back as its calls end (``unlease``), then says so
  (``returned``), so that no slot is ever held twice.

The total in flight never exceeds the model's concurrency (docs/providers.md, "Limits
across workers"; tests/providers/test_providers_shared.py).
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

from harness.providers.limits import LocalModelLimits
from harness.providers.registry import ModelRegistry, ModelSpec


class Leases:
    """The parent's side: which worker holds how many slots of each leased model.

    Args:
        links: worker -> its channel (the coordinator's live dict: a dead worker leaves it).
    """

    def __init__(self, links: dict[int, Any]) -> None:
        self.links = links
        self.shares: dict[str, dict[int, int]] = {}  # leased model -> worker -> its slots
        self._transit: dict[int, tuple[int, dict[str, int]]] = {}  # retiree -> (heir, slots)
        #: workers that handed their leases on (no chunk is sent to them while so)
        self.retired: set[int] = set()

    def start(self, registry: ModelRegistry) -> None:
        """Lease every model without rpm and tpm to the registered workers (split as evenly
        as it goes) and tell each worker its shares."""
        workers = sorted(self.links)
        for spec in registry.models:
            if (spec.rpm is not None or spec.tpm is not None or not workers
                    or spec.concurrency < len(workers) or spec.name in self.shares):
                continue
            base, extra = divmod(spec.concurrency, len(workers))
            self.shares[spec.name] = {w: base + (j < extra) for j, w in enumerate(workers)}
        for w in workers:
            self.links[w].send(("lease", {m: sh[w] for m, sh in self.shares.items()}))

    def of(self, model: str) -> dict[int, int]:
        """The slots of a leased model per worker (empty: not leased)."""
        return dict(self.shares.get(model, {}))

    def retire(self, worker: int, heir: int) -> bool:
        """``worker`` has no chunk left: its leased slots go to ``heir`` (the worker with the
        most work left) once the retiree has taken them back. Returns whether ``worker`` is
        retired (it held leased slots)."""
        back = {}
        for model, shares in self.shares.items():
            k = shares.get(worker, 0)
            if k and heir != worker and heir in shares:
                shares[worker] = 0
                back[model] = k
        if not back or worker not in self.links:
            return False
        self._transit[worker] = (heir, back)
        self.retired.add(worker)
        self.links[worker].send(("unlease", back))
        return True

    def returned(self, worker: int) -> None:
        """A retiree's slots are free now: to its heir."""
        heir, slots = self._transit.pop(worker, (None, {}))
        self._give(heir, slots)

    def gone(self, worker: int) -> None:
        """A dead worker's shares, and the slots it was handing on, go to live workers."""
        heir, slots = self._transit.pop(worker, (None, {}))
        own = {m: shares.pop(worker, 0) for m, shares in self.shares.items()}
        self._give(heir, slots, gone=worker)
        self._give(None, own, gone=worker)
        self.retired.discard(worker)

    def relay_cool(self, worker: int, model: str, seconds: float) -> None:
        """A 429 in ``worker``: the others hold their own slots of a leased model, tell them."""
        if model in self.shares:
            for w, ch in self.links.items():
                if w != worker:
                    ch.send(("cool", model, seconds))

    def _give(self, heir: int | None, slots: dict[str, int], gone: int | None = None) -> None:
        """Lease ``slots`` (model -> count) to ``heir``, or, if it is gone, to the live
        worker with the fewest slots of the model (preferring one that is not retired; a
        retired worker that gets slots may play again)."""
        for model, k in slots.items():
            shares = self.shares.get(model)
            if not k or shares is None:
                continue
            live = [w for w in shares if w in self.links and w != gone]
            to = heir if heir in live else min(
                live, key=lambda w: (w in self.retired, shares[w], w), default=None)
            if to is None:
                continue
            shares[to] += k
            self.retired.discard(to)
            self.links[to].send(("lease", {model: k}))


class LeasedModelLimits(LocalModelLimits):
    """A leased model's slots in one worker: a semaphore of its share (no message per call);
    a cool-down holds this worker at once and is relayed to the others by the parent."""

    def __init__(self, link: Any, spec: ModelSpec, share: int) -> None:
        super().__init__(spec.model_copy(update={"concurrency": share}))
        self.link, self.model = link, spec.name

    def grow(self, k: int) -> None:
        """``k`` more slots (a dead worker's or a retiree's share)."""
        for _ in range(k):
            self.sem.release()

    def cool_down(self, seconds: float) -> None:
        if seconds > 0:
            self.limiter.cool_down(seconds)
            self.link.send(("cool", self.model, float(seconds)))


class WorkerLeases:
    """A worker's side: its shares, from the parent's ``lease``, ``unlease`` and ``cool``
    messages.

    Args:
        link: the worker's link to the parent.
        built: model -> the limits this worker built so far (its RemoteLimits' own dict).
    """

    def __init__(self, link: Any, built: dict[str, Any]) -> None:
        self.link, self.built = link, built
        self.shares: dict[str, int] = {}  # model -> slots leased to this worker
        self._cool_until: dict[str, float] = {}  # relayed cool-downs of models not yet used
        self._tasks: set[asyncio.Task] = set()

    def limits(self, spec: ModelSpec) -> LeasedModelLimits | None:
        """The limits of a model leased to this worker (``None``: not leased here)."""
        share = self.shares.get(spec.name)
        if not share:
            return None
        got = LeasedModelLimits(self.link, spec, share)
        left = self._cool_until.pop(spec.name, 0.0) - time.monotonic()
        if left > 0:
            got.limiter.cool_down(left)
        return got

    def on_message(self, msg: tuple) -> bool:
        """Take a ``lease`` (more slots), an ``unlease`` (give slots back once free: this
        worker has no chunk left) or a relayed ``cool`` (another worker's 429); ``False``
        for any other message."""
        kind = msg[0]
        if kind == "lease":
            for model, k in msg[1].items():
                self.shares[model] = self.shares.get(model, 0) + k
                got = self.built.get(model)
                if isinstance(got, LeasedModelLimits):
                    got.grow(k)
        elif kind == "unlease":
            task = asyncio.ensure_future(self._give_back(dict(msg[1])))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)
        elif kind == "cool":
            model, seconds = msg[1], float(msg[2])
            got = self.built.get(model)
            if isinstance(got, LeasedModelLimits):
                got.limiter.cool_down(seconds)  # not relayed back
            else:
                self._cool_until[model] = max(self._cool_until.get(model, 0.0),
                                              time.monotonic() + seconds)
        else:
            return False
        return True

    async def _give_back(self, slots: dict[str, int]) -> None:
        for model, k in slots.items():
            got = self.built.get(model)
            if isinstance(got, LeasedModelLimits):
                for _ in range(k):  # each slot once the call holding it has ended
                    await got.sem.acquire()
            self.shares[model] = self.shares.get(model, 0) - k
        self.link.send(("returned", slots))
