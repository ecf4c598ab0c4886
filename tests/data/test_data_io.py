"""Loader and writer of the data format (docs/data-format.md)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from data_helpers import FRAMES, GAMES, write_dir

from harness.data import (
    DataFormatError,
    load_dataset,
    random_policy_dataset,
    write_dataset,
)
from harness.game import ACC, DEC, HOLD


def test_load_tiny(tiny_dir):
    ds = load_dataset(tiny_dir)
    assert ds.game_id.tolist() == ["a", "b"]
    assert ds.offsets.tolist() == [0, 3, 5]
    assert ds.ped_action.tolist() == [HOLD, ACC, HOLD, HOLD, HOLD]
    assert ds.veh_action.tolist() == [HOLD, HOLD, DEC, HOLD, ACC]
    assert ds.ped_x0.tolist() == [-15.0, -14.0]
    assert ds.meta["note"].tolist() == ["first", "second"]  # extra columns are kept
    assert ds.meta["position_condition"].tolist() == ["balanced", "pedestrian-advantaged"]
    assert ds.recorded == {}
    assert ds.name == "tiny" and ds.synthetic is False  # no dataset.json


def test_frames_may_come_in_any_game_order(tmp_path):
    frames = "game_id,frame,ped_action,veh_action\nb,0,hold,hold\nb,1,hold,acc\n" \
             "a,0,hold,hold\na,1,acc,hold\na,2,hold,dec\n"
    ds = load_dataset(write_dir(tmp_path / "d", frames=frames))
    assert ds.offsets.tolist() == [0, 3, 5]
    assert ds.veh_action.tolist() == [HOLD, HOLD, DEC, HOLD, ACC]


def test_dataset_json(tmp_path):
    d = write_dir(tmp_path / "d", info=json.dumps(
        {"name": "synthetic-v1", "synthetic": True, "generator": "x", "seed": 3}))
    ds = load_dataset(d)
    assert ds.name == "synthetic-v1" and ds.synthetic is True
    assert ds.info == {"generator": "x", "seed": 3}


def test_round_trip(tmp_path):
    ds = random_policy_dataset(40, seed=3)
    ds.meta["trial"] = np.array([str(i) for i in range(40)], dtype=object)
    ds.meta["comment"] = np.array(['has, comma "q"'] + [""] * 39, dtype=object)
    write_dataset(ds, tmp_path / "rt", info={"description": "round trip", "seed": 3})
    back = load_dataset(tmp_path / "rt")
    assert back.name == ds.name and back.synthetic is True
    assert back.info["description"] == "round trip"
    assert back.game_id.tolist() == ds.game_id.tolist()
    for k in ("ped_x0", "veh_y0", "ped_v0", "veh_v0", "offsets", "ped_action", "veh_action"):
        assert np.array_equal(getattr(back, k), getattr(ds, k)), k
    assert {k: v.tolist() for k, v in back.meta.items()} == \
        {k: v.tolist() for k, v in ds.meta.items()}
    st = ds.states()
    for j, c in enumerate(("ped_x", "ped_v", "veh_y", "veh_v")):
        np.testing.assert_allclose(back.recorded[c], st[:, j], atol=5e-7)
    assert back.content_hash() == ds.content_hash()
    # without states
    write_dataset(ds, tmp_path / "ns", include_states=False)
    assert load_dataset(tmp_path / "ns").recorded == {}
    assert (tmp_path / "ns" / "frames.csv").read_text().splitlines()[0] == \
        "game_id,frame,ped_action,veh_action"


def test_loading_writes_nothing(tmp_path):
    ds = random_policy_dataset(20, seed=1)
    d = write_dataset(ds, tmp_path / "c")
    before = sorted((p.name, p.stat().st_mtime_ns) for p in d.iterdir())
    d.chmod(0o555)  # a read-only data directory loads the same
    try:
        a = load_dataset(d)
        b = load_dataset(d, cache=True)  # the old keyword is accepted and ignored
    finally:
        d.chmod(0o755)
    assert a.content_hash() == b.content_hash() == ds.content_hash()
    assert sorted((p.name, p.stat().st_mtime_ns) for p in d.iterdir()) == before


# --- errors: file, line and column of the first problem -----------------------------------------

G_HEAD = "game_id,ped_x0,veh_y0,ped_v0,veh_v0,position_condition,note\n"
F_HEAD = "game_id,frame,ped_action,veh_action\n"


@pytest.mark.parametrize(
    "games,frames,where,what",
    [
        (GAMES, F_HEAD + "a,0,hold,hold\na,1,fast,hold\na,2,hold,dec\nb,0,hold,hold\n",
         "frames.csv:3: column 'ped_action'", "unknown action 'fast'"),
        (GAMES, F_HEAD + "a,0,hold,hold\na,1,acc,\na,2,hold,dec\nb,0,hold,hold\n",
         "frames.csv:3: column 'veh_action'", "empty required value"),
        (GAMES, F_HEAD + "a,0,hold,hold\na,1,acc,hold\na,3,hold,dec\nb,0,hold,hold\n",
         "frames.csv:4: column 'frame'", "gap in frames of game 'a': expected frame 2, got 3"),
        (GAMES, F_HEAD + "a,1,hold,hold\na,2,acc,hold\nb,0,hold,hold\n",
         "frames.csv:2: column 'frame'", "must start at 0, got 1"),
        (GAMES, F_HEAD + "a,0,hold,hold\na,1,acc,hold\na,1,hold,dec\nb,0,hold,hold\n",
         "frames.csv:4: column 'frame'", "out of order or repeated"),
        (GAMES, F_HEAD + "a,0,hold,hold\na,1.5,acc,hold\nb,0,hold,hold\n",
         "frames.csv:3: column 'frame'", "not an integer: '1.5'"),
        (GAMES, F_HEAD + "a,0,hold,hold\nzz,0,acc,hold\nb,0,hold,hold\n",
         "frames.csv:3: column 'game_id'", "unknown game_id 'zz'"),
        (GAMES, F_HEAD + "a,0,hold,hold\nb,0,hold,hold\na,1,acc,hold\n",
         "frames.csv:4: column 'game_id'", "not contiguous"),
        (GAMES, F_HEAD + "a,0,hold,hold\na,1,acc,hold\n",
         "games.csv:3: column 'game_id'", "game 'b' has no frames"),
        (G_HEAD + "a,-15,-30,1.5,3,,\na,-14,-32,1.8,2.4,,\n", FRAMES,
         "games.csv:3: column 'game_id'", "duplicate game_id 'a' (first on line 2)"),
        (G_HEAD + "a,-15,-30,1.5,3,,\nb,-14,abc,1.8,2.4,,\n", FRAMES,
         "games.csv:3: column 'veh_y0'", "not a number: 'abc'"),
        (G_HEAD + "a,-15,-30,,3,,\nb,-14,-32,1.8,2.4,,\n", FRAMES,
         "games.csv:2: column 'ped_v0'", "empty required value"),
        (G_HEAD + "a,-15,-30,nan,3,,\nb,-14,-32,1.8,2.4,,\n", FRAMES,
         "games.csv:2: column 'ped_v0'", "not a finite number"),
        ("game_id,ped_x0,veh_y0,ped_v0\na,-15,-30,1.5\nb,-14,-32,1.8\n", FRAMES,
         "games.csv:1: column 'veh_v0'", "missing required column"),
        (GAMES, "game_id,frame,ped_action\na,0,hold\n",
         "frames.csv:1: column 'veh_action'", "missing required column"),
        (G_HEAD + "a,-15,-30,1.5,3,,\nb,-14,-32,1.8,2.4\n", FRAMES,
         "games.csv:3", "expected 7 fields, got 5"),
        (GAMES, F_HEAD + "a,0,hold,hold\n\na,1,acc,hold\nb,0,hold,hold\n",
         "frames.csv:3", "expected 4 fields, got 0"),
        (GAMES, "game_id,frame,ped_action,veh_action,ped_x\na,0,hold,hold,-15\n"
         "a,1,acc,hold,x\nb,0,hold,hold,-14\n", "frames.csv:3: column 'ped_x'",
         "not a number: 'x'"),
        (GAMES, "game_id,frame,frame,ped_action,veh_action\n",
         "frames.csv:1: column 'frame'", "duplicate column"),
    ],
)
def test_loader_errors(tmp_path, games, frames, where, what):
    d = write_dir(tmp_path / "bad", games=games, frames=frames)
    with pytest.raises(DataFormatError) as err:
        load_dataset(d)
    msg = str(err.value)
    assert msg.startswith(str(d / where.split(":")[0])), msg
    assert where in msg, msg
    assert what in msg, msg
    assert isinstance(err.value, ValueError)
    assert err.value.line == int(where.split(":")[1])


def test_quoted_fields_keep_line_numbers(tmp_path):
    games = G_HEAD + 'a,-15,-30,1.5,3,,"multi\nline"\nb,-14,-32,oops,2.4,,\n'
    d = write_dir(tmp_path / "q", games=games)
    with pytest.raises(DataFormatError, match=r"games\.csv:4: column 'ped_v0'"):
        load_dataset(d)


def test_missing_files_and_bad_json(tmp_path):
    with pytest.raises(DataFormatError, match="not a directory"):
        load_dataset(tmp_path / "nowhere")
    d = tmp_path / "only_games"
    d.mkdir()
    (d / "games.csv").write_text(GAMES)
    with pytest.raises(DataFormatError, match=r"frames\.csv: file not found"):
        load_dataset(d)
    d = write_dir(tmp_path / "j", info='{"synthetic": "yes"}')
    with pytest.raises(DataFormatError, match=r"dataset\.json: column 'synthetic'"):
        load_dataset(d)


def test_numbers_are_bit_identical_to_float(tmp_path):
    """The vectorised reader gives exactly float() / int() of each field, whatever its form."""
    rng = np.random.default_rng(4)
    n = 400
    values = rng.normal(0, 20, n) * 10.0 ** rng.integers(-3, 3, n)
    texts = []
    for i, v in enumerate(values):
        form = i % 10
        if form < 5:
            texts.append(f"{v:.{i % 9}f}")  # plain decimals, 0..8 digits after the point
        elif form == 5:
            texts.append(f"{v:.17g}")  # exponents sometimes
        elif form == 6:
            texts.append(repr(float(v)))  # shortest round trip
        elif form == 7:
            texts.append(f" {v:.3f} ")  # spaces: float() accepts them
        elif form == 8:
            texts.append(f"{abs(v):.15f}")  # many digits (beyond 2**53 for large values)
        else:
            texts.append(f"+{abs(v):.2f}" if v > 0 else f"-0.{i:06d}")
    ped_x = [f"-{i % 7}.{i:012d}" for i in range(n)]  # 13 digits: exact path
    frames = "game_id,frame,ped_action,veh_action,ped_x,ped_v\n" + "".join(
        f"g{i},0{'' if i % 3 else '0'},hold,hold,{ped_x[i]},{texts[i]}\n" for i in range(n))
    games = "game_id,ped_x0,veh_y0,ped_v0,veh_v0\n" + "".join(f"g{i},-15,-30,1.5,3\n" for i in range(n))
    d = write_dir(tmp_path / "num", games=games, frames=frames)
    from harness.data.frames_csv import read_frames

    cols = read_frames(d / "frames.csv", ("game_id", "frame", "ped_action", "veh_action"),
                       ("ped_x", "ped_v"), {f"g{i}": i for i in range(n)}, "games.csv")
    got_v = cols.recorded["ped_v"]
    assert [float(t) for t in texts] == got_v.tolist()
    assert np.array_equal(np.signbit([float(t) for t in texts]), np.signbit(got_v))  # -0.0 too
    assert [float(t) for t in ped_x] == cols.recorded["ped_x"].tolist()
    assert cols.frame.tolist() == [0] * n
