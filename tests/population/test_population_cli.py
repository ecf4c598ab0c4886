"""`harness data synth` and `harness data calibrate`."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from harness.commands.data import app

runner = CliRunner()


def test_synth_writes_both_data_sets(tmp_path):
    res = runner.invoke(app, ["synth", "--out", str(tmp_path), "--seed", "1", "--groups", "1"])
    assert res.exit_code == 0, res.output
    for sub in ("human-human", "human-robot"):
        d = tmp_path / sub
        assert (d / "games.csv").is_file() and (d / "frames.csv").is_file()
        info = json.loads((d / "dataset.json").read_text())
        assert info["synthetic"] is True and info["seed"] == 1 and info["games"] == sub
    header = (tmp_path / "human-human" / "games.csv").read_text().splitlines()[0].split(",")
    for col in ("ped_player", "veh_player", "position_condition", "speed_condition",
                "orientation", "trial"):
        assert col in header
    assert (tmp_path / "participants.csv").read_text().startswith("participant,cohort,")
    res = runner.invoke(app, ["calibrate", str(tmp_path), "--json"])
    assert res.exit_code in (0, 1), res.output
    rep = json.loads(res.output)
    names = [t["name"] for t in rep["targets"]]
    assert "self-score vs robot, mean of participants" in names
    assert res.exit_code == (0 if rep["ok"] else 1)


def test_calibrate_in_process_reduced_population_passes_loose_bounds():
    res = runner.invoke(app, ["calibrate", "--synth", "--groups", "4", "--seed", "0"])
    assert res.exit_code == 0, res.output
    assert "all targets met" in res.output


def test_calibrate_needs_a_directory_or_synth():
    res = runner.invoke(app, ["calibrate"])
    assert res.exit_code == 2
