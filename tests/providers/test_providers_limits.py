"""Rate limits, retry rules and litellm's lean mode (unit level and through litellm)."""

from __future__ import annotations

import asyncio
import random

import httpx
import openai
import pytest
from provider_helpers import make_prompt, make_registry

from harness.providers.errors import ProviderResponseError
from harness.providers.lite import lean_hooks, litellm_module
from harness.providers.ratelimit import RateLimiter
from harness.providers.retry import RetryBudget, RetryPolicy, classify

M = "mock-assertive"


def run(coro):
    return asyncio.run(coro)


def test_rate_limiter_rpm_window():
    lim = RateLimiter(rpm=2, tpm=None, window_s=0.2)

    async def go():
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        for _ in range(3):
            await lim.acquire()
        return loop.time() - t0

    assert run(go()) >= 0.19  # the third start waits for the window


def test_rate_limiter_cool_down():
    lim = RateLimiter(rpm=None, tpm=None)

    async def go():
        loop = asyncio.get_running_loop()
        await lim.acquire()  # no limit: at once
        lim.cool_down(0.2)
        t0 = loop.time()
        await lim.acquire()
        return loop.time() - t0

    assert run(go()) >= 0.19


def test_backoff_grows_and_honours_retry_after():
    p = RetryPolicy(initial_s=1.0, max_s=8.0, jitter_s=0.0)
    rng = random.Random(0)
    waits = [p.backoff_s(n, rng=rng) for n in range(1, 8)]
    assert all(0.5 * min(8.0, 2 ** (n - 1)) <= w <= min(8.0, 2 ** (n - 1)) for n, w in zip(range(1, 8), waits, strict=True))

    class E(Exception):
        response = type("R", (), {"headers": {"retry-after": "500"}})()

    assert p.backoff_s(1, E()) == p.max_retry_after_s == 300.0


def test_retry_budget():
    b = RetryBudget(min_retries=1, ratio=0.5)
    assert b.try_spend() and not b.try_spend()
    b.started()
    b.started()
    assert b.try_spend() and not b.try_spend()  # 1 + 0.5 * 2 = 2 retries


def test_classify():
    req = httpx.Request("POST", "http://x/v1/chat/completions")

    def status(code, msg="m"):
        return openai.APIStatusError(msg, response=httpx.Response(code, request=req), body=None)

    assert classify(TimeoutError()) == "transient"
    assert classify(httpx.ConnectError("refused")) == "transient"
    assert classify(status(429)) == "transient" and classify(status(503)) == "transient"
    assert classify(status(401)) == classify(status(403)) == "auth"
    assert classify(status(404)) == "not_found"
    assert classify(status(400, "maximum context length is 8192 tokens")) == "context_length"
    assert classify(status(400)) == classify(status(422)) == "bad_request"
    assert classify(status(500, "Invalid response object Traceback ...")) == "bad_response"
    assert classify(ProviderResponseError("x")) == "bad_response"
    assert classify(ValueError("a bug")) == "unexpected"


def test_lean_mode_and_callbacks_restore_litellm(server, make_client):
    litellm = litellm_module()
    assert lean_hooks() == {"response_cost_calculator": True, "dispatch_success_logging": True}
    from litellm.integrations.custom_logger import CustomLogger

    seen = []

    class Logger(CustomLogger):
        async def async_log_success_event(self, kwargs, response_obj, start_time, end_time):
            seen.append(kwargs.get("response_cost"))

    async def call(i):
        return await litellm.acompletion(model="openai/mock-constant", api_base=server.base_url,
                                         api_key="x", messages=[{"role": "user", "content": f"hi {i}"}],
                                         max_retries=0)

    lean = run(call(0))
    assert lean._hidden_params.get("response_cost") is None  # litellm's cost: switched off
    litellm.callbacks = [Logger()]
    try:
        async def with_callback():
            r = await call(1)
            for _ in range(100):  # litellm logs in a background task
                if seen:
                    break
                await asyncio.sleep(0.01)
            return r

        full = run(with_callback())
    finally:
        litellm.callbacks = []
    assert seen, "a registered litellm callback must run as without lean mode"
    assert "response_cost" in full._hidden_params
    c = make_client(make_registry(server.base_url))
    assert run(c.complete(M, make_prompt(), meta={})).usage.cost_usd > 0  # the harness's own cost


@pytest.mark.parametrize("n", [1, 3])
def test_concurrency_one_and_more_serve_everything(server, make_client, n):
    c = make_client(make_registry(server.base_url, concurrency=n), use_cache=False)

    async def go():
        return await asyncio.gather(*(c.complete(M, make_prompt(i), meta={}) for i in range(6)))

    assert len(run(go())) == 6 and server.stats.max_in_flight <= n


def test_group_fsync_covers_every_write_with_fewer_fsyncs(monkeypatch, tmp_path):
    """Group commit (harness/providers/limits.py): every append's wait ends only after an
    fsync that started after its write has finished, and writes made during an fsync share
    the next one."""
    import os
    import threading
    import time

    from harness.providers import limits

    lock = threading.Lock()
    fsyncs: list[tuple[float, float]] = []  # (start, end) of every fsync

    def slow_fsync(fd: int) -> None:
        t0 = time.monotonic()
        time.sleep(0.02)  # a slow disk: the next writes arrive while this one runs
        with lock:
            fsyncs.append((t0, time.monotonic()))

    monkeypatch.setattr(limits, "fsync_quietly", slow_fsync)
    fd = os.open(tmp_path / "f", os.O_WRONLY | os.O_CREAT)
    waits: list[tuple[float, float]] = []  # (write, end of the wait)

    async def one(i: int) -> None:
        await asyncio.sleep(0.003 * i)
        wrote = time.monotonic()
        await limits.group_fsync(fd)
        waits.append((wrote, time.monotonic()))

    async def go() -> None:
        await asyncio.gather(*(one(i) for i in range(40)))

    try:
        run(go())
    finally:
        os.close(fd)
    assert len(waits) == 40
    for wrote, ended in waits:  # durable when the wait ends
        assert any(wrote <= s and e <= ended for s, e in fsyncs), (wrote, ended, fsyncs)
    assert 3 <= len(fsyncs) < 20  # 40 writes over ~0.12 s of 20 ms fsyncs: shared, not one each


def test_warm_up_runs_one_mock_call_per_provider_without_network(monkeypatch):
    """lite.warm_up does litellm's first-call work before play: one mock completion per
    provider, no connection opened, and a provider whose mock call fails is skipped."""
    import socket

    from harness.providers.lite import warm_up

    litellm = litellm_module()
    calls = []
    real = litellm.completion

    def completion(**kw):
        calls.append(kw["model"])
        if kw["model"].startswith("broken/"):
            raise ValueError("no such provider")
        return real(**kw)

    def no_network(*a, **k):
        raise AssertionError("warm_up opened a connection")

    monkeypatch.setattr(litellm, "completion", completion)
    monkeypatch.setattr(socket.socket, "connect", no_network)
    warm_up(["openai/mock-a", "openai/mock-b", "broken/x", "anthropic/claude-x"])
    assert calls == ["openai/mock-a", "broken/x", "anthropic/claude-x"]
