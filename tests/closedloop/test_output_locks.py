"""One writer per output directory (issue 26): two ``harness tournament`` processes on one
directory, ``match --out`` and ``humanai`` directories that are complete or foreign."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from typer.testing import CliRunner

from harness.cli import app

REPO = Path(__file__).resolve().parents[2]
TOURNAMENT = ["tournament", "hold", "robot-neutral", "--games", "5", "--seed", "3"]


def _cli(*args) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "harness.cli", *map(str, args)], cwd=REPO,
                            env=dict(os.environ), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_lock(d: Path, proc: subprocess.Popen, timeout: float = 120) -> None:
    """Until ``proc`` holds ``d``'s lock (the lock file names its pid); a hang is bounded."""
    deadline = time.monotonic() + timeout
    want = f"pid {proc.pid} "
    while time.monotonic() < deadline and proc.poll() is None:
        lock = d / ".lock"
        if lock.exists() and lock.read_text().startswith(want):
            return
        time.sleep(0.02)
    raise AssertionError(f"process {proc.pid} never held {d} (exit {proc.poll()})")


def test_two_tournaments_on_one_directory_one_refused_the_other_a_single_runs(tmp_path):
    single = tmp_path / "single"
    ref = CliRunner().invoke(app, [*TOURNAMENT, "--out", str(single), "--quiet"])
    assert ref.exit_code == 0, ref.output
    shared = tmp_path / "shared"
    first = _cli(*TOURNAMENT, "--out", shared, "--quiet")
    try:
        _wait_for_lock(shared, first)
        first.send_signal(signal.SIGSTOP)  # holds the directory while the second one starts
        second = _cli(*TOURNAMENT, "--out", shared, "--quiet")
        _, err = second.communicate(timeout=300)
    finally:
        first.send_signal(signal.SIGCONT)
    _, first_err = first.communicate(timeout=300)
    assert first.returncode == 0, first_err
    assert second.returncode == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(shared) in lines[0]
    assert "another harness process is writing this tournament directory" in lines[0]
    assert f"pid {first.pid}" in lines[0]
    games = (shared / "games.csv").read_text()
    assert games == (single / "games.csv").read_text()
    assert len(games.splitlines()) == 1 + 4 * 5  # header + 4 ordered pairings x 5 games
    # a rerun finds it complete and says so; nothing is added
    again = CliRunner().invoke(app, [*TOURNAMENT, "--out", str(shared)])
    assert again.exit_code == 0, again.output
    assert f"{shared}: complete: all 4 pairings played" in again.stderr
    assert (shared / "games.csv").read_text() == games


def test_a_tournament_directory_of_another_tournament_is_refused(tmp_path):
    out = tmp_path / "t"
    assert CliRunner().invoke(app, [*TOURNAMENT, "--out", str(out), "--quiet"]).exit_code == 0
    games = (out / "games.csv").read_text()
    other = CliRunner().invoke(app, ["tournament", "hold", "robot-yielding", "--games", "5",
                                     "--out", str(out), "--quiet"])
    assert other.exit_code == 2 and "holds another tournament" in other.stderr
    assert (out / "games.csv").read_text() == games


def test_match_out_complete_or_foreign(tmp_path):
    out = tmp_path / "m"
    args = ["match", "hold", "robot-neutral", "--games", "3", "--out", str(out)]
    first = CliRunner().invoke(app, args)
    assert first.exit_code == 0, first.output
    sub = out / "hold--robot-neutral"
    frames = (sub / "frames.csv").read_text()
    assert json.loads((sub / "dataset.json").read_text())["match"]["games"] == 3
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 0 and f"{sub}: complete" in again.stderr
    assert (sub / "frames.csv").read_text() == frames
    other = CliRunner().invoke(app, [*args[:4], "5", *args[5:]])  # --games 5 into the same
    assert other.exit_code == 2 and "holds the games of another match" in other.stderr
    assert (sub / "frames.csv").read_text() == frames  # nothing overwritten
    tdir = tmp_path / "t"
    assert CliRunner().invoke(app, [*TOURNAMENT, "--out", str(tdir), "--quiet"]).exit_code == 0
    (tdir / "hold--robot-neutral").mkdir()
    (tdir / "hold--robot-neutral" / "games.csv").write_text("x\n")
    foreign = CliRunner().invoke(app, [*args[:-1], str(tdir)])
    assert foreign.exit_code == 2 and "another command's output" in foreign.stderr


def test_a_locked_match_directory_is_refused_in_one_line(tmp_path):
    from harness.locks import DirLock

    out = tmp_path / "m"
    other = subprocess.Popen([sys.executable, "-c", "import sys, time; from harness.locks "
                              "import DirLock; lock = DirLock(sys.argv[1]); print('held', flush=True);"
                              " time.sleep(600)", str(out)], cwd=REPO, env=dict(os.environ),
                             stdout=subprocess.PIPE, text=True)
    try:
        assert other.stdout.readline().strip() == "held"
        r = CliRunner().invoke(app, ["match", "hold", "robot-neutral", "--games", "2", "--out",
                                     str(out)])
        assert r.exit_code == 2
        assert r.stderr.strip().splitlines() == [
            f"error: {out}: another harness process is writing this match directory "
            f"(held by pid {other.pid} on {os.uname().nodename}); wait for it to finish, or "
            "choose another directory"]
        assert not (out / "hold--robot-neutral").exists()
    finally:
        other.kill()
        other.wait()
    with DirLock(out, "match directory"):  # the OS released it with the process
        pass


DEMO_DATA = REPO / "cassettes" / "demo" / "data"


def test_humanai_out_complete_or_foreign_checked_before_playing(tmp_path, monkeypatch):
    from harness.closedloop import humanai as humanai_mod

    out = tmp_path / "h"
    args = ["humanai", "hold", "--data", str(DEMO_DATA), "--out", str(out)]
    first = CliRunner().invoke(app, args)
    assert first.exit_code == 0, first.output
    report = (out / "report.json").read_text()
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 0 and f"{out}: complete" in again.stderr
    assert (out / "report.json").read_text() == report

    def played(*a, **k):
        raise AssertionError("a refused directory must be refused before playing")

    monkeypatch.setattr(humanai_mod, "run_humanai", played)
    other = CliRunner().invoke(app, [*args, "--seed", "1"])
    assert other.exit_code == 2
    assert "holds the report of another evaluation (seed 0, policies hold)" in other.stderr
    assert (out / "report.json").read_text() == report
    tdir = tmp_path / "t"
    assert CliRunner().invoke(app, [*TOURNAMENT, "--out", str(tdir), "--quiet"]).exit_code == 0
    tournament_report = (tdir / "report.json").read_text()
    foreign = CliRunner().invoke(app, [*args[:-1], str(tdir)])
    assert foreign.exit_code == 2 and "another command's output" in foreign.stderr
    assert (tdir / "report.json").read_text() == tournament_report  # untouched
