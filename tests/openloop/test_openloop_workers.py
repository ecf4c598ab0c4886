"""Worker processes (``--workers N``): the results of one process; the budget, the
concurrency limit and the one-writer rule hold across workers."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from openloop_helpers import DEMO, NEEDS_DEMO, REPO, live_registry, run_records

from harness.api import run
from harness.providers.cassette import cassette_path, read_cassette
from harness.providers.gzlog import read_members
from harness.testing.fake_server import FakeServer

pytestmark = NEEDS_DEMO


def demo(run_dir: Path, **kw):
    return run(models="mock-*", strategies="base,hsn", references="human,hold,robot-neutral",
               offline=True, data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv",
               run_dir=run_dir, quiet=True, **kw)


def test_workers_give_the_results_of_one_process(tmp_path):
    one = demo(tmp_path / "one", workers=1)
    three = demo(tmp_path / "three", workers=3)
    assert one.exit_code == three.exit_code == 0, (one.messages, three.messages)
    a, b = run_records(one.run_dir), run_records(three.run_dir)
    assert len(a[0]) == 7 * 48 and a == b
    s1 = json.loads((one.run_dir / "summary.json").read_text())
    s3 = json.loads((three.run_dir / "summary.json").read_text())
    assert s1["calls"] == s3["calls"] > 0
    assert {k: {f: v for f, v in c.items()} for k, c in s1["per_agent"].items()} == \
        {k: {f: v for f, v in c.items()} for k, c in s3["per_agent"].items()}
    lb1 = json.loads((one.run_dir / "leaderboard.json").read_text())
    lb3 = json.loads((three.run_dir / "leaderboard.json").read_text())
    assert lb1["rows"] == lb3["rows"]


def test_budget_concurrency_and_cassette_hold_across_workers(tmp_path):
    with FakeServer(latency_s=0.05) as srv:
        reg = live_registry(tmp_path, srv.base_url, concurrency=3, input_price=1000.0)
        out = run(models="mock-assertive", strategies="base", references="none",
                  data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv",
                  registry=reg, cassettes=tmp_path / "cas", run_dir=tmp_path / "live",
                  use_cache=False, quiet=True, workers=2, max_cost=20.0)
        peak = srv.stats.max_in_flight
        requests = srv.stats.requests
    assert out.exit_code == 3, out.messages  # the budget stopped the run
    assert peak <= 3  # the model's concurrency, for both workers together
    recs = read_cassette(cassette_path(tmp_path / "cas", "mock-assertive"))
    cost = sum(r["cost_usd"] for r in recs)
    per_call = max(r["cost_usd"] for r in recs)
    # as in one process: no call starts once the budget is spent; calls in flight finish
    assert 20.0 <= cost <= 20.0 + 3 * per_call
    assert len(recs) == len({r["key"] for r in recs}) == requests  # each answer recorded once
    members = read_members(cassette_path(tmp_path / "cas", "mock-assertive").read_bytes())
    assert len(members) == 1  # one writer (the parent) for both workers
    summary = json.loads((out.run_dir / "summary.json").read_text())
    assert summary["live_calls"] == requests
    assert summary["cost_usd"] == pytest.approx(cost)


def test_workers_exit_with_a_killed_parent(tmp_path):
    """kill -9 of the parent: its workers exit (their link closes); a resume completes the
    run with the results of an uninterrupted one."""
    import signal
    import subprocess
    import sys
    import time

    env = dict(os.environ)  # the user directories of tests/conftest.py, this test's own

    def cmd(d):
        return [sys.executable, "-m", "harness.cli", "run", "--models", "mock-*",
                "--strategies", "base,hsn", "--offline", "--quiet", "--data", str(DEMO / "data"),
                "--keyframes-file", str(DEMO / "keyframes.csv"), "--run-dir", str(d),
                "--workers", "2"]

    full = tmp_path / "full"
    subprocess.run(cmd(full), env=env, check=True, capture_output=True, cwd=REPO)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(cmd(killed), env=env, cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    results = killed / "results.jsonl"
    children: set[int] = set()
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        children |= _children(proc.pid)
        if len(children) >= 2 and results.exists() and results.stat().st_size > 0:
            break
        time.sleep(0.02)
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(_alive(p) for p in children):
        time.sleep(0.1)
    assert not [p for p in children if _alive(p)], "workers outlived their parent"
    subprocess.run(cmd(killed), env=env, check=True, capture_output=True, cwd=REPO)
    assert run_records(killed)[0] == run_records(full)[0]


def _children(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"
