"""The client through the real litellm + httpx paths against the loopback fake server."""

from __future__ import annotations

import asyncio

import pytest
from provider_helpers import make_prompt, make_registry

from harness.providers.cassette import read_cassette
from harness.providers.errors import (
    MissingAPIKeyError,
    ModelNotFoundError,
    ProviderAuthError,
    ProviderBadRequestError,
    ProviderCallError,
)
from harness.providers.retry import retry_after_s
from harness.testing.fake_server import FakeServer, Fault, Reply

M = "mock-assertive"


def run(coro):
    return asyncio.run(coro)


def test_success_usage_cost_and_reasoning(server, make_client):
    server.enqueue(Reply("1.8", reasoning="Opponent is far; go.", prompt_tokens=1000, completion_tokens=500))
    c = make_client(make_registry(server.base_url))
    out = run(c.complete(M, make_prompt(), meta={"strategy": "base"}))
    assert out.text == "1.8" and out.reasoning == "Opponent is far; go." and out.source == "live"
    assert out.usage.prompt_tokens == 1000 and out.usage.completion_tokens == 500
    assert out.usage.cost_usd == pytest.approx((1000 * 1.0 + 500 * 2.0) / 1e6)  # registry prices
    assert out.usage.latency_s > 0 and out.usage.retries == 0
    assert out.finish_reason == "stop" and out.tool_call is False
    sent = server.stats.bodies[0]
    assert sent["model"] == "mock-assertive" and sent["max_tokens"] == 16


def test_cache_hit_sends_no_second_request(server, make_client, tmp_path):
    reg = make_registry(server.base_url)
    c1 = make_client(reg, cassette_dir=tmp_path / "c1")
    first = run(c1.complete(M, make_prompt(), meta={}))
    c2 = make_client(reg, cassette_dir=tmp_path / "c2")  # same cache dir, empty cassette
    second = run(c2.complete(M, make_prompt(), meta={}))
    assert server.stats.requests == 1
    assert second.source == "cache" and second.text == first.text
    assert second.request_key == first.request_key
    # a cache hit in a recording mode is written to the new cassette too
    assert len(read_cassette(tmp_path / "c2" / "mock-assertive.jsonl.gz")) == 1


def test_key_depends_on_template_hash_and_params(server, make_client):
    reg = make_registry(server.base_url)
    c = make_client(reg)
    a = run(c.complete(M, make_prompt(), meta={}))
    b = run(c.complete(M, make_prompt(template_hash="g" * 64), meta={}))
    reg2 = make_registry(server.base_url, params={"temperature": 0.5, "max_tokens": 16})
    d = run(make_client(reg2).complete(M, make_prompt(), meta={}))
    assert len({a.request_key, b.request_key, d.request_key}) == 3
    assert server.stats.requests == 3


def test_errors_never_cached(server, make_client):
    reg = make_registry(server.base_url)
    server.enqueue(*[Fault("server_error")] * 4)  # exhausts the 4 attempts
    c = make_client(reg)
    with pytest.raises(ProviderCallError, match="mock-assertive"):
        run(c.complete(M, make_prompt(), meta={}))
    assert server.stats.requests == 4
    out = run(c.complete(M, make_prompt(), meta={}))
    assert out.source == "live" and server.stats.requests == 5
    assert c.retry_budget.retries == 3 and c.retry_budget.calls == 2


def test_429_retry_after_honoured(server, make_client):
    server.enqueue(Fault("rate_limit", retry_after=0.3))
    c = make_client(make_registry(server.base_url))
    out = run(c.complete(M, make_prompt(), meta={}))
    assert out.source == "live" and out.usage.retries == 1
    t = server.stats.arrivals
    assert len(t) == 2 and t[1] - t[0] >= 0.3  # waited the server's Retry-After, not the 1 ms backoff


@pytest.mark.parametrize("fault", [
    Fault("server_error"),
    Fault("server_error", status=503),
    Fault("timeout", delay_s=1.0),
    Fault("drop"),
    Fault("malformed"),
], ids=["500", "503", "timeout", "drop", "malformed"])
def test_transient_faults_retried(server, make_client, fault):
    server.enqueue(fault)
    c = make_client(make_registry(server.base_url, timeout_s=0.3))
    out = run(c.complete(M, make_prompt(), meta={}))
    assert out.source == "live" and out.usage.retries == 1
    assert server.stats.requests == 2


@pytest.mark.parametrize("status, exc, words", [
    (401, ProviderAuthError, "authentication"),
    (403, ProviderAuthError, "authentication"),
    (400, ProviderBadRequestError, "rejected"),
    (404, ModelNotFoundError, "not found"),
])
def test_auth_and_bad_request_not_retried(server, make_client, monkeypatch, status, exc, words):
    monkeypatch.setenv("HARNESS_TEST_KEY", "sk-test-123456")
    server.enqueue(Fault("status", status=status))
    c = make_client(make_registry(server.base_url, api_key_env="HARNESS_TEST_KEY"))
    with pytest.raises(exc) as e:
        run(c.complete(M, make_prompt(), meta={}))
    msg = str(e.value)
    assert server.stats.requests == 1
    assert "mock-assertive" in msg and words in msg and e.value.model == M
    assert ("HARNESS_TEST_KEY" in msg) == (exc is ProviderAuthError)  # auth: names the variable
    assert "sk-test-123456" not in msg


def test_missing_key_raises_before_any_call(server, make_client, monkeypatch):
    monkeypatch.delenv("HARNESS_ABSENT_KEY", raising=False)
    c = make_client(make_registry(server.base_url, api_key_env="HARNESS_ABSENT_KEY"))
    with pytest.raises(MissingAPIKeyError) as e:
        run(c.complete(M, make_prompt(), meta={}))
    assert "mock-assertive" in str(e.value) and "HARNESS_ABSENT_KEY" in str(e.value)
    assert server.stats.requests == 0
    with pytest.raises(MissingAPIKeyError):
        c.check_credentials([M])


def test_key_sent_as_bearer(make_client, monkeypatch):
    monkeypatch.setenv("HARNESS_TEST_KEY", "sk-good")
    with FakeServer(require_key="sk-good") as srv:
        c = make_client(make_registry(srv.base_url, api_key_env="HARNESS_TEST_KEY"))
        assert run(c.complete(M, make_prompt(), meta={})).source == "live"


def test_concurrency_limit_respected(make_client):
    with FakeServer(latency_s=0.05) as srv:
        c = make_client(make_registry(srv.base_url, concurrency=3), use_cache=False)

        async def go():
            return await asyncio.gather(*(c.complete(M, make_prompt(i), meta={}) for i in range(12)))

        outs = run(go())
        assert len(outs) == 12 and srv.stats.requests == 12
        assert srv.stats.max_in_flight == 3


def test_retry_after_parsing():
    class E(Exception):
        def __init__(self, h):
            self.response = type("R", (), {"headers": h})()

    assert retry_after_s(E({"retry-after": "2"})) == 2.0
    assert retry_after_s(E({"retry-after-ms": "250"})) == 0.25
    assert retry_after_s(E({})) is None
    assert retry_after_s(ValueError()) is None


def test_identical_concurrent_requests_share_one_call(make_client):
    with FakeServer(latency_s=0.05) as srv:
        c = make_client(make_registry(srv.base_url), use_cache=False)

        async def go():
            return await asyncio.gather(*(c.complete(M, make_prompt(7), meta={}) for _ in range(5)))

        outs = run(go())
        assert srv.stats.requests == 1 and len({o.text for o in outs}) == 1
        assert sorted(o.source for o in outs) == ["cache"] * 4 + ["live"]


def test_identical_concurrent_failure_propagates(make_client):
    with FakeServer(latency_s=0.05) as srv:
        srv.enqueue(Fault("status", status=400))
        c = make_client(make_registry(srv.base_url), use_cache=False)

        async def go():
            return await asyncio.gather(*(c.complete(M, make_prompt(7), meta={}) for _ in range(3)),
                                        return_exceptions=True)

        outs = run(go())
        assert all(isinstance(o, ProviderBadRequestError) for o in outs) and srv.stats.requests == 1


def test_an_unknown_price_is_none_live_and_replayed(server, make_client, tmp_path):
    """No registry prices and not in litellm's price map: the cost is unknown (None), not 0,
    both live and from the cassette (docs/decisions.md "Unknown prices")."""
    reg = make_registry(server.base_url, prices=None, litellm_model="openai/mock-unpriced-x")
    live = run(make_client(reg, cache_dir=tmp_path / "c1").complete(M, make_prompt(), meta={}))
    assert live.source == "live" and live.usage.cost_usd is None
    again = run(make_client(reg, cache_dir=tmp_path / "c2", offline=True).complete(
        M, make_prompt(), meta={}))
    assert again.source == "cassette" and again.usage.cost_usd is None
