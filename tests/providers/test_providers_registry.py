from __future__ import annotations

import re

import pytest

from harness.providers.errors import RegistryError
from harness.providers.registry import DEFAULT_REGISTRY_PATH, load_registry, select_models

PAPER_MODELS = ["deepseek-v4-flash", "gemini-3.1-flash-lite", "doubao-seed-2.0-lite",
                "llama-4-maverick", "gpt-5.4-mini"]


def test_default_registry_lists_paper_models_and_mocks():
    reg = load_registry()
    assert reg.names()[:5] == PAPER_MODELS
    assert {"mock-assertive", "mock-cautious"} <= set(reg.names())
    m = reg.get("mock-cautious")
    assert m.mock and m.api_key_env is None and m.api_base == "http://127.0.0.1:18765/v1"
    assert reg.get("gpt-5.4-mini").api_key_env == "OPENAI_API_KEY"
    assert reg.get("doubao-seed-2.0-lite").litellm_model.startswith("volcengine/")


def test_select_all_excludes_mocks_and_globs():
    reg = load_registry()
    assert [m.name for m in select_models(reg, "all")] == PAPER_MODELS
    assert [m.name for m in select_models(reg, "mock-*")] == ["mock-assertive", "mock-cautious"]
    got = [m.name for m in select_models(reg, "gpt-5.4-mini, deepseek-*,gpt-5.4-mini")]
    assert got == ["deepseek-v4-flash", "gpt-5.4-mini"]  # registry order, no duplicates


def test_select_unknown_lists_known():
    reg = load_registry()
    with pytest.raises(RegistryError) as e:
        select_models(reg, "gpt-4o")
    assert "gpt-4o" in str(e.value) and "deepseek-v4-flash" in str(e.value)


def test_env_override(tmp_path, monkeypatch):
    p = tmp_path / "m.yaml"
    p.write_text("models:\n  - {name: a, litellm_model: openai/a, api_key_env: null}\n")
    monkeypatch.setenv("HARNESS_MODELS", str(p))
    reg = load_registry()
    assert reg.names() == ["a"] and reg.get("a").concurrency == 32
    assert DEFAULT_REGISTRY_PATH.name == "models.yaml"


@pytest.mark.parametrize("body, needle", [
    ("models:\n  - {name: a, litellm_model: openai/a, concurrency: 0}\n", "models[0] (a).concurrency"),
    ("models:\n  - {name: a, litellm_model: noprovider}\n", "models[0] (a).litellm_model"),
    ("models:\n  - {name: a, litellm_model: openai/a, temprature: 1}\n", "temprature"),
    ("models:\n  - {name: a, litellm_model: openai/a, params: {api_key: x}}\n", "params"),
    ("models:\n  - {name: a, litellm_model: openai/a}\n  - {name: a, litellm_model: openai/b}\n", "duplicate"),
    ("models:\n  - {name: a, litellm_model: openai/a, prices: {input: -1, output: 1}}\n", "prices.input"),
])
def test_validation_errors_name_file_and_field(tmp_path, body, needle):
    p = tmp_path / "bad.yaml"
    p.write_text(body)
    with pytest.raises(RegistryError) as e:
        load_registry(p)
    msg = str(e.value)
    assert str(p) in msg and needle in msg


def test_yaml_syntax_error_names_line(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("models:\n  - name: a\n    litellm_model: [unclosed\n")
    with pytest.raises(RegistryError) as e:
        load_registry(p)
    assert re.match(re.escape(str(p)) + r":\d+: invalid YAML", str(e.value))


def test_missing_file(tmp_path):
    with pytest.raises(RegistryError, match="cannot read"):
        load_registry(tmp_path / "nope.yaml")
