"""The event loop of a run's processes: asyncio's, or uvloop's when asked for.

uvloop (``pip install uvloop``) runs the same coroutines on libuv. It is opt-in
(``HARNESS_UVLOOP=1``): measured on a whole live run it saved about 3 % of the CPU per call
and no calls/s beyond the noise (docs/benchmarks.md, "uvloop"), too little to make it a
dependency or the default.
"""

from __future__ import annotations

import asyncio
import os
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")
#: Seconds calls still in flight when play ends (a chunk stopped at the budget leaves some)
#: may take to finish, so that what they cost reaches the cassettes.
DRAIN_S = 30.0
#: Environment switch: ``1`` runs on uvloop (it must be installed); unset or ``0``: asyncio.
UVLOOP_ENV = "HARNESS_UVLOOP"


def uvloop_module() -> Any:
    """The uvloop module when it is to be used (``HARNESS_UVLOOP=1``), else ``None``.

    Raises:
        ImportError: ``HARNESS_UVLOOP=1`` and uvloop is not installed.
    """
    if os.environ.get(UVLOOP_ENV, "").strip().lower() not in ("1", "true", "yes"):
        return None
    try:
        import uvloop
    except ImportError:
        raise ImportError(f"{UVLOOP_ENV}=1 but uvloop is not installed (pip install uvloop)"
                          ) from None
    return uvloop


def run_loop(coro: Coroutine[Any, Any, T]) -> T:
    """Run ``coro`` to completion on a new event loop (uvloop's with ``HARNESS_UVLOOP=1``)."""
    try:
        uv = uvloop_module()
    except ImportError:
        coro.close()  # never started: no "never awaited" warning
        raise
    if uv is not None:
        return uv.run(coro)
    return asyncio.run(coro)


def loop_name() -> str:
    """``uvloop`` or ``asyncio`` (what :func:`run_loop` uses)."""
    return "uvloop" if uvloop_module() is not None else "asyncio"


async def drain_calls(timeout_s: float) -> None:
    """Let the loop's other tasks (calls of a chunk that stopped at the budget: a gather
    does not cancel its siblings) finish for up to ``timeout_s``, then cancel them."""
    others = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
    if others:
        _, pending = await asyncio.wait(others, timeout=timeout_s)
        for t in pending:
            t.cancel()
