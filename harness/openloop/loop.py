"""The event loop of a run's processes: asyncio's, or uvloop's when it is installed.

uvloop (``pip install 'harness[fast]'``) runs the same coroutines on libuv; it is used when
it can be imported unless ``HARNESS_UVLOOP=0`` (docs/benchmarks.md has the figures that
decided it).
"""

from __future__ import annotations

import asyncio
import os
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")
#: Environment switch: ``0`` never uses uvloop, ``1`` requires it, unset uses it if present.
UVLOOP_ENV = "HARNESS_UVLOOP"


def uvloop_module() -> Any:
    """The uvloop module when it is to be used, else ``None``.

    Raises:
        ImportError: ``HARNESS_UVLOOP=1`` and uvloop is not installed.
    """
    want = os.environ.get(UVLOOP_ENV, "")
    if want == "0":
        return None
    try:
        import uvloop
    except ImportError:
        if want == "1":
            raise ImportError(f"{UVLOOP_ENV}=1 but uvloop is not installed "
                              "(pip install 'harness[fast]')") from None
        return None
    return uvloop


def run_loop(coro: Coroutine[Any, Any, T]) -> T:
    """Run ``coro`` to completion on a new event loop (uvloop's when available)."""
    uv = uvloop_module()
    if uv is not None:
        return uv.run(coro)
    return asyncio.run(coro)


def loop_name() -> str:
    """``uvloop`` or ``asyncio`` (what :func:`run_loop` uses)."""
    return "uvloop" if uvloop_module() is not None else "asyncio"
