"""Failures and unusual answers through the real litellm + httpx path (issue 13, "Failures").

Each failure is one clear error of the right family: fatal (stop the model) or per call
(record a failed decision); never cached, never in a cassette; retried only when transient.
"""

from __future__ import annotations

import asyncio
import time

import pytest
from provider_helpers import FAST_RETRY, cassette_file, make_prompt, make_registry

from harness.providers.cassette import read_cassette
from harness.providers.errors import (
    ContextLengthError,
    ModelNotFoundError,
    ProviderAuthError,
    ProviderCallError,
    ProviderConfigError,
    ProviderFatalError,
    ProviderResponseError,
)
from harness.providers.retry import RetryBudget, RetryPolicy
from harness.testing.fake_server import FakeServer, Fault, Reply

M = "mock-assertive"


def run(coro):
    return asyncio.run(coro)


def _nothing_stored(c, tmp_path):
    c.close()
    assert read_cassette(cassette_file(tmp_path)) == []
    assert c.cache is None or len(c.cache) == 0


@pytest.mark.parametrize("fault, words", [
    (Fault("empty_choices"), "no choices"),
    (Reply(None, parts=("2.", "5")), "list of content parts"),
    (Fault("body", body={"id": "x", "object": "chat.completion", "choices": None}), "not a list"),
    (Fault("body", body={"id": "x", "object": "chat.completion",
                         "choices": [{"index": 0, "finish_reason": "stop"}]}), "litellm cannot read"),
    (Fault("body", body=[1, 2]), "not a chat completion"),
], ids=["empty-choices", "list-content", "choices-null", "no-message", "not-an-object"])
@pytest.mark.filterwarnings("ignore:Pydantic serializer warnings:UserWarning")
def test_unusable_answers_fail_the_call_at_once(server, make_client, tmp_path, fault, words):
    server.enqueue(fault)
    c = make_client(make_registry(server.base_url))
    with pytest.raises(ProviderResponseError) as e:
        run(c.complete(M, make_prompt(), meta={}))
    assert server.stats.requests == 1  # not retried as if transient
    msg = str(e.value)
    assert words in msg and "mock-assertive" in msg and e.value.model == M
    assert "Traceback" not in msg and len(msg) < 400
    assert isinstance(e.value, ProviderCallError) and not isinstance(e.value, ProviderFatalError)
    _nothing_stored(c, tmp_path)


def test_failed_call_is_asked_again(server, make_client):
    server.enqueue(Fault("empty_choices"), Reply("2.0"))
    c = make_client(make_registry(server.base_url))
    with pytest.raises(ProviderResponseError):
        run(c.complete(M, make_prompt(), meta={}))
    out = run(c.complete(M, make_prompt(), meta={}))  # a resume asks again: nothing was cached
    assert out.source == "live" and out.text == "2.0" and server.stats.requests == 2


def test_context_length_is_a_per_call_error(server, make_client, tmp_path):
    server.enqueue(Fault("context_length"))
    c = make_client(make_registry(server.base_url))
    with pytest.raises(ContextLengthError) as e:
        run(c.complete(M, make_prompt(), meta={}))
    msg = str(e.value)
    assert server.stats.requests == 1 and "context window" in msg and "maximum context length" in msg
    assert "model id" not in msg and not isinstance(e.value, ProviderFatalError)
    _nothing_stored(c, tmp_path)


@pytest.mark.parametrize("fault, exc", [
    (Fault("status", status=401), ProviderAuthError),
    (Fault("status", status=403), ProviderAuthError),
    (Fault("status", status=402, message="insufficient credit"), ProviderAuthError),
    (Fault("status", status=404, message="The model `x` does not exist"), ModelNotFoundError),
], ids=["401", "403", "402", "404"])
def test_fatal_errors(server, make_client, tmp_path, fault, exc):
    server.enqueue(fault)
    c = make_client(make_registry(server.base_url))
    with pytest.raises(exc) as e:
        run(c.complete(M, make_prompt(), meta={}))
    assert isinstance(e.value, ProviderFatalError) and e.value.model == M
    assert server.stats.requests == 1
    _nothing_stored(c, tmp_path)


def test_configuration_refused_before_sending(server, make_client):
    c = make_client(make_registry(server.base_url, litellm_model="nosuchprovider/x"))
    with pytest.raises(ProviderConfigError) as e:
        run(c.complete(M, make_prompt(), meta={}))
    assert isinstance(e.value, ProviderFatalError) and "registry" in str(e.value)
    assert server.stats.requests == 0


def test_tool_call_finish_reason_and_reasoning_only_are_answers(server, make_client, tmp_path):
    reg = make_registry(server.base_url)
    server.enqueue(Reply(None, tool_calls=(("set_speed", '{"target_speed": 2.0}'),)),
                   Reply("The vehicle is at 26.8", finish_reason="length"),
                   Reply("", reasoning="Both arrive together; I slow to 1.0."))
    c = make_client(reg)
    tool, cut, thought = (run(c.complete(M, make_prompt(i), meta={})) for i in range(3))
    assert (tool.text, tool.tool_call, tool.finish_reason) == ("", True, "tool_calls")
    assert (cut.text, cut.tool_call, cut.finish_reason) == ("The vehicle is at 26.8", False, "length")
    assert (thought.text, thought.reasoning, thought.finish_reason) == (
        "", "Both arrive together; I slow to 1.0.", "stop")
    c.close()
    recs = read_cassette(cassette_file(tmp_path))
    assert recs[0]["tool_calls"] == [{"name": "set_speed", "arguments": '{"target_speed": 2.0}'}]
    replay = make_client(reg, offline=True)
    again = [run(replay.complete(M, make_prompt(i), meta={})) for i in range(3)]
    assert [(o.source, o.text, o.finish_reason, o.tool_call) for o in again] == [
        ("cassette", o.text, o.finish_reason, o.tool_call) for o in (tool, cut, thought)]
    cached = make_client(reg, cassette_dir=tmp_path / "other")  # same cache, new cassette dir
    hit = run(cached.complete(M, make_prompt(1), meta={}))
    assert (hit.source, hit.finish_reason) == ("cache", "length")
    assert server.stats.requests == 3


def test_timeout_bounds_the_whole_attempt(make_client):
    # a server trickling one byte every 50 ms needs ~15 s for its ~300-byte answer
    with FakeServer() as srv:
        srv.enqueue(Fault("trickle", delay_s=0.05), Reply("1.5"))
        c = make_client(make_registry(srv.base_url, timeout_s=0.4))
        out = run(c.complete(M, make_prompt(), meta={}))
        assert out.text == "1.5" and out.usage.retries == 1
        # the client hung up on the trickle (~15 s to send whole) after its 0.4 s attempt: the
        # server's next byte found the connection gone (a hang is bounded by the deadline)
        deadline = time.monotonic() + 30
        while srv.stats.trickles_cut < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert srv.stats.trickles_cut == 1 and srv.stats.requests == 2
        srv.enqueue(*[Fault("trickle", delay_s=0.05)] * 2)
        c2 = make_client(make_registry(srv.base_url, timeout_s=0.3),
                         retry=RetryPolicy(max_attempts=2, initial_s=0.001, max_s=0.01, jitter_s=0.0))
        with pytest.raises(ProviderCallError) as e:
            run(c2.complete(M, make_prompt(1), meta={}))
        assert "timeout_s = 0.3 s" in str(e.value) and e.value.attempts == 2


def test_rate_limit_burst_never_ends_a_call(make_client):
    with FakeServer() as srv:
        srv.enqueue(*[Fault("rate_limit", retry_after=0.01)] * 8, Reply("2.2"))
        c = make_client(make_registry(srv.base_url),
                        retry=RetryPolicy(max_attempts=10, initial_s=0.001, max_s=0.01, jitter_s=0.0))
        out = run(c.complete(M, make_prompt(), meta={}))
        assert out.text == "2.2" and out.usage.retries == 8 and srv.stats.requests == 9


def test_thirty_percent_429s_lose_no_call(make_client):
    import random

    rng = random.Random(3)
    with FakeServer() as srv:
        script = []
        for _ in range(40):
            while rng.random() < 0.3:
                script.append(Fault("rate_limit", retry_after=0.001))
            script.append(Reply("1.0"))
        srv.enqueue(*script)
        c = make_client(make_registry(srv.base_url, concurrency=1), use_cache=False,
                        retry=RetryPolicy(max_attempts=10, initial_s=0.001, max_s=0.005, jitter_s=0.0))

        async def go():
            return [await c.complete(M, make_prompt(i), meta={}) for i in range(40)]

        outs = run(go())
        assert [o.text for o in outs] == ["1.0"] * 40
        assert sum(o.usage.retries for o in outs) == len(script) - 40 > 5


def test_retry_after_cools_the_whole_model_down(make_client):
    with FakeServer() as srv:
        srv.enqueue(Fault("rate_limit", retry_after=0.4), Reply("1.0"), Reply("1.1"))
        c = make_client(make_registry(srv.base_url), use_cache=False)

        async def go():
            first = asyncio.ensure_future(c.complete(M, make_prompt(0), meta={}))
            await asyncio.sleep(0.15)  # the 429 is in; this call must wait for the cool-down
            second = await c.complete(M, make_prompt(1), meta={})
            return await first, second

        run(go())
        t = srv.stats.arrivals
        assert len(t) == 3 and min(t[1], t[2]) - t[0] >= 0.38


def test_per_call_wait_cap(server, make_client):
    server.enqueue(*[Fault("server_error")] * 3)
    c = make_client(make_registry(server.base_url),
                    retry=RetryPolicy(max_attempts=10, initial_s=0.2, max_s=1.0, jitter_s=0.0,
                                      max_wait_s=0.25))
    with pytest.raises(ProviderCallError) as e:
        run(c.complete(M, make_prompt(), meta={}))
    assert "per-call cap" in str(e.value) and server.stats.requests == 2


def test_run_retry_budget(server, make_client):
    server.enqueue(*[Fault("server_error")] * 10)
    c = make_client(make_registry(server.base_url), retry_budget=RetryBudget(min_retries=2, ratio=0.0),
                    retry=RetryPolicy(max_attempts=10, initial_s=0.001, max_s=0.002, jitter_s=0.0))
    with pytest.raises(ProviderCallError) as e:  # 3 attempts: 2 retries, then the budget is spent
        run(c.complete(M, make_prompt(0), meta={}))
    assert "retry budget" in str(e.value) and server.stats.requests == 3
    with pytest.raises(ProviderCallError):  # the next failing call is not retried at all
        run(c.complete(M, make_prompt(1), meta={}))
    assert server.stats.requests == 4
    assert (c.retry_budget.calls, c.retry_budget.retries) == (2, 2)
    assert FAST_RETRY.max_attempts == 4
