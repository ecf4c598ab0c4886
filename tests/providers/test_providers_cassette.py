"""Cassette record / replay in every mode, crash tolerance, coverage, secrets."""

from __future__ import annotations

import asyncio
import gzip
import json
import logging
import os

import pytest
from provider_helpers import cassette_file, make_prompt, make_registry

from harness.providers.cassette import Cassette, cassette_coverage, read_cassette
from harness.providers.client import ProviderClient
from harness.providers.errors import CassetteMiss, ProviderAuthError
from harness.testing.fake_server import FakeServer, Fault, Reply

M = "mock-assertive"
META = {"strategy": "hsn", "keyframe_id": "g0042-f117", "decision_index": 2}


def run(coro):
    return asyncio.run(coro)


def test_record_then_replay_offline(server, make_client, tmp_path):
    reg = make_registry(server.base_url)
    server.enqueue(Reply("2.5", reasoning="push"))
    rec = make_client(reg, record_mode="new_episodes")
    live = run(rec.complete(M, make_prompt(), meta=META))
    rec.close()
    path = cassette_file(tmp_path)
    (line,) = read_cassette(path)
    assert line["response"] == "2.5" and line["reasoning"] == "push"
    assert line["meta"] == META and line["template_hash"] == "h" * 64 and line["model"] == M
    assert line["messages"][0]["content"].startswith("You are") and line["usage"]["prompt_tokens"] > 0
    for field in ("key", "litellm_model", "template_id", "params", "cost_usd", "latency_s", "timestamp"):
        assert field in line

    replay = make_client(reg, offline=True)
    out = run(replay.complete(M, make_prompt(), meta=META))
    assert out.source == "cassette" and out.text == "2.5" and out.reasoning == "push"
    assert out.request_key == live.request_key and out.usage.cost_usd == live.usage.cost_usd
    assert server.stats.requests == 1


def test_none_mode_miss_names_model_strategy_keyframe_decision(server, make_client):
    c = make_client(make_registry(server.base_url), record_mode="none")
    with pytest.raises(CassetteMiss) as e:
        run(c.complete(M, make_prompt(), meta=META))
    msg = str(e.value)
    for word in ("mock-assertive", "hsn", "g0042-f117", "decision 2"):
        assert word in msg
    assert server.stats.requests == 0


def test_none_mode_does_not_use_cache(server, make_client, tmp_path):
    reg = make_registry(server.base_url)
    run(make_client(reg, cassette_dir=tmp_path / "a").complete(M, make_prompt(), meta={}))
    c = make_client(reg, cassette_dir=tmp_path / "b", record_mode="none")
    with pytest.raises(CassetteMiss):
        run(c.complete(M, make_prompt(), meta={}))


def test_once_mode(server, make_client):
    reg = make_registry(server.base_url)
    c1 = make_client(reg, record_mode="once", use_cache=False)
    run(c1.complete(M, make_prompt(0), meta={}))
    run(c1.complete(M, make_prompt(1), meta={}))  # same client: file did not exist -> records
    c1.close()
    c2 = make_client(reg, record_mode="once", use_cache=False)
    assert run(c2.complete(M, make_prompt(1), meta={})).source == "cassette"
    with pytest.raises(CassetteMiss):  # file exists now: replay only
        run(c2.complete(M, make_prompt(2), meta=META))
    assert server.stats.requests == 2


def test_new_episodes_replays_hits_records_misses(server, make_client, tmp_path):
    reg = make_registry(server.base_url)
    c1 = make_client(reg, record_mode="new", use_cache=False)
    run(c1.complete(M, make_prompt(0), meta={}))
    c1.close()
    c2 = make_client(reg, record_mode="new_episodes", use_cache=False)
    assert run(c2.complete(M, make_prompt(0), meta={})).source == "cassette"
    assert run(c2.complete(M, make_prompt(1), meta={})).source == "live"
    assert server.stats.requests == 2
    assert len(read_cassette(cassette_file(tmp_path))) == 2


def test_all_mode_always_live_and_records(server, make_client, tmp_path):
    reg = make_registry(server.base_url)
    c = make_client(reg, record_mode="all")
    a = run(c.complete(M, make_prompt(), meta={}))
    b = run(c.complete(M, make_prompt(), meta={}))
    assert a.source == b.source == "live" and server.stats.requests == 2
    assert len(read_cassette(cassette_file(tmp_path))) == 2


def test_unknown_mode_rejected(make_client, server):
    with pytest.raises(ValueError, match="record mode"):
        make_client(make_registry(server.base_url), record_mode="sometimes")


def test_legacy_plain_cassette_loads_and_new_records_go_to_gzip(server, make_client, tmp_path, caplog):
    reg = make_registry(server.base_url)
    c = make_client(reg, use_cache=False)
    run(c.complete(M, make_prompt(0), meta={}))
    c.close()
    gz = cassette_file(tmp_path)
    plain = gz.with_name("mock-assertive.jsonl")
    old = dict(read_cassette(gz)[0])
    for k in ("finish_reason", "tool_call", "tool_calls"):  # a cassette of the previous release
        old.pop(k)
    old["v"] = 1
    plain.write_text(json.dumps(old) + "\n" + '{"v":1,"key":"abc","model":"mock-ass')  # torn
    gz.unlink()
    with caplog.at_level(logging.WARNING):
        c2 = make_client(reg, use_cache=False)
        out = run(c2.complete(M, make_prompt(0), meta={}))
    assert out.source == "cassette" and out.finish_reason is None and out.tool_call is False
    assert "truncated" in caplog.text and "mock-assertive.jsonl:2" in caplog.text
    run(c2.complete(M, make_prompt(1), meta={}))  # a new record: to the gzip file
    c2.close()
    assert plain.read_text().count("\n") == 1  # the plain file is never written again
    assert [r["v"] for r in read_cassette(plain)] == [1, 2]
    assert gzip.decompress(gz.read_bytes()).count(b"\n") == 1  # plain gzip tools read it


def test_append_is_in_the_file_at_once(tmp_path):
    cas = Cassette(tmp_path / "m.jsonl.gz", fsync=True)
    cas.append({"key": "k1", "template_hash": "t", "response": "1.0"})
    # readable by another reader before close: nothing is buffered in the process
    assert [r["key"] for r in read_cassette(tmp_path / "m.jsonl.gz")] == ["k1"]
    cas.close()


def test_coverage(server, make_client, tmp_path):
    reg = make_registry(server.base_url)
    c = make_client(reg)
    for i in range(3):
        run(c.complete(M, make_prompt(i, template_hash="a" * 64), meta={}))
    run(c.complete(M, make_prompt(0, template_hash="b" * 64), meta={}))
    c.close()
    assert cassette_coverage(tmp_path / "cassettes", M) == {"a" * 64: 3, "b" * 64: 1}
    assert cassette_coverage(tmp_path / "cassettes", "nobody") == {}


def test_planted_key_never_written(make_client, tmp_path, monkeypatch, caplog):
    secret = "sk-PLANTED-4f2a9c1e7b3d"
    monkeypatch.setenv("HARNESS_PLANTED_KEY", secret)
    caplog.set_level(logging.DEBUG)
    with FakeServer(require_key=secret) as srv:
        reg = make_registry(srv.base_url, api_key_env="HARNESS_PLANTED_KEY")
        c = make_client(reg, record_mode="all")
        srv.enqueue(Fault("rate_limit", retry_after=0.01), Reply("1.1", reasoning="r"))
        run(c.complete(M, make_prompt(0), meta=META))
        run(c.complete(M, make_prompt(1), meta=META))
        srv.enqueue(Fault("status", status=401))
        with pytest.raises(ProviderAuthError) as e:
            run(c.complete(M, make_prompt(2), meta=META))
        c.close()
        assert srv.stats.auth_headers[0] == f"Bearer {secret}"  # the key was really used
    assert secret not in str(e.value) and secret not in caplog.text
    files = [os.path.join(d, f) for d, _, fs in os.walk(tmp_path) for f in fs]
    assert any(f.endswith(".jsonl.gz") for f in files) and any("cache" in f for f in files)
    for f in files:
        with open(f, "rb") as fh:
            data = fh.read()
        if f.endswith(".gz"):
            data = gzip.decompress(data)
        assert secret.encode() not in data, f


_CALLER = """
import asyncio, sys
sys.path.insert(0, {repo!r})
sys.path.insert(0, {tests!r})
from provider_helpers import FAST_RETRY, make_prompt, make_registry
from harness.providers.client import ProviderClient

async def main():
    c = ProviderClient(make_registry({url!r}), cassette_dir={cas!r}, cache_dir={cache!r}, retry=FAST_RETRY)
    for i in range(100000):
        await c.complete("mock-assertive", make_prompt(i), meta={{}})
        if i == 5:
            print("ready", flush=True)

asyncio.run(main())
"""


def test_kill_9_repeats_at_most_the_call_in_flight(tmp_path):
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    with FakeServer(latency_s=0.005) as srv:
        code = _CALLER.format(repo=str(repo), tests=str(Path(__file__).parent), url=srv.base_url,
                              cas=str(tmp_path / "cassettes"), cache=str(tmp_path / "cache"))
        proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE)
        assert proc.stdout.readline().strip() == b"ready"
        deadline = time.monotonic() + 20  # kill it mid-stream, however slow the machine is
        while srv.stats.requests < 15 and time.monotonic() < deadline:
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        proc.stdout.close()
        answered = srv.stats.requests
        recorded = len(read_cassette(cassette_file(tmp_path)))
        assert answered > 10 and recorded >= answered - 1  # only the call in flight is lost
        srv.reset_stats()
        c = ProviderClient(make_registry(srv.base_url), cassette_dir=tmp_path / "cassettes",
                           cache_dir=tmp_path / "cache", fsync=False)
        outs = [run(c.complete(M, make_prompt(i), meta={})) for i in range(recorded + 2)]
        c.close()
        assert [o.source for o in outs[:recorded]] == ["cassette"] * recorded
        # the answer in flight at the kill is in the response cache when the kill came after
        # its cache commit and before its cassette line (the client writes the cache first):
        # both interleavings are sound; whatever neither holds is asked again, nothing else
        tail = [o.source for o in outs[recorded:]]
        assert tail in (["live", "live"], ["cache", "live"]), tail
        assert srv.stats.requests == tail.count("live")  # resume asks only what was not kept


def test_resume_after_a_kill_between_cache_and_cassette(tmp_path):
    """The state a kill -9 leaves when it lands after an answer's cache commit and before its
    cassette line (the client writes the cache first): the resumed run takes that answer from
    the cache and asks only what neither holds (the interleaving that
    test_kill_9_repeats_at_most_the_call_in_flight meets by chance, made deterministic)."""
    with FakeServer(latency_s=0.0) as srv:
        reg = make_registry(srv.base_url)
        cache = tmp_path / "cache"
        first = ProviderClient(reg, cassette_dir=tmp_path / "cassettes", cache_dir=cache,
                               fsync=False)
        for i in range(2):
            run(first.complete(M, make_prompt(i), meta={}))
        first.close()
        # the answer in flight: committed to the cache, its cassette line never written
        inflight = ProviderClient(reg, cassette_dir=tmp_path / "elsewhere", cache_dir=cache,
                                  fsync=False)
        run(inflight.complete(M, make_prompt(2), meta={}))
        inflight.close()
        assert len(read_cassette(cassette_file(tmp_path))) == 2
        srv.reset_stats()
        c = ProviderClient(reg, cassette_dir=tmp_path / "cassettes", cache_dir=cache,
                           fsync=False)
        outs = [run(c.complete(M, make_prompt(i), meta={})) for i in range(4)]
        c.close()
        assert [o.source for o in outs] == ["cassette", "cassette", "cache", "live"]
        assert srv.stats.requests == 1
