"""`harness play` / `harness view`: bad input gets a one-line message, never a traceback."""

from __future__ import annotations

from typer.testing import CliRunner

from harness.cli import app


def _run(args):
    res = CliRunner().invoke(app, args)
    return res.exit_code, res.output


def test_play_rejects_bad_options_in_one_line(tmp_path):
    code, out = _run(["play", "--mode", "tournament", "--data", str(tmp_path / "d")])
    assert code == 2 and "--mode must be one of" in out and "Traceback" not in out
    code, out = _run(["play", "--opponent", "robot-nuetral", "--data", str(tmp_path / "d")])
    assert code == 2 and "robot-neutral" in out  # the closest name is suggested
    code, out = _run(["play", "--mode", "human-ai", "--data", str(tmp_path / "d")])
    assert code == 2 and "--agents" in out
    from harness.data import random_policy_dataset, write_dataset

    write_dataset(random_policy_dataset(2), tmp_path / "synth")
    code, out = _run(["play", "--data", str(tmp_path / "synth")])
    assert code == 2 and "did not record" in out


def test_view_rejects_what_is_not_a_run(tmp_path):
    code, out = _run(["view", str(tmp_path / "missing")])
    assert code == 2 and "not a directory" in out
    (tmp_path / "empty").mkdir()
    code, out = _run(["view", str(tmp_path / "empty")])
    assert code == 2 and "neither a run directory" in out
