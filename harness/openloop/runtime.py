"""The process a run plays in: one torch thread, a frozen long-lived heap."""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator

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
