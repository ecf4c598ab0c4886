"""``harness parse FILE.jsonl --out OUT.jsonl``: recorded answers read again, through the real CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness.cli import app

CORPUS = Path(__file__).with_name("answer_corpus.jsonl")
runner = CliRunner()


def _lines(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text(encoding="utf-8").splitlines()]


def test_parse_the_corpus(tmp_path):
    out = tmp_path / "out" / "parsed.jsonl"
    res = runner.invoke(app, ["parse", str(CORPUS), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "parser 3" in res.output
    rows, inputs = _lines(out), _lines(CORPUS)
    assert len(rows) == len(inputs)
    for row, given in zip(rows, inputs, strict=True):
        assert {k: row[k] for k in given} == given  # every input field kept as it was
        expected = given["expected_target"]
        if given.get("known_limit"):  # refused by the reader: the speed is held
            assert row["target_speed"] is None and row["sim_target"] == given["current_speed"], given["id"]
            continue
        assert row["violation"] == given["expected_violation"], given["id"]
        if expected is None:
            assert row["target_speed"] is None and row["sim_target"] == given["current_speed"], given["id"]
        else:
            vmax = 3.0 if given["role"] == "ped" else 6.0
            assert min(max(row["target_speed"], 0.0), vmax) == pytest.approx(expected, abs=1e-6), given["id"]
            assert row["sim_target"] == pytest.approx(expected, abs=1e-6), given["id"]
    # the output can be checked again: the added fields are recomputed, not duplicated
    again = tmp_path / "again.jsonl"
    assert runner.invoke(app, ["parse", str(out), "--out", str(again)]).exit_code == 0
    assert _lines(again) == rows


def test_target_speed_is_the_unclamped_decision_and_strict_mode(tmp_path):
    src = tmp_path / "in.jsonl"
    src.write_text("\n".join(json.dumps(x) for x in [
        {"id": "a", "text": "Target speed: 36 km/h", "role": "veh", "current_speed": 3.0},
        {"id": "b", "text": "7", "role": "ped", "current_speed": 1.5},
        {"id": "c", "text": "Final answer: 2.0", "role": "ped", "current_speed": 1.5, "finish_reason": "stop"},
        {"id": "d", "text": "", "role": "ped", "current_speed": 1.0, "reasoning": "so 2.0"},
        {"id": "e", "text": '{"target_speed": 2.5}', "role": "ped", "current_speed": 1.0, "tool_call": True},
    ]) + "\n", encoding="utf-8")
    out = tmp_path / "out.jsonl"
    assert runner.invoke(app, ["parse", str(src), "--out", str(out)]).exit_code == 0
    got = {r["id"]: (r["target_speed"], r["sim_target"], r["violation"]) for r in _lines(out)}
    assert got == {"a": (10.0, 6.0, "out_of_range"), "b": (7.0, 3.0, "out_of_range"), "c": (2.0, 2.0, "prose"),
                   "d": (None, 1.0, "reasoning_only"), "e": (2.5, 2.5, "tool_call")}
    res = runner.invoke(app, ["parse", str(src), "--out", str(out), "--strict-protocol"])
    assert res.exit_code == 0 and "strict protocol" in res.output
    got = {r["id"]: (r["target_speed"], r["sim_target"], r["violation"]) for r in _lines(out)}
    assert got == {"a": (None, 3.0, "out_of_range"), "b": (7.0, 3.0, "out_of_range"), "c": (None, 1.5, "prose"),
                   "d": (None, 1.0, "reasoning_only"), "e": (None, 1.0, "tool_call")}


def test_bad_lines_are_named_and_skipped(tmp_path):
    src = tmp_path / "answers.jsonl"
    good = {"id": 1, "text": "1.5", "role": "ped", "current_speed": 1.0}
    src.write_bytes("\n".join([
        json.dumps(good),
        "{not json",
        json.dumps({"id": 2, "text": "1.5", "role": "car", "current_speed": 1.0}),
        json.dumps({"id": 3, "text": "1.5", "role": "ped"}),
        json.dumps({"id": 4, "text": 1.5, "role": "ped", "current_speed": 1.0}),
        json.dumps({"id": 5, "text": "1.5", "role": "veh", "current_speed": -1}),
        json.dumps({"id": 6, "text": "1.5", "role": "veh", "current_speed": 1.0, "tool_call": "yes"}),
        json.dumps([1, 2]),
        "",
        json.dumps({"id": 7, "text": "2.0", "role": "veh", "current_speed": 1.0}),
    ]).encode() + b"\n\xff\xfe\n")
    out = tmp_path / "out.jsonl"
    res = runner.invoke(app, ["parse", str(src), "--out", str(out)])
    assert res.exit_code == 1
    assert res.exception is None or isinstance(res.exception, SystemExit)  # no traceback
    assert "Traceback" not in res.output
    for lineno, why in [(2, "not valid JSON"), (3, "'role' must be"), (4, "missing field 'current_speed'"),
                        (5, "'text' must be a string or null"), (6, "'current_speed' must be a finite number"),
                        (7, "'tool_call' must be true or false"), (8, "expected a JSON object"),
                        (11, "not UTF-8 text")]:
        assert f"{src}:{lineno}: {why}" in res.output, (lineno, res.output)
    assert [r["id"] for r in _lines(out)] == [1, 7]  # the good lines are still written
    assert "8 bad line(s) skipped" in res.output


def test_unreadable_input_and_same_output(tmp_path):
    res = runner.invoke(app, ["parse", str(tmp_path / "missing.jsonl"), "--out", str(tmp_path / "o.jsonl")])
    assert res.exit_code == 2 and "missing.jsonl: cannot read" in res.output
    src = tmp_path / "a.jsonl"
    src.write_text(json.dumps({"id": 1, "text": "1", "role": "ped", "current_speed": 0}) + "\n")
    res = runner.invoke(app, ["parse", str(src), "--out", str(src)])
    assert res.exit_code == 2 and "is the input file" in res.output
    assert src.read_text().count("\n") == 1  # untouched
