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


def test_play_validates_every_option_before_writing_anything(tmp_path):
    d = tmp_path / "d"
    code, out = _run(["play", "--mode", "human-ai", "--agents", "base=student:base",
                      "--data", str(d)])
    assert code == 2 and "missing scot, ra, hsn" in out and "Traceback" not in out
    code, out = _run(["play", "--mode", "human-ai", "--data", str(d), "--agents",
                      "base=student:nope,scot=hold,ra=hold,hsn=hold"])
    assert code == 2 and "nope" in out
    code, out = _run(["play", "--mode", "human-ai", "--data", str(d), "--agents",
                      "base=hold,scot=hold,ra=hold,hsn=hold,extra=hold"])
    assert code == 2 and "unknown label(s) extra" in out
    code, out = _run(["play", "--port", "70000", "--data", str(d)])
    assert code == 2 and "--port" in out
    assert not d.exists()  # nothing was written by any refusal


def test_view_takes_allow_host_like_play(tmp_path):
    code, out = _run(["view", str(tmp_path / "missing"), "--host", "127.0.0.2",
                      "--allow-host", "lab-pc.example.org"])
    assert code == 2 and "not a directory" in out  # the option is known
