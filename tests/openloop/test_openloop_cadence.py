"""The game scenario and the decision cadence are configuration (RunConfig ``game``,
``decision_interval``, ``horizon``; Methods 4.2 by default): a changed value changes the run's
identity (a run never mixes configurations); the defaults are the paper's protocol."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from openloop_helpers import DEMO, NEEDS_DEMO, REPO

import harness
from harness.openloop.rollout import PAPER_CADENCE, Cadence
from harness.openloop.rundir import RunDir, RunDirError

pytestmark = NEEDS_DEMO


def _run(**kw):
    out = harness.run(models="none", references="hold", data=DEMO / "data",
                      keyframes_file=DEMO / "keyframes.csv", keyframes=4, workers=1,
                      quiet=True, **kw)
    assert out.exit_code == 0, out.messages
    return out


def _decisions(run_dir: Path, agent: str) -> list[dict]:
    return [d for d in map(json.loads, (run_dir / "decisions.jsonl").read_text().splitlines())
            if d["agent"] == agent]


def test_defaults_are_the_papers_and_a_changed_cadence_is_another_run(tmp_path):
    from harness.game import DEFAULT_CONFIG, load_game_config

    cfg = harness.RunConfig()
    assert cfg.cadence() == PAPER_CADENCE and cfg.game_path() == REPO / "scenarios" / "game.yaml"
    assert load_game_config(cfg.game_path()) == DEFAULT_CONFIG  # the shipped scenario: the paper
    default = _run()
    explicit = _run(decision_interval=10, horizon=40)
    assert explicit.run_dir == default.run_dir  # the paper's values spelled out: the same run
    manifest = json.loads((default.run_dir / "manifest.json").read_text())
    assert "cadence" not in manifest  # the paper's protocol keeps its run ids

    slow = _run(decision_interval=20, horizon=40)
    assert slow.run_dir != default.run_dir
    assert json.loads((slow.run_dir / "manifest.json").read_text())["cadence"] == {
        "decision_interval": 20, "horizon": 40}
    paper = _decisions(default.run_dir, "hold")
    every_second = _decisions(slow.run_dir, "hold")
    assert {d["decision_index"] for d in paper} == {0, 1, 2, 3}  # +0, +0.5, +1.0, +1.5 s
    assert {d["decision_index"] for d in every_second} == {0, 1}  # +0, +1.0 s
    # hold keeps its speed: the decisions at +0 and +1.0 s are the paper run's 0 and 2
    by_key = {(d["keyframe_id"], d["decision_index"]): d["current_speed"] for d in paper}
    for d in every_second:
        assert d["current_speed"] == by_key[(d["keyframe_id"], 2 * d["decision_index"])]

    short = _run(horizon=20)  # 2 decisions, 1 s scored: another result
    assert short.run_dir not in (default.run_dir, slow.run_dir)
    with pytest.raises(RunDirError, match="cadence differs"):  # never mixed into one directory
        RunDir(default.run_dir, {**manifest, "cadence": {"decision_interval": 10,
                                                          "horizon": 20}}).close()


def test_a_changed_game_scenario_is_another_run(tmp_path):
    game = tmp_path / "game.yaml"
    game.write_text("game:\n  c_max: 40.0\n")  # another scoring rule
    default = _run()
    other = _run(game=game)
    assert other.run_dir != default.run_dir
    assert json.loads((other.run_dir / "manifest.json").read_text())["game_hash"] != \
        json.loads((default.run_dir / "manifest.json").read_text())["game_hash"]


def test_a_cadence_is_checked():
    with pytest.raises(ValueError, match="--decision-interval"):
        harness.run(decision_interval=50, horizon=40)
    with pytest.raises(ValueError):
        Cadence(0, 40)
    assert Cadence(15, 40).n_decisions == 3  # steps 0, 15, 30
