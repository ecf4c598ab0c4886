"""One way to play, wherever it runs: a run's results.jsonl and decisions.jsonl are the same
bytes in this process and on worker processes, at the paper's cadence and at another one
(Ray: tests/openloop/test_openloop_ray.py); the plan's call count is the calls made.

The LLM condition is recorded live against the local fake server once, then replayed from
that cassette by each executor (a live call's measured latency is not a result); the
references include ``hold`` (which decides on the run's cadence: a worker that lost the
cadence logged every 10 frames, issue 22) and a distilled student."""

from __future__ import annotations

import pytest
from openloop_helpers import DEMO, NEEDS_DEMO, live_registry

from harness.api import run
from harness.testing.fake_server import FakeServer

pytestmark = NEEDS_DEMO

#: (decision interval, horizon): the paper's (Methods 4.2) and one it does not use
CADENCES = [(10, 40), (5, 30)]
REFERENCES = "human,hold,robot-neutral,student:hum"


def play(tmp_path, name: str, cadence: tuple[int, int], url: str, **kw):
    reg = live_registry(tmp_path, url, concurrency=4)
    return run(models="mock-assertive", strategies="base", references=REFERENCES,
               data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv", keyframes=20,
               registry=reg, cassettes=tmp_path / "cas", run_dir=tmp_path / name,
               use_cache=False, quiet=True, decision_interval=cadence[0], horizon=cadence[1],
               **kw)


def files(out) -> list[bytes]:
    return [(out.run_dir / f).read_bytes() for f in ("results.jsonl", "decisions.jsonl")]


@pytest.mark.parametrize("cadence", CADENCES, ids=lambda c: f"every{c[0]}-for{c[1]}")
def test_in_process_and_worker_processes_write_the_same_bytes(tmp_path, monkeypatch, cadence):
    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "cache-rec"))
    with FakeServer() as srv:
        recorded = play(tmp_path, "recorded", cadence, srv.base_url, workers=1)
        url = srv.base_url
    assert recorded.exit_code == 0, recorded.messages
    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "cache-one"))  # no cache hits
    one = play(tmp_path, "one", cadence, url, workers=1, offline=True)
    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "cache-two"))
    two = play(tmp_path, "two", cadence, url, workers=2, offline=True)
    assert one.exit_code == two.exit_code == 0, (one.messages, two.messages)
    assert (one.executor, two.executor) == ("this process", "2 worker processes")
    assert files(one) == files(two) and files(one)[0]
    # hold decides on the run's cadence wherever it plays: every decision point is logged
    import json

    decisions = [json.loads(x) for x in files(two)[1].decode().splitlines()]
    hold = {d["decision_index"] for d in decisions if d["agent"] == "hold"}
    interval, horizon = cadence
    assert hold == set(range(-(-horizon // interval)))


@pytest.mark.parametrize("cadence", CADENCES, ids=lambda c: f"every{c[0]}-for{c[1]}")
def test_the_plans_calls_are_the_calls_made(tmp_path, monkeypatch, cadence):
    """The plan counts keyframes x the cadence's decisions; a call is made at each decision
    point reached, so the plan's count is the calls made less the decision points after a
    simulated game ended inside its window (none of them when no game ends early)."""
    import json

    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "cache"))
    with FakeServer() as srv:
        out = play(tmp_path, "run", cadence, srv.base_url, workers=1)
        requests = srv.stats.requests
    assert out.exit_code == 0, out.messages
    interval, horizon = cadence
    n_decisions = -(-horizon // interval)
    (est,) = out.plan.estimate()
    assert est.calls == 20 * n_decisions == out.plan.preflight[0].planned_calls
    assert out.plan.planned_calls() == est.calls
    llm = "mock-assertive/base"
    decisions = [json.loads(x) for x in (out.run_dir / "decisions.jsonl").read_text()
                 .splitlines()]
    made = [d for d in decisions if d["agent"] == llm]
    assert len(made) == requests == out.stats.calls  # one request per decision
    results = [json.loads(x) for x in (out.run_dir / "results.jsonl").read_text().splitlines()]
    per_kf = {r["keyframe_id"]: 0 for r in results if r["agent"] == llm}
    for d in made:
        per_kf[d["keyframe_id"]] += 1
    ended = {r["keyframe_id"] for r in results if r["agent"] == llm and r["outcome"]}
    assert all(n == n_decisions for k, n in per_kf.items() if k not in ended)
    not_reached = sum(n_decisions - per_kf[k] for k in ended)
    assert est.calls == requests + not_reached
