"""The synthetic population: protocol structure, determinism, re-verification, calibration."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from harness.data import load_dataset, verify_dataset, write_dataset
from harness.game import ACC, DEC, HOLD
from harness.population import generate_population
from harness.population.calibrate import calibration_report, keyframe_candidates


@pytest.fixture(scope="module")
def pop4():
    return generate_population(seed=0, n_groups=4)


def test_protocol_structure(pop4):
    hh, hr = pop4.human_human, pop4.human_robot
    assert len(hh) == len(hr) == 4 * 108
    assert hh.synthetic and hr.synthetic
    ids = set(pop4.participants.tolist())
    assert ids == {f"H{g:02d}-{m}" for g in range(1, 5) for m in (1, 2, 3)}
    # every participant: 72 games against people (36 per role), 36 against the robot
    ped, veh = Counter(hh.meta["ped_player"].tolist()), Counter(hh.meta["veh_player"].tolist())
    for pid in ids:
        assert ped[pid] == 36 and veh[pid] == 36
    humans_hr = [p for p in (*hr.meta["ped_player"], *hr.meta["veh_player"])
                 if not p.startswith("robot-")]
    assert all(c == 36 for c in Counter(humans_hr).values()) and set(humans_hr) == ids
    robots = Counter(p for p in (*hr.meta["ped_player"], *hr.meta["veh_player"])
                     if p.startswith("robot-"))
    assert robots == {"robot-aggressive": 144, "robot-neutral": 144, "robot-yielding": 144}
    # the full factorial, each of the 108 conditions once per group
    for g in ("01", "02", "03", "04"):
        m = hh.meta["group"] == g
        cells = set(zip(hh.meta["pairing"][m], hh.meta["ped_player"][m],
                        hh.meta["position_condition"][m], hh.meta["speed_condition"][m],
                        hh.meta["orientation"][m], strict=True))
        assert len(cells) == 108
        assert sorted(int(t) for t in hh.meta["trial"][m]) == list(range(1, 109))
    # cohorts: consecutive quarters of the groups (Table S6)
    assert hh.meta["cohort"][hh.meta["group"] == "01"][0] == "M<30"
    assert hh.meta["cohort"][hh.meta["group"] == "04"][0] == "F>=30"


def test_deterministic_for_a_seed():
    a = generate_population(seed=7, n_groups=1)
    b = generate_population(seed=7, n_groups=1)
    c = generate_population(seed=8, n_groups=1)
    assert a.human_human.content_hash() == b.human_human.content_hash()
    assert a.human_robot.content_hash() == b.human_robot.content_hash()
    assert a.human_human.content_hash() != c.human_human.content_hash()


def test_games_reverify_exactly(pop4, tmp_path):
    for ds in (pop4.human_human, pop4.human_robot):
        rep = verify_dataset(ds)
        assert rep.ok, rep.mismatches[:3]
        # every game ends exactly at its last recorded frame
        sim = ds.simulate()
        np.testing.assert_array_equal(sim.terminal_frame, ds.n_frames - 1)
    out = write_dataset(pop4.human_human, tmp_path / "hh", info=pop4.human_human.info)
    info = json.loads((out / "dataset.json").read_text())
    assert info["synthetic"] is True and info["seed"] == 0 and info["generator"]
    back = load_dataset(out)
    assert back.synthetic
    assert back.content_hash() == pop4.human_human.content_hash()
    assert verify_dataset(back).ok


def test_people_press_in_bursts(pop4):
    hh = pop4.human_human
    for acts in (hh.ped_action, hh.veh_action):
        assert set(np.unique(acts).tolist()) <= {ACC, HOLD, DEC}
    kf = keyframe_candidates(hh)
    # hold -> acc, hold -> dec transitions and long hold runs exist for 1:1:1 sampling
    assert min(kf.values()) * 3 >= 6924 * len(hh) / 3456


def test_calibration_on_a_reduced_population(pop4):
    rep = calibration_report(pop4.human_human, pop4.human_robot, loose=True)
    assert rep.ok, [(t.name, t.value, t.bounds()) for t in rep.misses]
