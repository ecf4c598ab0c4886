"""Issue 31: a chat endpoint that hangs while GET /models answers is refused fast: a deadline
per call over all its attempts, and a model whose first attempts all time out is refused in
one line (no wall-clock assertion here: benchmarks/bench_money.py times it)."""

from __future__ import annotations

import asyncio

import pytest

from harness.prompts.templates import RenderedPrompt
from harness.providers.client import ProviderClient
from harness.providers.errors import EndpointStalledError
from harness.providers.registry import registry_from_dict
from harness.providers.retry import RetryPolicy
from harness.testing.fake_server import FakeServer


def _registry(url: str, timeout_s: float, concurrency: int):
    return registry_from_dict({"models": [{
        "name": "hung", "litellm_model": "openai/mock-assertive", "api_base": url,
        "api_key_env": None, "params": {"max_tokens": 8}, "timeout_s": timeout_s,
        "concurrency": concurrency}]}, source="test")


def _prompt(i: int) -> RenderedPrompt:
    return RenderedPrompt(template_id="t", template_version=1, template_hash="h",
                          messages=[{"role": "user", "content": f"speed? {i}"}])


@pytest.mark.parametrize("concurrency", [1, 4])
def test_a_hanging_chat_endpoint_is_refused_after_its_first_timeouts(tmp_path, concurrency):
    policy = RetryPolicy(initial_s=0.05, max_s=0.1, jitter_s=0.0)
    with FakeServer(hang_chat=True) as srv:
        client = ProviderClient(_registry(srv.base_url, 0.5, concurrency),
                                cassette_dir=tmp_path / "cas", use_cache=False, retry=policy)
        failed = []
        client.on_attempt_failure = lambda model, meta, exc, attempt: failed.append(exc)

        async def main():
            return await asyncio.gather(*(client.complete("hung", _prompt(i))
                                          for i in range(8)), return_exceptions=True)

        out = asyncio.run(main())
        client.close()
        attempts = srv.stats.requests
    from harness.providers.errors import ProviderError

    assert all(isinstance(e, ProviderError) for e in out), out
    stalled = [e for e in out if isinstance(e, EndpointStalledError)]
    # the calls whose attempts timed out first may end at their own deadline; the rest are
    # refused without an attempt
    assert len(stalled) >= 8 - policy.stall_attempts
    msg = str(stalled[0])
    assert "\n" not in msg and "stalled" in msg and "timeout_s = 0.5 s" in msg
    # the first stall_attempts timed out (those in flight with them too), none after:
    # not 8 calls x 10 attempts
    assert policy.stall_attempts <= len(failed) <= policy.stall_attempts + concurrency
    assert attempts <= len(failed)
    assert len({str(e) for e in stalled}) == 1  # one line for the model


def test_a_call_deadline_over_its_attempts(tmp_path):
    """Without the stall rule (a model that answered once), a call whose attempts time out
    ends at the deadline: deadline_timeouts attempts, not max_attempts."""
    from harness.providers.errors import ProviderCallError
    from harness.testing.fake_server import Fault, Reply

    policy = RetryPolicy(initial_s=0.01, max_s=0.02, jitter_s=0.0, stall_attempts=1000)
    with FakeServer() as srv:
        srv.enqueue(Reply("1.0"), *[Fault("timeout", delay_s=5.0)] * 10)
        client = ProviderClient(_registry(srv.base_url, 0.3, 1), cassette_dir=tmp_path / "c",
                                use_cache=False, retry=policy)

        async def main():
            await client.complete("hung", _prompt(0))
            with pytest.raises(ProviderCallError) as err:
                await client.complete("hung", _prompt(1))
            return err.value

        exc = asyncio.run(main())
        client.close()
        requests = srv.stats.requests
    assert "per-call deadline" in str(exc) and exc.attempts == 3 == requests - 1


def test_a_run_against_a_hanging_chat_endpoint_refuses_the_model_in_one_line(tmp_path,
                                                                            monkeypatch):
    """harness run: GET /models answers (the preflight passes), chat never does: the
    condition stops with the stalled line after the first timeouts, not after every
    decision's ten attempts."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "openloop"))
    from openloop_helpers import DEMO

    import harness
    from harness import exitcodes

    if not (DEMO / "keyframes.csv").exists():
        pytest.skip("no demo data")
    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "cache"))
    with FakeServer(hang_chat=True) as srv:
        reg = tmp_path / "models.yaml"
        reg.write_text(f"""models:
  - name: hung
    litellm_model: openai/mock-assertive
    api_base: {srv.base_url}
    api_key_env: null
    params: {{max_tokens: 8}}
    prices: {{input: 1.0, output: 1.0}}
    concurrency: 4
    timeout_s: 0.5
""")
        out = harness.run(models="hung", strategies="base", references="none",
                          data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv",
                          keyframes=24, registry=reg, cassettes=tmp_path / "cas",
                          run_dir=tmp_path / "run", use_cache=False, workers=1, quiet=True)
        requests = srv.stats.requests
    assert out.exit_code == exitcodes.FAILED
    (why,) = out.stats.failed.values()
    assert "stalled" in why and "\n" not in why
    assert out.stats.failures.get("timeout", 0) <= RetryPolicy().stall_attempts + 4
    assert requests <= RetryPolicy().stall_attempts + 4  # not 96 calls x 10 attempts
