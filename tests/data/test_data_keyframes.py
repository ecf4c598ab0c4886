"""Keyframe extraction, 1:1:1 sampling, the seeded interleaved order (Methods 4.2)."""

from __future__ import annotations

import random

import numpy as np
import pytest
from typer.testing import CliRunner

from harness.commands.data import app
from harness.data import (
    DataFormatError,
    Dataset,
    KeyframeShortageError,
    extract_candidates,
    keyframe_order,
    random_policy_dataset,
    read_keyframes,
    sample_keyframes,
    write_dataset,
    write_keyframes,
)
from harness.data.keyframes import max_balanced
from harness.game import ACC, DEC, HOLD

H, A, D = HOLD, ACC, DEC


def _ds(games: list[tuple[list[int], list[int]]]) -> Dataset:
    lens = [len(p) for p, _ in games]
    n = len(games)
    return Dataset(
        game_id=np.array([f"g{i}" for i in range(n)], dtype=object),
        ped_x0=np.full(n, -15.0), veh_y0=np.full(n, -30.0), ped_v0=np.full(n, 1.5),
        veh_v0=np.full(n, 3.0), offsets=np.concatenate([[0], np.cumsum(lens)]).astype(np.int64),
        ped_action=np.concatenate([p for p, _ in games]).astype(np.int8),
        veh_action=np.concatenate([v for _, v in games]).astype(np.int8),
    )


def _cands(ds, seed=0):
    c = extract_candidates(ds, seed)
    return sorted((kf.game_id, kf.frame, kf.role, kf.kind) for kf in c.keyframes())


def test_hand_example():
    ped = [H] * 5 + [A] * 3 + [H] * 25 + [D] * 2 + [H] * 21 + [A]  # 57 frames, last terminal
    veh = [A] * 4 + [H] * 52 + [D]  # frame-0 acc is not a transition; terminal dec ignored
    ds = _ds([(ped, veh)])
    got = _cands(ds)
    kinds = {(r, k): [f for g, f, rr, k2 in got if rr == r and k2 == k]
             for r in ("ped", "veh") for k in ("acc", "dec", "con")}
    assert kinds[("ped", "acc")] == [5]
    assert kinds[("ped", "dec")] == [33]
    # ped hold runs: 0-4 (5), 8-32 (25 -> eligible 28..32), 35-55 (21 -> only 55)
    assert len(kinds[("ped", "con")]) == 2
    assert 28 <= kinds[("ped", "con")][0] <= 32 and kinds[("ped", "con")][1] == 55
    assert kinds[("veh", "acc")] == [] and kinds[("veh", "dec")] == []
    # veh run 4..55 (52 frames): one frame, at least 20 frames into the run
    assert len(kinds[("veh", "con")]) == 1 and 24 <= kinds[("veh", "con")][0] <= 55


def test_terminal_frame_and_game_boundaries():
    # a run of 21 holds whose last is the terminal frame is only 20 long; the next game's
    # frame-0 acc does not follow the previous game's hold
    g1 = ([H] * 21, [H] * 21)
    g2 = ([A, H, A, H], [H, D, H, A])
    got = _cands(_ds([g1, g2]))
    assert got == [("g1", 1, "veh", "dec"), ("g1", 2, "ped", "acc")]


def test_no_transition_from_dec_to_acc():
    got = _cands(_ds([([H, D, A, A, H, A, H], [H] * 7)]))
    assert [x for x in got if x[2] == "ped"] == [("g0", 1, "ped", "dec"), ("g0", 5, "ped", "acc")]


def test_con_frames_have_20_hold_frames_before():
    ds = random_policy_dataset(200, seed=7)
    c = extract_candidates(ds, seed=1)
    for kf in c.keyframes():
        i = ds.index_of(kf.game_id)
        acts = (ds.ped_action if kf.role == "ped" else ds.veh_action)[ds.frames_of(i)]
        assert kf.frame < len(acts) - 1  # never the terminal frame
        if kf.kind == "con":
            assert kf.frame >= 20 and (acts[kf.frame - 20:kf.frame + 1] == HOLD).all()
        else:
            assert kf.frame >= 1 and acts[kf.frame - 1] == HOLD
            assert acts[kf.frame] == (ACC if kf.kind == "acc" else DEC)


@pytest.fixture(scope="module")
def pop():
    return random_policy_dataset(150, seed=11)


def test_sample_is_one_to_one_to_one(pop):
    for count in (300, 301, 302):
        kfs = sample_keyframes(pop, count, seed=0)
        n = {k: sum(kf.kind == k for kf in kfs) for k in ("acc", "dec", "con")}
        assert sum(n.values()) == count
        assert max(n.values()) - min(n.values()) <= 1
        assert len({kf.id for kf in kfs}) == count  # stable unique ids
    kfs = sample_keyframes(pop, 300, seed=0)
    assert [kf.kind for kf in kfs[:6]] == ["acc", "dec", "con"] * 2
    assert kfs[0].id == f"{kfs[0].game_id}:{kfs[0].frame}:{kfs[0].role}"


def test_determinism_and_prefix(pop):
    a = sample_keyframes(pop, 240, seed=3)
    b = sample_keyframes(pop, 240, seed=3)
    assert a == b
    assert sample_keyframes(pop, 240, seed=4) != a
    small = sample_keyframes(pop, 30, seed=3)
    assert small == a[:30]  # a small run is a prefix of a full one
    for m in range(1, len(a) + 1):
        n = [sum(kf.kind == k for kf in a[:m]) for k in ("acc", "dec", "con")]
        assert max(n) - min(n) <= 1


def test_keyframe_order_depends_only_on_the_set_and_seed(pop):
    kfs = sample_keyframes(pop, 90, seed=0)
    shuffled = kfs[:]
    random.Random(1).shuffle(shuffled)
    assert keyframe_order(shuffled, seed=5) == keyframe_order(kfs, seed=5)
    assert sorted(kf.id for kf in keyframe_order(kfs, 5)) == sorted(kf.id for kf in kfs)


def test_shortage(pop):
    c = extract_candidates(pop, 0)
    avail = max_balanced(c.counts())
    with pytest.raises(KeyframeShortageError) as err:
        sample_keyframes(c, 6924, seed=0)
    assert err.value.available == avail and "at most" in str(err.value)
    kfs = sample_keyframes(c, 6924, seed=0, allow_fewer=True)
    assert len(kfs) == avail
    assert max_balanced({"acc": 5, "dec": 3, "con": 9}) == 11
    assert max_balanced({"acc": 3, "dec": 3, "con": 3}) == 9


def test_write_read_and_cli(tmp_path, pop):
    kfs = sample_keyframes(pop, 60, seed=2)
    f = write_keyframes(kfs, tmp_path / "kf.csv")
    assert f.read_text().splitlines()[0] == "game_id,frame,role,kind,keyframe_id"
    assert read_keyframes(f, pop) == kfs
    d = write_dataset(pop, tmp_path / "pop", include_states=False)
    r = CliRunner().invoke(app, ["keyframes", str(d), "--count", "60", "--seed", "2",
                                 "--out", str(tmp_path / "cli.csv")])
    assert r.exit_code == 0, r.output
    assert read_keyframes(tmp_path / "cli.csv") == kfs
    r = CliRunner().invoke(app, ["keyframes", str(d), "--count", "100000",
                                 "--out", str(tmp_path / "x.csv")])
    assert r.exit_code == 1 and "allow-fewer" in r.output
    r = CliRunner().invoke(app, ["keyframes", str(d), "--count", "100000", "--allow-fewer",
                                 "--out", str(tmp_path / "x.csv")])
    assert r.exit_code == 0


def test_read_keyframes_validates(tmp_path, pop):
    f = tmp_path / "bad.csv"
    f.write_text("game_id,frame,role,kind\ng00000,3,ped,acc\ng00000,4,cyclist,acc\n")
    with pytest.raises(DataFormatError, match=r"bad\.csv:3: column 'role'"):
        read_keyframes(f)
    f.write_text("game_id,frame,role,kind\ng00000,99999,ped,acc\n")
    with pytest.raises(DataFormatError, match=r"bad\.csv:2: column 'frame'"):
        read_keyframes(f, pop)
    f.write_text("game_id,frame,role\n")
    with pytest.raises(DataFormatError, match="column 'kind'"):
        read_keyframes(f)
