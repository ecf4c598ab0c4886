"""The experiments' schedules (Methods 4.1, 4.4) and a live game driven without a browser."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from web_helpers import run_async

from harness.data import load_dataset, verify_dataset
from harness.game import ACC, DEC, HOLD, simulate_actions
from harness.web.live import GameSpec, Timing, key_action, play_live
from harness.web.protocol import human_ai_trials, human_human_trials, parse_agents
from harness.web.recorder import DataRecorder


def test_human_human_schedule_is_the_full_factorial_in_six_blocks():
    trials = human_human_trials(group=3, seed=7)
    assert len(trials) == 108
    assert Counter(t.block for t in trials) == {b: 18 for b in range(1, 7)}
    cells = Counter()
    robots = Counter()
    for t in trials:
        hh, hr = t.games
        assert hh.opponent is None and hr.opponent.startswith("robot-")
        # every trial: the pair plays each other, the third member plays the robot
        members = set(hh.people.values()) | set(hr.people.values())
        assert members == {1, 2, 3} and len(hh.people) == 2 and len(hr.people) == 1
        pair = tuple(sorted(hh.people.values()))
        ped_first_of_pair = hh.people["ped"] == pair[0]
        # role level 0: the pair's first member and the solo member are pedestrians
        assert ped_first_of_pair == ("ped" in hr.people)
        cells[(pair, ped_first_of_pair, hh.position, hh.speed, hh.orientation)] += 1
        robots[(pair, ped_first_of_pair, hr.extra["robot_type"])] += 1
        assert hh.game_id == f"H-g03-t{t.number:03d}-hh"
    assert len(cells) == 108 and set(cells.values()) == {1}
    assert set(robots.values()) == {6}  # 6 of each type per pairing x role cell
    assert human_human_trials(3, 7)[5] == trials[5]  # stable: a session can resume
    assert [t.games[0].position for t in human_human_trials(4, 7)] != \
        [t.games[0].position for t in trials]


def test_human_ai_schedule_each_condition_once_per_participant():
    agents = parse_agents("robot-aggressive,robot-neutral,robot-yielding,hold")
    assert agents == {"base": "robot-aggressive", "scot": "robot-neutral",
                      "ra": "robot-yielding", "hsn": "hold"}
    trials = human_ai_trials(group=2, seed=0, agents=agents)
    assert len(trials) == 72
    assert Counter(t.block for t in trials) == {b: 12 for b in range(1, 7)}
    for m in (1, 2, 3):
        seen = [(g.extra["agent_strategy"], *g.people, g.position, g.speed)
                for t in trials for g in t.games if m in g.people.values()]
        assert len(seen) == 72 and len(set(seen)) == 72
    orders = [[t.games[m].extra["agent_strategy"] for t in trials] for m in range(3)]
    assert orders[0] != orders[1]  # each participant has their own order
    with pytest.raises(ValueError, match="four"):
        parse_agents("a,b")


class Scripted:
    """A person whose key state follows a script of (frame -> acc, dec)."""

    def __init__(self, pid, script):
        self.pid, self.script, self.seq = pid, script, 0
        self.frame = 0
        self.screens = []
        self.frames = []

    def action(self):
        acc, dec = self.script(self.frame)
        return key_action(acc, dec)

    def send(self, msg):
        if msg.get("t") == "frame":
            self.frame = msg["f"]
            self.frames.append(msg)

    def show(self, screen):
        self.screens.append(screen)


def test_key_states_become_the_frames_inputs():
    assert key_action(True, False) == ACC and key_action(False, True) == DEC
    assert key_action(False, False) == HOLD and key_action(True, True) == HOLD


def test_a_live_game_records_what_the_physics_says(tmp_path):
    from harness.policies import resolve

    person = Scripted("H01-1", lambda f: (10 <= f < 30, 60 <= f < 70))
    spec = GameSpec("live-1", (-15.0, -30.0, 1.5, 3.0), {"ped": person},
                    resolve("robot-neutral"), "robot-neutral", meta={"mode": "test"})
    out = run_async(play_live(spec, Timing(speed=20.0, countdown_s=0.0, feedback_s=0.0)))
    rec = out.record
    # the person's inputs are the key states of the frames
    acts = rec.ped_action[:-1]
    assert (acts[10:30] == ACC).all() and (acts[:10] == HOLD).all()
    assert (acts[60:70] == DEC).all() or len(acts) <= 60
    # the frames the page was sent are the recorded states
    sent = np.array([m["s"] for m in person.frames])
    assert np.abs(sent - rec.states[1:]).max() < 1e-6
    # an independent re-simulation of the recorded inputs gives the same end and scores
    sim = simulate_actions([-15.0], [-30.0], [1.5], [3.0], rec.ped_action[None, :-1],
                           rec.veh_action[None, :-1])
    assert int(sim.terminal_frame[0]) == len(rec.states) - 1
    assert sim.ped_score[0] == pytest.approx(out.ped_score)
    fb = person.screens[-1]["feedback"]
    assert fb["score"] == pytest.approx(out.ped_score, abs=0.01)
    r = DataRecorder(tmp_path / "d")
    r.append(rec)
    assert verify_dataset(load_dataset(tmp_path / "d")).mismatches == []


def test_a_human_ai_session_runs_and_records_without_a_browser(tmp_path):
    """Three participants (pages simulated by their server-side Person), two trials of the
    human-AI schedule, each member against their own agent: three games per trial."""
    from harness.web.modes import PlayContext
    from harness.web.people import Hub
    from harness.web.protocol import ProtocolMode, Trial

    agents = parse_agents("robot-aggressive,robot-neutral,robot-yielding,hold")
    real = human_ai_trials(group=2, seed=5, agents=agents)[:2]
    trials = [Trial(t.number, k + 1, t.games) for k, t in enumerate(real)]

    async def session():
        ctx = PlayContext(DataRecorder(tmp_path / "d"),
                          Timing(speed=50.0, countdown_s=0.0, feedback_s=0.0, break_s=0.0),
                          session="t")
        mode = ProtocolMode(ctx, "human-ai", 2, agents=agents, practice=1, trials=trials)
        hub = Hub()
        people = []
        for m in (1, 2, 3):
            p, _ = hub.get_or_create(None)
            p.attach()
            mode.on_connect(p, True)
            mode.on_message(p, {"t": "register", "member": m, "gender": "F",
                                "age_group": ">=30", "consent": True})
            people.append(p)
        assert people[0].screen["screen"] == "wait"
        import asyncio

        for _ in range(50):
            await asyncio.sleep(0.01)
            if all(p.screen.get("screen") == "instructions" for p in people):
                break
        for p in people:
            mode.on_message(p, {"t": "ready"})
        await asyncio.wait_for(mode.runner, 60)
        return mode, people

    mode, people = run_async(session())
    assert mode.finished and all(p.screen["screen"] == "done" for p in people)
    ds = load_dataset(tmp_path / "d")
    assert sorted(ds.game_id) == sorted(g.game_id for t in trials for g in t.games)
    assert verify_dataset(ds).mismatches == []
    assert set(ds.meta["opponent"]) == {"agent"}
    for i in range(len(ds)):
        pid = {ds.meta["ped_player"][i], ds.meta["veh_player"][i]} & {"C02-1", "C02-2", "C02-3"}
        agent = ({ds.meta["ped_player"][i], ds.meta["veh_player"][i]} - pid).pop()
        assert len(pid) == 1 and agents[ds.meta["agent_strategy"][i]] == agent
    assert people[0].screen["games"] == 2  # practice games are not recorded
