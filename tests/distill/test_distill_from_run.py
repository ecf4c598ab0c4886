"""Distilling a model from a real run, small scale: the shipped demo cassettes replayed
offline (harness run), then distill from-run / train / evaluate / info, and the student plays
in the episode loop (the recipe of docs/distill.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from harness.cli import app

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "cassettes" / "demo"
AGENT = "mock-cautious/hsn"

pytestmark = pytest.mark.skipif(not (DEMO / "keyframes.csv").exists(),
                                reason="demo cassettes not recorded (cassettes/record_demo.sh)")


def _cli(*args: str):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("distill-run")
    res = _cli("run", "--models", "mock-cautious", "--strategies", "hsn,base",
               "--references", "none", "--offline", "--quiet", "--data", DEMO / "data",
               "--keyframes-file", DEMO / "keyframes.csv", "--run-dir", tmp / "run")
    assert res.exit_code == 0, res.output
    return tmp / "run"


@pytest.fixture(scope="module")
def distilled(run_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("distill-ds") / "ds"
    res = _cli("distill", "from-run", run_dir, "--agent", AGENT, "--out", out,
               "--data", DEMO / "data")
    assert res.exit_code == 0, res.output
    return out, res.output


def _decisions(run_dir: Path, agent: str) -> list[dict]:
    rows = [json.loads(x) for x in (run_dir / "decisions.jsonl").read_text().splitlines()]
    return [r for r in rows if r["agent"] == agent]


def test_every_parsed_decision_is_an_example_and_the_rest_are_counted(run_dir, distilled):
    from harness.distill import load_distill_dataset

    out, text = distilled
    logged = _decisions(run_dir, AGENT)
    parsed = [d for d in logged if d["target_speed"] is not None]
    assert f"{len(parsed)} decisions of {AGENT}" in text
    assert f"{len(logged) - len(parsed)} unparseable answers left out of {len(logged)}" in text
    dd = load_distill_dataset(out)
    assert len(dd) == len(parsed) and dd.synthetic
    assert dd.meta["source"] == "run" and dd.meta["agent"] == AGENT
    key = {(d["keyframe_id"], d["decision_index"]): d for d in parsed}
    for i in range(len(dd)):
        d = key[(dd.keyframe_id[i], int(dd.decision_index[i]))]
        # the frames the agent saw: its logged current speed is the window's last own speed
        assert dd.current_speed[i] == d["current_speed"]
        vmax = 6.0 if d["role"] == "veh" else 3.0
        assert dd.target_speed[i] == min(max(d["target_speed"], 0.0), vmax)
        game, frame, role = dd.keyframe_id[i].rsplit(":", 2)
        assert dd.frames[i, -1] == int(frame) + 10 * int(dd.decision_index[i])


def test_the_first_window_is_the_recording_and_later_ones_follow_the_logged_targets(distilled):
    from harness.data import load_dataset
    from harness.distill import load_distill_dataset

    dd = load_distill_dataset(distilled[0])
    ds = load_dataset(DEMO / "data")
    states = ds.states()
    for i in np.flatnonzero(dd.decision_index == 0)[:20]:
        g = ds.index_of(dd.game_id[i])
        np.testing.assert_array_equal(dd.windows[i], states[ds.offsets[g] + dd.frames[i]])
    # a later decision's window starts with the earlier one's last 10 frames
    idx = {(k, int(d)): i for i, (k, d) in enumerate(zip(dd.keyframe_id, dd.decision_index,
                                                         strict=True))}
    n = 0
    for (k, d), i in idx.items():
        j = idx.get((k, d - 1))
        if j is not None:
            np.testing.assert_array_equal(dd.windows[i][:10], dd.windows[j][10:])
            n += 1
    assert n > 10


def test_wrong_data_and_unknown_agents_get_one_line_messages(run_dir, tmp_path):
    from harness.data import load_dataset, write_dataset

    ds = load_dataset(DEMO / "data")
    write_dataset(ds.subset(np.arange(len(ds) - 1)), tmp_path / "fewer")
    res = _cli("distill", "from-run", run_dir, "--agent", AGENT, "--out", tmp_path / "x",
               "--data", tmp_path / "fewer")
    assert res.exit_code == 2
    assert "the run was played on data" in res.output and "pass --data" in res.output
    assert "Traceback" not in res.output
    res = _cli("distill", "from-run", run_dir, "--agent", "mock-cautious/nope", "--out",
               tmp_path / "x", "--data", DEMO / "data")
    assert res.exit_code == 2 and "mock-cautious/base" in res.output


def test_train_evaluate_info_and_play(distilled, tmp_path):
    from harness.data import load_dataset
    from harness.game import random_conditions
    from harness.game.episode import GameBatch, pairing, play_sync
    from harness.norms.outcome_model import load_outcome_model
    from harness.openloop.rollout import keyframe_batch, play_keyframes
    from harness.openloop.session import make_predictor, prepare_data, select_keyframes
    from harness.policies import resolve

    out = tmp_path / "student"
    res = _cli("distill", "train", distilled[0], "--out", out, "--epochs", "3", "--threads", "1")
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())  # rich wraps lines
    assert "held-out" in text and "SYNTHETIC" in text
    res = _cli("distill", "evaluate", out, "--json", tmp_path / "m.json")
    assert res.exit_code == 0, res.output
    m = json.loads((tmp_path / "m.json").read_text())
    assert m["decisions"] == "held-out decisions of the training split"
    assert sum(map(sum, m["confusion"])) == m["n"] > 0
    info = json.loads(_cli("distill", "info", out).output)
    assert info["agent"] == AGENT and info["synthetic"] is True and info["source"] == "run"
    assert info["training"]["epochs"] == 3 and info["hashes"]["source_data"]
    assert info["run_id"]

    # the student plays: closed loop against the robot ...
    pol = resolve(f"student:{out}")
    c = random_conditions(np.random.default_rng(0), 30)
    b = GameBatch.from_initial(c["ped_x0"], c["veh_y0"], c["ped_v0"], c["veh_v0"])
    ep = play_sync(b, pairing(pol, resolve("robot-neutral"), 30))
    assert (ep.terminal_frame > 0).all()
    # ... and the open loop, at the run's keyframes, against the replayed recording
    ds = load_dataset(DEMO / "data")
    model = load_outcome_model()
    data = prepare_data(ds, model, cache=tmp_path / "cache")
    kfs = select_keyframes(ds, 12, 0, DEMO / "keyframes.csv")
    import asyncio

    results, decisions = asyncio.run(play_keyframes(data, keyframe_batch(kfs, ds.index_of), pol,
                                                    make_predictor(model)))
    assert len(results) == 12 and all(0 <= r.collision_probability <= 1 for r in results)
    assert {d.decision_index for d in decisions} <= {0, 1, 2, 3}
