"""A model served by several deployments through litellm's Router: load balancing, a failing
deployment's requests finishing on the other, the registry's validation and secrets."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import pytest
from provider_helpers import make_prompt

from harness.providers.cassette import read_cassette
from harness.providers.errors import MissingAPIKeyError, RegistryError
from harness.providers.registry import registry_from_dict
from harness.testing.fake_server import FakeServer, Fault

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "cassettes" / "demo"


def _entry(*bases, **kw):
    entry = {"name": "mock-assertive", "litellm_model": "openai/mock-assertive",
             "api_key_env": None, "params": {"temperature": 0.0, "max_tokens": 16},
             "prices": {"input": 1.0, "output": 2.0}, "concurrency": 8, "timeout_s": 5.0,
             "mock": True, "deployments": [{"api_base": b} for b in bases]}
    entry.update(kw)
    return entry


def _broken(srv: FakeServer, n: int = 500) -> FakeServer:
    srv.enqueue(*[Fault("server_error", status=503)] * n)
    return srv


def test_requests_spread_over_deployments_and_fail_over(make_client):
    with FakeServer() as a, FakeServer() as b:
        reg = registry_from_dict({"models": [_entry(a.base_url, b.base_url)]})
        client = make_client(reg)

        async def calls(n, first):
            return await asyncio.gather(*(client.complete("mock-assertive", make_prompt(i))
                                          for i in range(first, first + n)))

        out = asyncio.run(calls(40, 0))
        assert all(c.text for c in out)
        assert a.stats.requests > 5 and b.stats.requests > 5  # load balanced
        _broken(b)  # b fails from now on: its requests go to a
        before_a = a.stats.requests
        out = asyncio.run(calls(20, 1000))
        assert all(c.text and c.source == "live" for c in out)
        assert a.stats.requests - before_a == 20
    recs = read_cassette(client.cassette_dir / "mock-assertive.jsonl.gz")
    assert {r["deployment"] for r in recs} <= {a.base_url, b.base_url}
    # request keys name the model, not the deployment: a replay hits whichever served
    assert {r["api_base"] for r in recs} == {None}


def test_a_run_finishes_on_the_working_deployment(tmp_path):
    from harness.api import run

    if not (DEMO / "keyframes.csv").exists():
        pytest.skip("no demo data")
    with FakeServer() as good, FakeServer() as bad:
        _broken(bad, 10_000)
        reg = tmp_path / "models.yaml"
        import yaml

        reg.write_text(yaml.safe_dump({"models": [_entry(bad.base_url, good.base_url)]}))
        out = run(models="mock-assertive", strategies="base", references="none",
                  data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv", keyframes=12,
                  registry=reg, cassettes=tmp_path / "cas", run_dir=tmp_path / "run",
                  use_cache=False, quiet=True, workers=2)
        served, failed = good.stats.requests, bad.stats.requests
    assert out.exit_code == 0, out.messages
    summary = json.loads((out.run_dir / "summary.json").read_text())
    assert summary["failed_decisions"] == 0 and summary["live_calls"] == served > 0
    assert failed >= 1  # it was tried, then left out
    preflight = {r.model: r for r in out.preflight}["mock-assertive"]
    assert preflight.mode == "live" and "2 of 2 deployments" in preflight.credentials


def test_registry_checks_deployments_and_keeps_their_secrets(monkeypatch):
    with pytest.raises(RegistryError, match=r"deployments.*api_base"):
        registry_from_dict({"models": [_entry("ftp://x")]})
    with pytest.raises(RegistryError, match="routing"):
        registry_from_dict({"models": [_entry("http://a/v1", routing="fastest")]})
    monkeypatch.setenv("MIRROR_API_KEY", "sk-mirror-0123456789abcdef")
    reg = registry_from_dict({"models": [_entry(
        "http://a/v1", "http://b/v1",
        deployments=[{"api_base": "http://a/v1"},
                     {"api_base": "https://b.example/v1", "api_key_env": "MIRROR_API_KEY",
                      "headers": {"X-Org": "org-secret-literal"}, "order": 2}])]})
    spec = reg.get("mock-assertive")
    assert spec.env_names() == ["MIRROR_API_KEY"]
    text = json.dumps(spec.describe())
    assert "MIRROR_API_KEY" in text and "sk-mirror" not in text and "org-secret" not in text
    served = spec.served()
    assert served[0].litellm_model == served[1].litellm_model == "openai/mock-assertive"
    assert served[1].order == 2
    from harness.providers.routing import deployment_list
    from harness.providers.secrets import scrub

    listed, skipped = deployment_list(spec)
    assert len(listed) == 2 and not skipped
    assert "sk-mirror-0123456789abcdef" not in scrub("key sk-mirror-0123456789abcdef")
    monkeypatch.delenv("MIRROR_API_KEY")
    listed, skipped = deployment_list(spec)  # the keyless one still serves
    assert len(listed) == 1 and "MIRROR_API_KEY" in skipped[0]
    only_keyed = registry_from_dict({"models": [_entry(
        deployments=[{"api_base": "https://b.example/v1", "api_key_env": "MIRROR_API_KEY"}])]})
    with pytest.raises(MissingAPIKeyError, match="MIRROR_API_KEY"):
        deployment_list(only_keyed.get("mock-assertive"))
