"""A run killed with SIGKILL mid-way resumes to exactly the results of an uninterrupted run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "cassettes" / "demo"

pytestmark = pytest.mark.skipif(not (DEMO / "keyframes.csv").exists(), reason="no demo data")


def _cmd(run_dir: Path) -> list[str]:
    return [sys.executable, "-m", "harness.cli", "run", "--models", "mock-*", "--strategies",
            "base,hsn", "--offline", "--quiet", "--data", str(DEMO / "data"),
            "--keyframes-file", str(DEMO / "keyframes.csv"), "--run-dir", str(run_dir)]


def _results(run_dir: Path) -> list[tuple]:
    rows = [json.loads(x) for x in (run_dir / "results.jsonl").read_text().splitlines()]
    return sorted((r["agent"], r["keyframe_id"], r["collision_probability"],
                   r["first_passage_probability"]) for r in rows)


def test_kill_9_then_resume(tmp_path):
    env = dict(os.environ)  # the user directories of tests/conftest.py, this test's own
    full = tmp_path / "full"
    subprocess.run(_cmd(full), env=env, check=True, capture_output=True, cwd=REPO)

    killed = tmp_path / "killed"
    proc = subprocess.Popen(_cmd(killed), env=env, cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    results = killed / "results.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if results.exists() and results.stat().st_size > 0:
            break
        time.sleep(0.02)
    if proc.poll() is None:
        proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = len(results.read_text().splitlines()) if results.exists() else 0

    subprocess.run(_cmd(killed), env=env, check=True, capture_output=True, cwd=REPO)
    assert _results(killed) == _results(full)
    assert done_before <= len(_results(full))
    manifest = json.loads((killed / "manifest.json").read_text())
    assert len(manifest["invocations"]) == 2
