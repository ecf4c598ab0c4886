"""Ad-hoc models (issue 33 item 5): ``--models provider/model`` without a registry entry, its
key and endpoint from the provider's usual variables (litellm's conventions) or from
``--model-base-url``, ``-M key=value`` parameters, priced from litellm's map; against the fake
server on loopback, through the environment variable and through the flag."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness import exitcodes
from harness.providers.adhoc import base_url_vars, is_adhoc, key_var, parse_params
from harness.providers.errors import RegistryError
from harness.providers.pricemap import map_prices
from harness.providers.registry import adhoc_model, load_registry, select_models
from harness.testing.fake_server import FakeServer

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "openloop"))
from openloop_helpers import DEMO, NEEDS_DEMO  # noqa: E402

KEY = "sk-adhocTESTkey0123456789"


def _run(tmp_path: Path, *extra: str):
    from harness.cli import app

    args = ["run", "--models", "openai/mock-cautious", "--strategies", "base",
            "--references", "hold", "--data", DEMO / "data", "--keyframes-file",
            DEMO / "keyframes.csv", "--keyframes", "2", "--cassettes", tmp_path / "cas",
            "--run-dir", tmp_path / "run", "--no-cache", "--workers", "1", *extra]
    return CliRunner().invoke(app, [str(a) for a in args])


def test_the_providers_usual_variables():
    assert key_var("openai") == "OPENAI_API_KEY" and key_var("deepseek") == "DEEPSEEK_API_KEY"
    assert key_var("together_ai") == "TOGETHERAI_API_KEY" and key_var("ollama") is None
    assert base_url_vars("openai") == ("OPENAI_BASE_URL", "OPENAI_API_BASE")
    assert base_url_vars("deepseek") == ("DEEPSEEK_API_BASE", "DEEPSEEK_BASE_URL")
    assert is_adhoc("openai/gpt-4o-mini") and not is_adhoc("gpt-*") and not is_adhoc("mock-x")
    assert parse_params(["temperature=0", "max_tokens=64", "stop=END", "x=true"]) == {
        "temperature": 0, "max_tokens": 64, "stop": "END", "x": True}
    with pytest.raises(RegistryError, match="-M 'temperature'"):
        parse_params(["temperature"])


def test_an_adhoc_model_is_a_registry_model(monkeypatch):
    """Name, key variable, endpoint, parameters and price as a registry entry would have
    them; the identity is that of the same entry written in a registry file."""
    monkeypatch.setenv("OPENAI_BASE_URL", "http://127.0.0.1:9/v1")
    m = adhoc_model("openai/gpt-4o-mini", params={"temperature": 0.0})
    assert (m.name, m.api_key_env, m.api_base) == ("openai.gpt-4o-mini", "OPENAI_API_KEY",
                                                    "http://127.0.0.1:9/v1")
    assert m.prices is None and map_prices(m.litellm_model) is not None  # litellm's map
    from harness.providers.registry import registry_from_dict

    same = registry_from_dict({"models": [{
        "name": "openai.gpt-4o-mini", "litellm_model": "openai/gpt-4o-mini",
        "api_base": "http://127.0.0.1:9/v1", "api_key_env": "OPENAI_API_KEY",
        "params": {"temperature": 0.0}}]}).models[0]
    assert m.identity() == same.identity()
    flag = adhoc_model("openai/gpt-4o-mini", base_url="http://127.0.0.1:8/v1")
    assert flag.api_base == "http://127.0.0.1:8/v1"  # the flag wins over the variable
    with pytest.raises(RegistryError, match="-M"):
        adhoc_model("openai/gpt-4o-mini", params={"api_key": "x"})  # a reserved parameter
    reg = load_registry()
    (sel,) = select_models(reg, "openai/gpt-4o-mini")
    assert sel.name in reg.names()  # workers and reports find it in the run's registry
    with pytest.raises(RegistryError, match="litellm id"):
        select_models(reg, "no-such-model")


@NEEDS_DEMO
@pytest.mark.parametrize("via", ["env", "flag"])
def test_adhoc_model_plays_against_the_fake_server(tmp_path, monkeypatch, via):
    monkeypatch.setenv("OPENAI_API_KEY", KEY)
    with FakeServer(require_key=KEY) as srv:
        if via == "env":
            monkeypatch.setenv("OPENAI_BASE_URL", srv.base_url)
            res = _run(tmp_path, "-M", "temperature=0", "-M", "max_tokens=32")
        else:
            monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
            monkeypatch.delenv("OPENAI_API_BASE", raising=False)
            res = _run(tmp_path, "--model-base-url", srv.base_url, "-M", "temperature=0",
                       "-M", "max_tokens=32")
        bodies = list(srv.stats.bodies)
    assert res.exit_code == exitcodes.OK, res.output
    assert bodies and all(b["model"] == "mock-cautious" for b in bodies)
    assert all(b.get("temperature") == 0 and b.get("max_tokens") == 32 for b in bodies)
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    cond = manifest["conditions"]["openai.mock-cautious/base"]
    assert cond["kind"] == "llm" and cond["model"] == "openai.mock-cautious"
    spec = cond["spec"]  # the condition's identity: as a registry model's
    assert (spec["litellm_model"], spec["api_base"]) == ("openai/mock-cautious", srv.base_url)
    assert spec["params"] == {"temperature": 0, "max_tokens": 32}
    cassettes = [p.name for p in (tmp_path / "cas").iterdir()]
    assert any(n.startswith("openai.mock-cautious") for n in cassettes), cassettes
    assert KEY not in json.dumps(manifest)
    for p in (tmp_path / "cas").iterdir():
        assert KEY.encode() not in p.read_bytes()
    # the same command replays from its cassette, offline: the same identity
    again = _run(tmp_path, "--offline", *(["--model-base-url", srv.base_url]
                                          if via == "flag" else []),
                 "-M", "temperature=0", "-M", "max_tokens=32")
    assert again.exit_code == exitcodes.OK, again.output


def test_adhoc_model_without_its_key_is_skipped_with_the_variable_named(tmp_path, monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    res = _run(tmp_path, "--model-base-url", "http://127.0.0.1:9/v1", "--dry-run")
    assert res.exit_code == exitcodes.OK, res.output
    assert "OPENAI_API_KEY" in res.output
