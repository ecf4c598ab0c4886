"""Behavioural-cloning decisions from recorded games: decision points, targets, categories."""

from __future__ import annotations

import numpy as np
import pytest

from harness.data import dataset_from_actions, extract_candidates, random_policy_dataset
from harness.distill import DistillDataError, dataset_from_data, parse_categories
from harness.game import ACC, DEC, category_codes, category_names


def _scripted():
    """Two games with hand-written presses (balanced start, Table S3)."""
    t = 600
    pa = np.zeros((2, t), np.int8)
    va = np.zeros((2, t), np.int8)
    pa[0, 25:35] = ACC  # ped: hold 25 frames, accelerate 10, hold
    va[0, 40:44] = DEC  # veh: brake 4 frames at 2 s
    pa[1, 30:32] = DEC  # game 2: the pedestrian taps the brake
    va[1, 60:80] = ACC
    return dataset_from_actions([-15.0] * 2, [-30.0] * 2, [1.5] * 2, [3.0] * 2, pa, va,
                                name="scripted", synthetic=True)


def _speed_from_presses(actions, v0, a_acc, a_dec, vmax, upto):
    """Speed at frame ``upto`` from the presses of frames < upto (Table S2 kinematics)."""
    v = v0
    for a in actions[:upto]:
        v = min(v + a_acc * 0.05, vmax) if a == ACC else max(v - a_dec * 0.05, 0.0) if a == DEC \
            else v
    return v


def test_targets_are_the_speed_one_second_later():
    ds = _scripted()
    dd = dataset_from_data(ds)
    cands = extract_candidates(ds, 0)
    assert len(dd) == len(cands)  # every keyframe candidate is a decision
    term = ds.n_frames - 1
    for i in range(len(dd)):
        g = ds.index_of(dd.game_id[i])
        f = int(dd.frames[i, -1])
        veh = bool(dd.role_is_veh[i])
        acts = ds.veh_action if veh else ds.ped_action
        acts = acts[ds.offsets[g]:ds.offsets[g + 1]]
        args = (3.0, 3.0, 6.0, 6.0) if veh else (1.5, 1.5, 3.0, 3.0)
        v0, a_acc, a_dec, vmax = args
        assert dd.current_speed[i] == pytest.approx(
            _speed_from_presses(acts, v0, a_acc, a_dec, vmax, f), abs=1e-9)
        assert dd.target_speed[i] == pytest.approx(
            _speed_from_presses(acts, v0, a_acc, a_dec, vmax, min(f + 20, term[g])), abs=1e-9)
    # the pedestrian's acceleration keyframe of game 1: 10 frames of +1.5 m/s^2 -> +0.75 m/s
    k = list(dd.keyframe_id).index(f"{ds.game_id[0]}:25:ped")
    assert dd.kind[k] == "acc"
    assert dd.target_speed[k] - dd.current_speed[k] == pytest.approx(0.75)
    label, r = dd.targets()
    assert label[k] == 1 and r[k] == pytest.approx(0.25)  # Acc, 0.75 / v_max 3
    # the 2-frame tap (0.3 m/s = 0.1 v_max) is a Dec decision
    k2 = list(dd.keyframe_id).index(f"{ds.game_id[1]}:30:ped")
    assert label[k2] == 2 and r[k2] == pytest.approx(-0.1)


def test_windows_are_the_recorded_frames_left_padded():
    ds = _scripted()
    dd = dataset_from_data(ds)
    states = ds.states()
    for i in range(len(dd)):
        g = ds.index_of(dd.game_id[i])
        f = int(dd.frames[i, -1])
        want = [max(j, 0) for j in range(f - 19, f + 1)]
        assert dd.frames[i].tolist() == want
        np.testing.assert_array_equal(dd.windows[i], states[ds.offsets[g] + np.array(want)])


def test_category_subsets_are_nested_and_labelled():
    ds = random_policy_dataset(120, seed=2)
    sim = ds.simulate()
    cat = category_names(category_codes(sim.outcome, sim.ped_score, sim.veh_score))
    by_game = dict(zip(ds.game_id.tolist(), cat.tolist(), strict=True))
    sets = {}
    for spec in ("C1-C2", "C1-C4", "C1-C6", "all"):
        try:
            dd = dataset_from_data(ds, spec)
        except DistillDataError:
            sets[spec] = set()
            continue
        allowed = {"all": None, "C1-C2": 2, "C1-C4": 4, "C1-C6": 6}[spec]
        for gid, c in zip(dd.game_id, dd.category, strict=True):
            assert c == by_game[gid]
            if allowed is not None:
                assert int(c[1:]) <= allowed
        sets[spec] = set(dd.keyframe_id.tolist())
        assert dd.meta["categories"] == spec and dd.meta["synthetic"] is True
    assert sets["C1-C2"] <= sets["C1-C4"] <= sets["C1-C6"] <= sets["all"]
    assert len(sets["all"]) > len(sets["C1-C6"])


def test_category_selection_parsing_and_empty_selection():
    assert parse_categories("all") == ("all", None)
    assert parse_categories("c1-c4") == ("C1-C4", (0, 1, 2, 3))
    assert parse_categories("H1-6") == ("C1-C6", tuple(range(6)))
    assert parse_categories("C7") == ("C7", (6,))
    for bad in ("C0-C2", "C4-C2", "good"):
        with pytest.raises(ValueError, match="--categories"):
            parse_categories(bad)
    ds = _scripted()
    sim = ds.simulate()
    have = set(category_codes(sim.outcome, sim.ped_score, sim.veh_score).tolist())
    missing = next(c for c in range(7) if c not in have)
    with pytest.raises(DistillDataError, match=f"no game in C{missing + 1}"):
        dataset_from_data(ds, f"C{missing + 1}")
