"""Two ``harness rl train`` processes on one directory (issue 26): one is refused in one line,
the other's training.csv holds the updates of one run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from harness.rl.metrics import read_rows

REPO = Path(__file__).resolve().parents[2]


def _train(out: Path, student: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "rl", "train", "--reward", "base", "--out",
         str(out), "--steps", "512", "--init", str(student), "--opponents", "robot-neutral"],
        cwd=REPO, env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)


def test_two_trainings_on_one_directory_one_refused_the_other_one_runs_updates(tmp_path,
                                                                               student):
    out = tmp_path / "agent"
    first = _train(out, student)
    try:
        deadline = time.monotonic() + 180  # bounds a hang; asserts nothing about speed
        while first.poll() is None and time.monotonic() < deadline:
            lock = out / ".lock"
            if lock.exists() and lock.read_text().startswith(f"pid {first.pid} "):
                break
            time.sleep(0.02)
        assert first.poll() is None, first.communicate()
        first.send_signal(signal.SIGSTOP)  # holds the directory while the second one starts
        second = _train(out, student)
        _, err = second.communicate(timeout=300)
    finally:
        first.send_signal(signal.SIGCONT)
    _, first_err = first.communicate(timeout=600)
    assert first.returncode == 0, first_err
    assert second.returncode == 2, err
    errors = [x for x in err.splitlines() if x.startswith("error:")]
    assert len(errors) == 1 and str(out) in errors[0]
    assert "another harness process is writing this RL training directory" in errors[0]
    rows = read_rows(out / "training.csv")
    assert [int(r["update"]) for r in rows] == [0, 1]  # 512 steps: two updates, once each
    assert json.loads((out / "metadata.json").read_text())["updates"] == 2
