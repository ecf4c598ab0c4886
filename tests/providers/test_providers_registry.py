from __future__ import annotations

import concurrent.futures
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


BOMB = """x-a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]
x-b: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]
x-c: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]
x-d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c]
x-e: &e [*d,*d,*d,*d,*d,*d,*d,*d,*d]
x-f: &f [*e,*e,*e,*e,*e,*e,*e,*e,*e]
x-g: &g [*f,*f,*f,*f,*f,*f,*f,*f,*f]
models: [{name: a, litellm_model: openai/a, params: {stop: *g}}]
"""


@pytest.mark.parametrize("body, needle", [
    (b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe binary", "not a UTF-8 text file"),
    (BOMB.encode(), "alias bomb"),
    (b"x: &a [*a]\nmodels: []\n", "recursive YAML alias"),
    (b"models: " + b"[" * 200 + b"]" * 200 + b"\n", "nested"),
    (b"models: " + b"[" * 3000 + b"]" * 3000 + b"\n", "nested"),
    (b"models:\n  - {name: a, litellm_model: openai/a, timeout_s: .inf}\n", ":2: models[0] (a).timeout_s"),
    (b"models:\n  - {name: a, litellm_model: openai/a, timeout_s: 1e9}\n", "timeout_s"),
    (b"models:\n  - {name: a, litellm_model: openai/a, api_base: 'not a url'}\n", "models[0] (a).api_base"),
    (b"models:\n  - {name: a, litellm_model: openai/a, api_base: 'ftp://h/v1'}\n", "http(s) URL"),
    (b"models:\n  - {name: a, litellm_model: openai/a, api_base: 'http://u:p@h/v1'}\n", "credentials"),
    (b"models:\n  - {name: a, litellm_model: openai/a, concurrency: -4}\n", "models[0] (a).concurrency"),
    (b"models:\n  - {name: a, litellm_model: openai/a, concurrency: 0}\n", "greater than or equal to 1"),
    (b"models:\n  - {name: a, litellm_model: openai/a, params: {temperature: .nan}}\n", "finite"),
    (b"models:\n  - {name: a, litellm_model: openai/a}\n  - {name: A, litellm_model: openai/b}\n",
     "ignoring case"),
    (b"", "empty model registry"),
    (b"models: [\x07]\n", "invalid YAML"),
])
def test_hostile_registries_refused_in_one_line(tmp_path, body, needle):
    p = tmp_path / "m.yaml"
    p.write_bytes(body)
    pool = concurrent.futures.ThreadPoolExecutor(1)
    try:  # a hang fails the test after 120 s instead of holding the suite
        with pytest.raises(RegistryError) as e:
            pool.submit(load_registry, p).result(timeout=120)
    finally:
        pool.shutdown(wait=False)
    msg = str(e.value)
    assert needle in msg and msg.startswith(str(p)) and "\n" not in msg, msg


def test_registry_path_that_is_a_directory(tmp_path):
    with pytest.raises(RegistryError, match="not a regular file"):
        load_registry(tmp_path)


def test_anchors_and_extension_keys_allowed(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("x-defaults: &d {params: {temperature: 0.5}, concurrency: 4}\n"
                 "models:\n  - <<: *d\n    name: Foo-1\n    litellm_model: openai/foo\n")
    m = load_registry(p).get("foo-1")
    assert (m.name, m.concurrency, m.params) == ("Foo-1", 4, {"temperature": 0.5})


def test_names_case_insensitive_with_suggestions():
    reg = load_registry()
    assert [m.name for m in select_models(reg, "GPT-5.4-MINI,Mock-*")] == [
        "gpt-5.4-mini", "mock-assertive", "mock-cautious"]
    assert reg.get("DeepSeek-V4-Flash").name == "deepseek-v4-flash"
    with pytest.raises(RegistryError) as e:
        select_models(reg, "gpt-5.4-mni")
    assert "did you mean 'gpt-5.4-mini'?" in str(e.value)
    with pytest.raises(RegistryError, match="did you mean 'mock-cautious'"):
        reg.get("mock-cautius")


def test_with_overrides_validates():
    reg = load_registry()
    assert {m.concurrency for m in reg.with_overrides(concurrency=3).models} == {3}
    with pytest.raises(RegistryError, match="concurrency"):
        reg.with_overrides(concurrency=-1)


def test_identity_holds_header_names_and_value_hashes_never_values(monkeypatch):
    """Issue 26: adding or changing a header changes the model's identity (hence every
    condition's), with the header's name and a hash of its value, never the value; a model
    without headers keeps the identity it always had."""
    import hashlib

    from harness.providers.registry import registry_from_dict

    base = {"name": "m", "litellm_model": "openai/m", "api_base": "http://127.0.0.1:1/v1",
            "params": {"temperature": 0.0}}
    plain = registry_from_dict({"models": [base]}).get("m").identity()
    assert plain == {"litellm_model": "openai/m", "api_base": "http://127.0.0.1:1/v1",
                     "params": {"temperature": 0.0}}
    token = "tok-" + "x" * 24
    monkeypatch.setenv("ORG_TOKEN", token)
    with_h = registry_from_dict({"models": [{**base, "headers": {
        "X-Org": {"env": "ORG_TOKEN", "prefix": "Bearer "}, "X-Team": "blue"}}]}).get("m")
    ident = with_h.identity()
    assert ident["headers"] == {
        "X-Org": hashlib.sha256(f"Bearer {token}".encode()).hexdigest()[:16],
        "X-Team": hashlib.sha256(b"blue").hexdigest()[:16]}
    assert token not in repr(ident) and "blue" not in repr(ident)
    monkeypatch.setenv("ORG_TOKEN", token + "2")
    assert with_h.identity() != ident  # another value: another identity
    monkeypatch.delenv("ORG_TOKEN")
    assert with_h.identity()["headers"]["X-Org"] is None


def test_condition_identities_use_the_model_identity(monkeypatch):
    from harness.openloop.identity import model_description
    from harness.providers.registry import registry_from_dict

    monkeypatch.setenv("ORG_TOKEN", "t" * 20)
    spec = registry_from_dict({"models": [{"name": "m", "litellm_model": "openai/m",
                                           "headers": {"X-Org": {"env": "ORG_TOKEN"}}}]}).get("m")
    assert model_description(spec) == spec.identity() and "headers" in spec.identity()
