"""Issue 31, the small items: a path that is not a cassette is refused by `harness cassettes
check` (it said "0 records sound", exit 0), a non-UTF-8 keyframes file is refused with its
file and line, and the budget's figures are printed with one rounding."""

from __future__ import annotations

from typer.testing import CliRunner

from harness import exitcodes
from harness.cli import app


def test_cassettes_check_refuses_a_path_that_is_not_a_cassette(tmp_path):
    f = tmp_path / "notes.txt"
    f.write_text("hello\n")
    res = CliRunner().invoke(app, ["cassettes", "check", str(f)])
    assert res.exit_code == exitcodes.USAGE
    assert f"{f}: not a cassette" in res.output and "sound" not in res.output


def test_a_non_utf8_keyframes_file_is_named(tmp_path):
    from harness.data.errors import DataFormatError
    from harness.data.keyframes import read_keyframes

    f = tmp_path / "kf.csv"
    f.write_bytes(b"game_id,frame,role,kind\ng1,3,ped,acc\ng\xe9,4,veh,dec\n")
    try:
        read_keyframes(f)
    except DataFormatError as exc:
        msg = str(exc)
    else:
        raise AssertionError("read")
    assert str(f) in msg and "3" in msg and "not UTF-8" in msg and "0xe9" in msg


def test_the_budget_line_and_the_usage_total_are_one_figure():
    from harness.openloop.accounting import budget_check, format_usd

    spent = 2.0233
    line = budget_check(spent, 2.0)
    assert f"{format_usd(spent)} USD spent" in line and "2.01" not in line
    assert format_usd(spent) == f"{spent:.4f}"  # the usage table's "cost $" column
