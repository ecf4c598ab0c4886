"""Secrets never reach an error, a log line, a cassette, the cache or `models list` (issue 13)."""

from __future__ import annotations

import asyncio
import gzip
import json
import logging
import os

import pytest
from provider_helpers import make_prompt, make_registry

from harness.providers.errors import MissingAPIKeyError, ProviderAuthError, RegistryError
from harness.providers.registry import registry_from_dict
from harness.providers.secrets import MIN_PARTIAL, Scrubber
from harness.testing.fake_server import FakeServer, Fault, Reply

M = "mock-assertive"
KEY = "sk-PLANTED-4f2a9c1e7b3d0a5e"


def run(coro):
    return asyncio.run(coro)


def _parts(secret: str, n: int = MIN_PARTIAL):
    return {secret[i:i + n] for i in range(len(secret) - n + 1)}


def _files_text(root) -> str:
    out = []
    for d, _, fs in os.walk(root):
        for f in fs:
            data = open(os.path.join(d, f), "rb").read()
            if f.endswith(".gz"):
                data = gzip.decompress(data)
            out.append(data.decode("utf-8", "replace"))
    return "\n".join(out)


def test_scrubber_masks_every_part_of_at_least_six_characters():
    s = Scrubber([KEY])
    for part in _parts(KEY) | {KEY, KEY[3:17]}:
        out = s.scrub(f"the server said <{part}> here")
        assert part not in out and out.startswith("the server said <") and out.endswith("> here")
    assert s.scrub(f"x {KEY[:5]} y") == f"x {KEY[:5]} y"  # 5 characters are not a secret part
    assert s.scrub("nothing secret here, 1.5 m/s") == "nothing secret here, 1.5 m/s"


@pytest.mark.parametrize("text, secret", [
    ("Authorization: Bearer abcdef123456xyz", "abcdef123456xyz"),
    ("key sk-proj-ABCDEFGHIJKLMNOP1234 leaked", "sk-proj-ABCDEFGHIJKLMNOP1234"),
    ("https://x.googleapis.com/v1?key=AIzaSyD3f8H2kL9mN4pQ7rS1tU6vW0", "AIzaSyD3f8H2kL9mN4pQ7rS1tU6vW0"),
    ("api_key=zz9Xq81kLmN0 and more", "zz9Xq81kLmN0"),
    ('{"api_key": "qwertyuiop123"}', "qwertyuiop123"),
])
def test_known_key_shapes_masked_without_registration(text, secret):
    out = Scrubber().scrub(text)
    assert secret not in out and "***" in out


def test_scrub_obj_and_memo():
    s = Scrubber([KEY])
    long = "x" * 600 + KEY
    obj = {"a": [long, {"b": KEY[2:10]}], "n": 1.5, "k": (KEY,)}
    out = s.scrub_obj(obj)
    assert KEY not in json.dumps(out) and out["n"] == 1.5 and out["k"] == ["***"]
    assert s.scrub(long) == s.scrub(long) == "x" * 600 + "***"


def test_401_echoing_part_of_the_key_is_masked_everywhere(make_client, tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("HARNESS_PLANTED_KEY", KEY)
    caplog.set_level(logging.DEBUG)
    with FakeServer() as srv:
        reg = make_registry(srv.base_url, api_key_env="HARNESS_PLANTED_KEY")
        c = make_client(reg, record_mode="all")
        srv.enqueue(Reply(f"my key is {KEY[:12]}..."), Fault("echo_key", echo_chars=10))
        out = run(c.complete(M, make_prompt(0), meta={"note": KEY}))
        with pytest.raises(ProviderAuthError) as e:
            run(c.complete(M, make_prompt(1), meta={}))
        logging.getLogger("harness.test").warning("the key was %s", KEY)
        c.close()
        assert srv.stats.auth_headers[0] == f"Bearer {KEY}"  # the key was really sent
    msg = str(e.value)
    assert "Incorrect API key provided" in msg and KEY[-4:] in msg  # the provider's message, masked
    assert out.text == "my key is ***..."  # what the caller records is masked too
    written = _files_text(tmp_path)
    assert "my key is" in written
    for where in (msg, caplog.text, written, out.text):
        assert not any(p in where for p in _parts(KEY)), where[:300]


def test_headers_from_the_environment(make_client, tmp_path, monkeypatch):
    token = "tok-9f8e7d6c5b4a3210"
    monkeypatch.setenv("HARNESS_HDR_TOKEN", token)
    with FakeServer(require_key=token) as srv:
        reg = make_registry(srv.base_url, headers={
            "Authorization": {"env": "HARNESS_HDR_TOKEN", "prefix": "Bearer "},
            "X-Org": "org-literal-7731"})
        c = make_client(reg)
        assert run(c.complete(M, make_prompt(), meta={})).source == "live"
        c.close()
        assert srv.stats.auth_headers == [f"Bearer {token}"]
    spec = reg.get(M)
    desc = json.dumps(spec.describe())
    assert token not in desc and "org-literal-7731" not in desc and "HARNESS_HDR_TOKEN" in desc
    written = _files_text(tmp_path)
    assert written and token not in written and "org-literal-7731" not in written
    monkeypatch.delenv("HARNESS_HDR_TOKEN")
    with pytest.raises(MissingAPIKeyError) as e:
        run(make_client(reg, use_cache=False, cassette_dir=tmp_path / "x").complete(
            M, make_prompt(5), meta={}))
    assert "HARNESS_HDR_TOKEN" in str(e.value) and "header Authorization" in str(e.value)


def test_extra_headers_in_params_refused():
    with pytest.raises(RegistryError) as e:
        registry_from_dict({"models": [{"name": "a", "litellm_model": "openai/a",
                                        "params": {"extra_headers": {"Authorization": "Bearer x"}}}]})
    assert "extra_headers -> headers" in str(e.value)


def test_describe_is_json_and_redacted(monkeypatch):
    monkeypatch.setenv("HARNESS_DESC_KEY", KEY)
    reg = registry_from_dict({"models": [{
        "name": "a", "litellm_model": "openai/a", "api_base": "http://127.0.0.1:9/v1?key=AIzaSyD3f8H2kL9mN4pQ7rS1tU6v",
        "api_key_env": "HARNESS_DESC_KEY", "params": {"temperature": 0.5, "note": KEY},
        "headers": {"X-A": "literal-secret-1"}, "prices": {"input": 1, "output": 2}}]})
    d = reg.get("a").describe()
    text = json.dumps(d)
    assert json.loads(text) == d
    assert KEY not in text and "AIzaSyD3f8H2kL9mN4pQ7rS1tU6v" not in text and "literal-secret-1" not in text
    assert d["api_key_env"] == "HARNESS_DESC_KEY" and d["params"]["temperature"] == 0.5
    assert d["prices"] == {"input": 1.0, "output": 2.0} and d["headers"] == {"X-A": "***"}
