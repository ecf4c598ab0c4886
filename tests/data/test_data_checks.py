"""Bad bytes and out-of-range values are refused on load, naming file, line and column."""

from __future__ import annotations

import numpy as np
import pytest
from data_helpers import FRAMES, GAMES, write_dir
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from harness.commands.data import app
from harness.data import DataFormatError, load_dataset, random_policy_dataset, write_dataset
from harness.game import DEFAULT_CONFIG, GameConfig

G_HEAD = "game_id,ped_x0,veh_y0,ped_v0,veh_v0\n"
F_HEAD = "game_id,frame,ped_action,veh_action\n"
S_HEAD = "game_id,frame,ped_action,veh_action,ped_x,ped_v,veh_y,veh_v\n"
TWO_GAMES = G_HEAD + "a,-15,-30,1.5,3\nb,-14,-32,1.8,2.4\n"


def refused(d, where: str, what: str, **kw) -> DataFormatError:
    with pytest.raises(DataFormatError) as err:
        load_dataset(d, **kw)
    msg = str(err.value)
    assert where in msg and what in msg, msg
    assert "\n" not in msg
    return err.value


# --- bytes that are not UTF-8 text --------------------------------------------------------------


def test_latin1_and_binary_bytes_name_file_and_line(tmp_path):
    d = write_dir(tmp_path / "l1")
    (d / "frames.csv").write_bytes(FRAMES.encode() + "j\xf6rg,0,hold,hold\n".encode("latin-1"))
    err = refused(d, "frames.csv:7", "not UTF-8 text (byte 0xf6)")
    assert err.line == 7
    d = write_dir(tmp_path / "l2")
    (d / "games.csv").write_bytes(GAMES.replace("second", "s\xe9cond").encode("latin-1"))
    refused(d, "games.csv:3", "not UTF-8")
    d = write_dir(tmp_path / "bin")
    (d / "games.csv").write_bytes(bytes(range(256)) * 4)
    refused(d, "games.csv:", "")
    d = write_dir(tmp_path / "nul")
    (d / "frames.csv").write_bytes(FRAMES.encode() + b"b,2,hold\x00,hold\n")
    refused(d, "frames.csv:7", "NUL byte")
    d = write_dir(tmp_path / "js", info='{"name": "x"}')
    (d / "dataset.json").write_bytes('{"name": "caf\xe9"}'.encode("latin-1"))
    refused(d, "dataset.json:1", "not UTF-8")


def test_cli_reports_bad_bytes_in_one_line(tmp_path):
    d = write_dir(tmp_path / "cli")
    (d / "frames.csv").write_bytes(FRAMES.encode() + b"\xff\xfe\x00\x01\n")
    res = CliRunner().invoke(app, ["verify", str(d)])
    assert res.exit_code == 2, res.output
    assert "frames.csv:7" in res.output and "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)


# --- numbers out of range -----------------------------------------------------------------------


def test_huge_frame_numbers(tmp_path):
    d = write_dir(tmp_path / "f", frames=F_HEAD + "a,0,hold,hold\na,100000000000000000000000,acc,hold\nb,0,hold,hold\n")
    refused(d, "frames.csv:3: column 'frame'", "frame number 100000000000000000000000 out of range")
    d = write_dir(tmp_path / "e", frames=F_HEAD + "a,0,hold,hold\na,1e23,acc,hold\nb,0,hold,hold\n")
    refused(d, "frames.csv:3: column 'frame'", "not an integer: '1e23'")


@pytest.mark.parametrize(
    ("games", "where", "what"),
    [
        (G_HEAD + "a,-15,-30,-1.5,3\nb,-14,-32,1.8,2.4\n", "games.csv:2: column 'ped_v0'", "outside the role's range [0, 3]"),
        (G_HEAD + "a,-15,-30,1.5,3\nb,-14,-32,1.8,6.5\n", "games.csv:3: column 'veh_v0'", "outside the role's range [0, 6]"),
        (G_HEAD + "a,1e308,-30,1.5,3\nb,-14,-32,1.8,2.4\n", "games.csv:2: column 'ped_x0'", "beyond +-1000 m"),
        (G_HEAD + "a,-15,-1e308,1.5,3\nb,-14,-32,1.8,2.4\n", "games.csv:2: column 'veh_y0'", "beyond +-1000 m"),
        (G_HEAD + "a,-15,-30,1.5,3\nb,2.5,-32,1.8,2.4\n", "games.csv:3: column 'ped_x0'", "at or past the destination"),
    ],
)
def test_initial_states_are_checked_against_the_game(tmp_path, games, where, what):
    refused(write_dir(tmp_path / "g", games=games), where, what)


def test_recorded_states_are_checked_against_the_game(tmp_path):
    ok = S_HEAD + "a,0,hold,hold,-15,1.5,-30,3\na,1,hold,hold,-14.925,1.5,-29.85,3\nb,0,hold,hold,-14,1.8,-32,2.4\n"
    assert len(load_dataset(write_dir(tmp_path / "ok", games=TWO_GAMES, frames=ok))) == 2
    for bad, where, what in [
        (ok.replace("-14.925,1.5", "-14.925,-0.5"), "frames.csv:3: column 'ped_v'", "speed -0.5 m/s outside"),
        (ok.replace("-29.85,3", "-29.85,6.1"), "frames.csv:3: column 'veh_v'", "speed 6.1 m/s outside"),
        (ok.replace("-29.85,3", "1e308,3"), "frames.csv:3: column 'veh_y'", "beyond +-1000 m"),
        (ok.replace("-14.925,1.5", "inf,1.5"), "frames.csv:3: column 'ped_x'", "not a finite number"),
    ]:
        refused(write_dir(tmp_path / "bad", games=TWO_GAMES, frames=bad), where, what)
    # 6 decimals of rounding are tolerated
    near = ok.replace("-29.85,3", "-29.85,6.0000004")
    assert len(load_dataset(write_dir(tmp_path / "near", games=TWO_GAMES, frames=near))) == 2


def test_ranges_follow_the_given_configuration(tmp_path):
    games = G_HEAD + "a,-15,-30,1.5,8\nb,-14,-32,1.8,2.4\n"
    d = write_dir(tmp_path / "c", games=games)
    refused(d, "games.csv:2: column 'veh_v0'", "[0, 6]")
    fast = GameConfig(veh=DEFAULT_CONFIG.veh.model_copy(update={"v_max": 10.0}))
    assert load_dataset(d, config=fast).veh_v0.tolist() == [8.0, 2.4]
    short = GameConfig(max_duration_s=0.05)  # one frame after the initial one
    refused(write_dir(tmp_path / "t"), "frames.csv:4: column 'frame'", "runs past the timeout", config=short)


def test_a_game_that_never_moves_is_refused(tmp_path):
    games = G_HEAD + "a,-15,-30,0,0\nb,-14,-32,1.8,2.4\n"
    frames = F_HEAD + "a,0,hold,hold\na,1,dec,hold\na,2,hold,hold\nb,0,hold,hold\n"
    refused(write_dir(tmp_path / "s0", games=games, frames=frames), "games.csv:2: column 'ped_v0'",
            "game 'a' can never end: both players start at speed 0")
    frames = F_HEAD + "a,0,hold,hold\na,1,hold,acc\na,2,hold,hold\nb,0,hold,hold\n"
    assert len(load_dataset(write_dir(tmp_path / "s", games=games, frames=frames))) == 2
    # an acceleration on the last frame is never applied: the game still cannot move
    frames = F_HEAD + "a,0,hold,hold\na,1,hold,hold\na,2,acc,hold\nb,0,hold,hold\n"
    refused(write_dir(tmp_path / "s2", games=games, frames=frames), "games.csv:2", "can never end")


# --- line endings, quotes and game ids -------------------------------------------------------------


def test_crlf_and_whole_field_quotes_load_the_same(tmp_path):
    ds = random_policy_dataset(12, seed=5)
    d = write_dataset(ds, tmp_path / "w")
    frames = (d / "frames.csv").read_text()
    (d / "frames.csv").write_bytes(frames.replace("\n", "\r\n").encode())
    assert load_dataset(d).content_hash() == ds.content_hash()
    lines = frames.splitlines()
    quoted = [",".join(f'"{x}"' if k in (0, 2, 3) else x for k, x in enumerate(ln.split(","))) for ln in lines]
    (d / "frames.csv").write_text("\n".join(quoted) + "\n")  # R's write.csv style
    back = load_dataset(d)
    assert back.content_hash() == ds.content_hash()
    np.testing.assert_allclose(back.recorded["veh_y"], ds.states()[:, 2], atol=5e-7)
    (d / "frames.csv").write_text("\n".join(quoted[:3] + ['"g0"0,1,hold,hold,0,0,0,0'] + quoted[3:]) + "\n")
    refused(d, "frames.csv:4", "a quote inside a field")
    (d / "frames.csv").write_bytes(frames.replace("\n", "\r", 1).encode())
    refused(d, "frames.csv:1", "stray carriage return")


def test_game_ids_cannot_hold_separators(tmp_path):
    d = write_dir(tmp_path / "id", games=GAMES.replace("b,-14", '"b,x",-14'))
    refused(d, "games.csv:3: column 'game_id'", "must not contain commas")
    ds = random_policy_dataset(2, seed=0)
    ds.game_id[0] = "a,b"
    with pytest.raises(ValueError, match="must not contain commas"):
        write_dataset(ds, tmp_path / "w")


@settings(max_examples=60)
@given(st.data())
def test_any_corruption_is_a_data_format_error(tmp_path_factory, data):
    """Random byte edits of a valid data set: it loads, or a DataFormatError says why."""
    d = tmp_path_factory.mktemp("fuzz")
    ds = random_policy_dataset(3, seed=1)
    write_dataset(ds, d)
    name = data.draw(st.sampled_from(["games.csv", "frames.csv"]))
    raw = bytearray((d / name).read_bytes())
    for _ in range(data.draw(st.integers(1, 4))):
        pos = data.draw(st.integers(0, len(raw) - 1))
        byte = data.draw(st.sampled_from(list(b',"\n\r-.019eE+ aghold\xff\x00')))
        edit = data.draw(st.sampled_from(["set", "insert", "delete"]))
        if edit == "set":
            raw[pos] = byte
        elif edit == "insert":
            raw.insert(pos, byte)
        else:
            del raw[pos]
    (d / name).write_bytes(bytes(raw))
    try:
        load_dataset(d)
    except DataFormatError as exc:
        assert "\n" not in str(exc) and ("games.csv" in str(exc) or "frames.csv" in str(exc))
