"""Backends by name (issue 30; docs/providers.md "Backends"): a model's registry entry names
its backend, a backend is registered like a policy, and a minimal one plays end to end
through ``harness run`` and ``harness match``."""

from __future__ import annotations

import json
import re

import pytest
from typer.testing import CliRunner

from harness.providers.backends import (
    ModelBackends,
    UnknownBackend,
    backend_names,
    make_backend,
    register_backend,
)

#: The speed the minimal backend answers (m/s): within both roles' ranges.
SPEED = 1.2


@register_backend("fixed-speed")
class FixedSpeed:
    """A minimal backend: answers one valid target speed, whatever the prompt (docs/
    providers.md "Backends")."""

    def __init__(self) -> None:
        self.calls = 0

    async def generate(self, spec, messages, params):
        self.calls += 1
        assert messages and messages[-1]["content"]  # a rendered prompt arrived
        return {"response": f"{SPEED}", "reasoning": None, "finish_reason": "stop",
                "tool_call": False, "usage": {"prompt_tokens": 10, "completion_tokens": 1},
                "cost_usd": 0.0, "cost_known": True}


def _registry(path, backend: str | None = "fixed-speed"):
    line = f"    backend: {backend}\n" if backend else ""
    path.write_text(f"""models:
  - name: fixed
    litellm_model: openai/fixed
    api_key_env: null
    params: {{temperature: 0.0}}
    prices: {{input: 0.0, output: 0.0}}
    concurrency: 4
{line}""")
    return path


def _cli(*args):
    from harness.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def test_the_registry_knows_litellm_and_refuses_an_unknown_name():
    assert {"litellm", "fixed-speed"} <= set(backend_names())
    assert type(make_backend("litellm")).__name__ == "LiteLLMBackend"
    with pytest.raises(UnknownBackend, match="unknown backend 'fixed-sped'.*fixed-speed"):
        make_backend("fixed-sped")
    with pytest.raises(ValueError, match="registered already"):
        register_backend("fixed-speed", object)


def test_an_entry_names_its_backend_and_litellm_is_the_default(tmp_path):
    from harness.providers.registry import load_registry

    spec = load_registry(_registry(tmp_path / "a.yaml")).get("fixed")
    plain = load_registry(_registry(tmp_path / "b.yaml", None)).get("fixed")
    assert spec.backend == "fixed-speed" and plain.backend == "litellm"
    assert spec.identity()["backend"] == "fixed-speed"  # another backend, another condition
    assert "backend" not in plain.identity()  # litellm: the identities of before
    b = ModelBackends()
    assert isinstance(b.for_spec(spec), FixedSpeed)
    assert type(b.for_spec(plain)).__name__ == "LiteLLMBackend"
    assert isinstance(ModelBackends(override="fixed-speed").for_spec(plain), FixedSpeed)


def test_a_minimal_backend_plays_harness_run_end_to_end(tmp_path):
    reg = _registry(tmp_path / "models.yaml")
    out = tmp_path / "run"
    r = _cli("run", "--models", "fixed", "--strategies", "base", "--keyframes", "3",
             "--references", "none", "--workers", "1", "--registry", reg, "--cassettes",
             tmp_path / "cas", "--run-dir", out, "--no-cache", "--quiet")
    assert r.exit_code == 0, r.output
    decisions = [json.loads(x) for x in (out / "decisions.jsonl").read_text().splitlines()]
    mine = [d for d in decisions if d.get("agent") == "fixed/base"]
    assert mine and all(d["raw_answer"] == f"{SPEED}" for d in mine)
    assert all(d["target_speed"] == pytest.approx(SPEED) for d in mine)


def test_a_minimal_backend_plays_harness_match_end_to_end(tmp_path):
    from harness.data.io import load_dataset

    reg = _registry(tmp_path / "models.yaml")
    out = tmp_path / "m"
    r = _cli("match", "llm:fixed/base", "hold", "--games", "2", "--conditions", "paper",
             "--registry", reg, "--cassettes", tmp_path / "cas", "--out", out, "--no-cache")
    assert r.exit_code == 0, r.output
    assert re.search(r"fixed/base\s*│\s*\d+", r.output)  # the usage table counts its calls
    ds = load_dataset(out / "llm~fixed+base--hold")
    assert len(ds) == 2
    # the pedestrian tracked the backend's answer: it reaches 1.2 m/s exactly
    assert (ds.states()[:, 1] == SPEED).any()
