"""Closed-loop matches (Methods 4.4): conditions, games as data, self-play."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from harness.closedloop.matches import initial_conditions, play_pairing
from harness.data.io import load_dataset, write_dataset
from harness.game import PED_FIRST
from harness.policies import resolve


def test_paper_conditions_cycle_table_s3_and_uniform_stays_in_range():
    ic = initial_conditions("paper", 18, 0)
    # Table S3: pedestrian-advantaged position = ped -14 m, veh -32 m; speed = 1.8 / 2.4 m/s
    assert (ic["ped_x0"][0], ic["veh_y0"][0], ic["ped_v0"][0], ic["veh_v0"][0]) == \
        (-14.0, -32.0, 1.8, 2.4)
    assert list(ic["ped_x0"][:9]) == list(ic["ped_x0"][9:])
    u = initial_conditions("uniform", 2000, 3)
    off = u["ped_x0"] + 15.0
    assert np.all(np.abs(off) <= 1.5) and np.allclose(u["veh_y0"], -30.0 - 2 * off)
    voff = u["ped_v0"] - 1.5
    assert np.all(np.abs(voff) <= 0.45) and np.allclose(u["veh_v0"], 3.0 - 2 * voff)
    with pytest.raises(ValueError, match="unknown initial conditions"):
        initial_conditions("random", 3, 0)


def test_games_are_written_in_the_data_format_and_verify(tmp_path):
    res = asyncio.run(play_pairing(resolve("proxy:H02-1"), resolve("robot-neutral"), 27,
                                   seed=5, conditions="paper"))
    ds = res.dataset()
    path = write_dataset(ds, tmp_path / "games")
    back = load_dataset(path)
    sim = back.simulate()
    np.testing.assert_array_equal(sim.outcome, res.episode.outcome)
    np.testing.assert_allclose(sim.ped_score, res.episode.ped_score)
    np.testing.assert_allclose(sim.veh_score, res.episode.veh_score)
    assert list(back.meta["ped_player"][:2]) == ["proxy:H02-1"] * 2
    assert back.synthetic


def test_hold_self_play_under_pedestrian_advantage_is_ped_first():
    # one player holds both slots; see tests/game/test_episode.py for the hand computation
    hold = resolve("hold")
    res = asyncio.run(play_pairing(hold, hold, 1, conditions="paper"))
    assert res.episode.outcome[0] == PED_FIRST and res.episode.terminal_frame[0] == 184
    s = res.summary()
    assert s["ped_score"] == 100.0 and s["veh_score"] == 50.0 and s["total_score"] == 150.0


class _TargetPlayer:
    """A target-speed player (as an LLM is) answering one fixed speed every 0.5 s: the
    fake server's constant model, 1.0 m/s, which no whole number of 0.05 s key presses from
    the paper's initial speeds reaches."""

    output, interval, needs_outcomes = "target", 10, False

    def __init__(self, speed: float) -> None:
        self.speed, self.name = speed, f"target-{speed}"

    def start(self, seats):
        self.n = len(seats)
        return self

    def act(self, obs):
        from harness.types import Choice

        return Choice(np.full(self.n, self.speed))


@pytest.mark.parametrize("seat", ["ped", "veh"])
def test_a_target_speed_players_games_replay_exactly_from_the_data(tmp_path, seat):
    # issue 30 item 4: the tracked speed lands exactly on the target; the key presses alone
    # overshoot it, so the written games used to replay as other games (or never end)
    robot, agent = resolve("robot-neutral"), _TargetPlayer(1.0)
    ped, veh = (agent, robot) if seat == "ped" else (robot, agent)
    res = asyncio.run(play_pairing(ped, veh, 18, seed=1, conditions="paper"))
    back = load_dataset(write_dataset(res.dataset(), tmp_path / "games"))
    sim = back.simulate()
    np.testing.assert_array_equal(sim.outcome, res.episode.outcome)
    np.testing.assert_array_equal(back.n_frames - 1, res.episode.terminal_frame)
    np.testing.assert_array_equal(sim.ped_score, res.episode.ped_score)
    np.testing.assert_array_equal(sim.veh_score, res.episode.veh_score)
    for i in range(len(back)):
        t = int(back.n_frames[i])
        np.testing.assert_array_equal(sim.states[i, :t], res.episode.states[i, :t])
    speeds = res.episode.states[:, :, 1 if seat == "ped" else 3]
    assert np.any(speeds == 1.0)  # the target was reached exactly: off the key-press grid


def test_a_failed_match_exits_1_and_leaves_nothing_behind(tmp_path, monkeypatch):
    # a play that fails after its games (the old replay failure of issue 30 item 4) is a
    # failed run, not a usage error, and leaves no empty directories behind
    from typer.testing import CliRunner

    from harness import exitcodes
    from harness.cli import app
    from harness.closedloop.matches import PairingResult

    def broken(self, *a, **k):
        raise ValueError("game 'g00000' has not ended within 112 frames")

    monkeypatch.setattr(PairingResult, "dataset", broken)
    out = tmp_path / "m"
    r = CliRunner().invoke(app, ["match", "robot-neutral", "hold", "--games", "1", "--out",
                                 str(out), "--quiet"])
    assert r.exit_code == exitcodes.FAILED, r.output
    assert "has not ended" in r.output
    assert not out.exists()
