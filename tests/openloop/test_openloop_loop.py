"""The event loop switch: asyncio by default, uvloop only with ``HARNESS_UVLOOP=1``."""

from __future__ import annotations

import asyncio
import importlib.util

import pytest

from harness.openloop.loop import loop_name, run_loop


async def _loop_module() -> str:
    return type(asyncio.get_running_loop()).__module__


@pytest.mark.parametrize("value", [None, "0", ""])
def test_asyncio_unless_asked(monkeypatch, value):
    if value is None:
        monkeypatch.delenv("HARNESS_UVLOOP", raising=False)
    else:
        monkeypatch.setenv("HARNESS_UVLOOP", value)
    assert loop_name() == "asyncio"
    assert run_loop(_loop_module()).startswith("asyncio")


def test_uvloop_when_asked(monkeypatch):
    monkeypatch.setenv("HARNESS_UVLOOP", "1")
    if importlib.util.find_spec("uvloop") is None:
        with pytest.raises(ImportError, match="HARNESS_UVLOOP=1 but uvloop is not installed"):
            run_loop(_loop_module())
    else:
        assert loop_name() == "uvloop"
        assert run_loop(_loop_module()).startswith("uvloop")
