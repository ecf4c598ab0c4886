"""The recorder: games appended as they end, a crash repaired from the journal, the result a
valid human data set that re-simulates exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from harness.data import load_dataset, verify_dataset
from harness.data.summary import game_table
from harness.game import ACC, DEC, HOLD, BatchGame, factorial_condition
from harness.web.recorder import DataRecorder, GameRecord


def _game(gid: str, seed: int) -> GameRecord:
    """A game played with random key states in the simulator, recorded like the server does."""
    rng = np.random.default_rng(seed)
    c = factorial_condition("balanced", "vehicle-advantaged")
    g = BatchGame([c.ped_x0], [c.veh_y0], [c.ped_v0], [c.veh_v0], record=True)
    pa, va = [], []
    while not g.done:
        a = rng.choice([ACC, HOLD, DEC], p=[0.4, 0.4, 0.2])
        b = rng.choice([ACC, HOLD, DEC], p=[0.3, 0.5, 0.2])
        pa.append(a)
        va.append(b)
        g.step(np.array([a]), np.array([b]))
    pa.append(ACC)  # the terminal frame's (never applied) key state
    va.append(HOLD)
    ps, vs = g.scores()
    from harness.game.scoring import OUTCOME_NAMES
    return GameRecord(gid, (c.ped_x0, c.veh_y0, c.ped_v0, c.veh_v0), np.array(pa, np.int8),
                      np.array(va, np.int8), g.trajectory()[:, 0],
                      {"outcome": OUTCOME_NAMES[int(g.outcome[0])], "ped_score": f"{ps[0]:.6f}",
                       "veh_score": f"{vs[0]:.6f}", "ped_player": "H01-1",
                       "veh_player": "robot-neutral", "mode": "solo"})


def test_appended_games_form_a_valid_human_dataset(tmp_path):
    rec = DataRecorder(tmp_path / "d")
    games = [_game(f"g{i}", i) for i in range(3)]
    for g in games:
        rec.append(g)
    ds = load_dataset(tmp_path / "d")
    assert ds.synthetic is False and len(ds) == 3
    rep = verify_dataset(ds)
    assert rep.mismatches == [] and "ped_score" in rep.checked and "ped_x" in rep.checked
    tab = game_table(ds)
    for i, g in enumerate(games):
        assert tab.ped_score[i] == pytest.approx(float(g.meta["ped_score"]), abs=1e-6)
        # the terminal frame's input is written as hold (docs/data-format.md)
        assert ds.ped_action[ds.frames_of(i)][-1] == HOLD
        assert len(g.states) == ds.n_frames[i]
    assert json.loads((tmp_path / "d" / "dataset.json").read_text())["synthetic"] is False


def test_a_crash_mid_append_loses_nothing_that_reached_the_journal(tmp_path):
    d = tmp_path / "d"
    rec = DataRecorder(d)
    rec.append(_game("a", 1))
    rec.append(_game("b", 2))
    # a crash after the journal entry of b, in the middle of its frames.csv append:
    frames = (d / "frames.csv").read_text()
    (d / "frames.csv").write_text(frames[: len(frames) - 40])
    games = (d / "games.csv").read_text().splitlines(keepends=True)
    (d / "games.csv").write_text("".join(games[:-1]))
    with pytest.raises(ValueError):
        load_dataset(d)
    rec.close()  # the crashed server is gone (the OS would release its lock)
    DataRecorder(d).close()  # the next start repairs from the journal
    ds = load_dataset(d)
    assert list(ds.game_id) == ["a", "b"]
    assert verify_dataset(ds).mismatches == []


def test_refuses_foreign_data_and_duplicate_games(tmp_path):
    from harness.data import random_policy_dataset, write_dataset

    write_dataset(random_policy_dataset(2), tmp_path / "synth")
    with pytest.raises(ValueError, match="did not record"):
        DataRecorder(tmp_path / "synth")
    rec = DataRecorder(tmp_path / "d")
    rec.append(_game("a", 1))
    with pytest.raises(ValueError, match="already recorded"):
        rec.append(_game("a", 3))


def test_participants_are_kept_across_restarts(tmp_path):
    rec = DataRecorder(tmp_path / "d")
    rec.register({"participant_id": "H01-1", "gender": "F", "age_group": "<30", "group": 1})
    rec.register({"participant_id": "H01-2", "gender": "M", "age_group": ">=30", "group": 1})
    rec.close()
    again = DataRecorder(tmp_path / "d")
    assert again.participants["H01-2"]["age_group"] == ">=30"
    assert set(again.participants) == {"H01-1", "H01-2"}


def test_registering_again_keeps_the_first_consent_time(tmp_path):
    rec = DataRecorder(tmp_path / "d")
    rec.register({"participant_id": "H01-1", "gender": "F", "age_group": "<30",
                  "consented_at": "2026-12-18T09:00:00+0000"})
    rec.register({"participant_id": "H01-1", "gender": "F", "age_group": "<30",
                  "consented_at": "2026-12-18T09:30:00+0000"})  # a new page, same person
    assert rec.participants["H01-1"]["consented_at"] == "2026-12-18T09:00:00+0000"
    rec.close()
    again = DataRecorder(tmp_path / "d")
    assert again.participants["H01-1"]["consented_at"] == "2026-12-18T09:00:00+0000"
    again.close()


def test_the_pairing_and_the_abandoned_flag_reach_games_csv(tmp_path):
    g = _game("hh", 5)
    g.meta.update({"pairing": "2", "abandoned": "1", "disconnected_frames": "17"})
    with DataRecorder(tmp_path / "d") as rec:
        rec.append(g)
    ds = load_dataset(tmp_path / "d")
    assert ds.meta["pairing"][0] == "2" and ds.meta["abandoned"][0] == "1"
    assert ds.meta["disconnected_frames"][0] == "17"
