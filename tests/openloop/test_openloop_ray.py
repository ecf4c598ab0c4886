"""``harness run --backend ray`` on a local Ray instance: the results of one local process;
the driver is the cassette's one writer; the concurrency limit holds across Ray tasks.

Skipped when Ray is not installed (``pip install 'harness[ray]'``)."""

from __future__ import annotations

import json

import pytest
from openloop_helpers import DEMO, NEEDS_DEMO, live_registry, run_records

from harness.api import run
from harness.providers.cassette import cassette_path, read_cassette
from harness.providers.gzlog import read_members
from harness.testing.fake_server import FakeServer

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'harness[ray]'): "
                          "the --backend ray test needs it")
pytestmark = NEEDS_DEMO


@pytest.fixture(scope="module")
def local_ray():
    """One two-CPU local Ray instance for this module; its workers see the session's user
    directories of tests/conftest.py (Ray passes the environment of ``ray.init`` to them)."""
    if ray.is_initialized():
        ray.shutdown()
    from harness.openloop.raybackend import ray_init

    ray_init(num_cpus=2)
    yield
    ray.shutdown()


def test_ray_backend_gives_the_results_of_one_process(tmp_path, local_ray, monkeypatch):
    common = dict(models="mock-assertive", strategies="hsn",
                  references="human,hold", offline=True, data=DEMO / "data",
                  keyframes_file=DEMO / "keyframes.csv", quiet=True)
    # each run its own reference-results cache: both play the reference agents
    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "local-cache"))
    local = run(run_dir=tmp_path / "local", workers=1, **common)
    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "ray-cache"))
    on_ray = run(run_dir=tmp_path / "ray", backend="ray", workers=3, **common)
    assert local.exit_code == on_ray.exit_code == 0, (local.messages, on_ray.messages)
    # human, hold, mock-assertive/hsn: one chunk each, three tasks
    assert (local.executor, on_ray.executor) == ("this process", "3 Ray task(s)")
    assert run_records(on_ray.run_dir) == run_records(local.run_dir)
    assert len(run_records(local.run_dir)[0]) == 3 * 48
    s_local = json.loads((local.run_dir / "summary.json").read_text())
    s_ray = json.loads((on_ray.run_dir / "summary.json").read_text())
    assert s_ray["calls"] == s_local["calls"] > 0
    assert s_ray["per_agent"] == s_local["per_agent"]
    # the same command resumes: nothing left to play, the same records
    again = run(run_dir=tmp_path / "ray", backend="ray", **common)
    assert again.exit_code == 0 and run_records(again.run_dir) == run_records(local.run_dir)
    assert again.executor is None  # nothing was left to play


def test_ray_live_calls_one_writer_and_the_concurrency_limit(tmp_path, local_ray):
    with FakeServer(latency_s=0.02) as srv:
        reg = live_registry(tmp_path, srv.base_url, concurrency=4)
        out = run(models="mock-assertive", strategies="base", references="none",
                  data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv", keyframes=24,
                  registry=reg,
                  cassettes=tmp_path / "cas", run_dir=tmp_path / "live", use_cache=False,
                  quiet=True, backend="ray", workers=2)
        peak, requests = srv.stats.max_in_flight, srv.stats.requests
    assert out.exit_code == 0, out.messages
    assert 0 < peak <= 4  # the model's concurrency, split over the tasks that run at once
    path = cassette_path(tmp_path / "cas", "mock-assertive")
    recs = read_cassette(path)
    assert len(recs) == len({r["key"] for r in recs}) == requests  # each answer once
    assert len(read_members(path.read_bytes())) == 1  # the driver, the one writer
    # a replay of that cassette (offline, one local process) gives the same records
    replay = run(models="mock-assertive", strategies="base", references="none", offline=True,
                 data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv", keyframes=24,
                 registry=reg,
                 cassettes=tmp_path / "cas", run_dir=tmp_path / "replay", use_cache=False,
                 quiet=True, workers=1)
    assert replay.exit_code == 0, replay.messages
    live_results, live_decisions = run_records(out.run_dir)
    replay_results, replay_decisions = run_records(replay.run_dir)
    assert replay_results == live_results

    def answers(decisions):  # what was decided (not when or from where it came)
        return [(d["agent"], d["keyframe_id"], d["decision_index"], d["raw_answer"],
                 d["target_speed"], d["agent_class"], d["violation"]) for d in decisions]

    assert answers(replay_decisions) == answers(live_decisions)
    assert sum(d["source"] == "live" for d in live_decisions) == requests


def test_ray_writes_the_bytes_of_one_process_at_another_cadence(tmp_path, local_ray,
                                                                 monkeypatch):
    """Ray tasks resolve the references with the run's cadence too (issue 22): at
    --decision-interval 5 --horizon 30 the run directory's files are those of one process."""
    common = dict(models="mock-assertive", strategies="base",
                  references="human,hold,student:hum", data=DEMO / "data",
                  keyframes_file=DEMO / "keyframes.csv", keyframes=16, use_cache=False,
                  quiet=True, decision_interval=5, horizon=30, cassettes=tmp_path / "cas")
    with FakeServer() as srv:
        reg = live_registry(tmp_path, srv.base_url, concurrency=4)
        recorded = run(run_dir=tmp_path / "recorded", registry=reg, workers=1, **common)
    assert recorded.exit_code == 0, recorded.messages
    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "local-cache"))
    local = run(run_dir=tmp_path / "local", registry=reg, workers=1, offline=True, **common)
    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "ray-cache"))
    on_ray = run(run_dir=tmp_path / "ray", registry=reg, backend="ray", workers=3,
                 offline=True, **common)
    assert local.exit_code == on_ray.exit_code == 0, (local.messages, on_ray.messages)
    assert on_ray.executor == "3 Ray task(s)"
    for f in ("results.jsonl", "decisions.jsonl"):
        assert (on_ray.run_dir / f).read_bytes() == (local.run_dir / f).read_bytes()
