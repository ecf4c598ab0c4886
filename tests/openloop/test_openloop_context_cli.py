"""`harness templates render --data DIR --game G --frame F --role R` builds the snapshot an
agent taking over at that frame would see (recorded frames, augmented fields)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness.cli import app

DEMO = Path(__file__).resolve().parents[2] / "cassettes" / "demo"

pytestmark = pytest.mark.skipif(not (DEMO / "keyframes.csv").exists(), reason="no demo data")


def _first_keyframe():
    with open(DEMO / "keyframes.csv") as f:
        return next(csv.DictReader(f))


def test_render_from_recorded_game(tmp_path, monkeypatch):
    kf = _first_keyframe()
    res = CliRunner().invoke(app, ["templates", "render", "hsn", "--data", str(DEMO / "data"),
                                   "--game", kf["game_id"], "--frame", kf["frame"],
                                   "--role", kf["role"]])
    assert res.exit_code == 0, res.output
    role = {"ped": "pedestrian", "veh": "vehicle"}[kf["role"]]
    assert f"playing the role of {role}" in res.output
    assert "(Current frame)" in res.output and "Sum of SVO:" in res.output
    frames = min(int(kf["frame"]) + 1, 20)
    assert f"Frame {frames} (Current frame)" in res.output


def test_render_rejects_a_frame_outside_the_game(tmp_path, monkeypatch):
    kf = _first_keyframe()
    res = CliRunner().invoke(app, ["templates", "render", "base", "--data", str(DEMO / "data"),
                                   "--game", kf["game_id"], "--frame", "100000", "--role", "ped"])
    assert res.exit_code != 0
    assert "outside game" in res.output
