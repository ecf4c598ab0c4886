"""Issue 31: ``harness parse RUN/decisions.jsonl`` re-reads a run's raw answers with today's
reader and lists the decisions that read differently (it used to refuse every line)."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from harness.cli import app


def _line(**kw):
    d = {"agent": "m/base", "keyframe_id": "k1", "decision_index": 0, "role": "ped",
         "current_speed": 1.0, "target_speed": None, "human_class": "con",
         "agent_class": "con", "violation": None, "raw_answer": None, "source": "live",
         "chunk": "c1"}
    return json.dumps({**d, **kw})


def test_parse_rereads_a_runs_decisions_and_lists_disagreements(tmp_path):
    f = tmp_path / "run" / "decisions.jsonl"
    f.parent.mkdir()
    f.write_text("\n".join([
        _line(agent="human", source=None),  # a reference agent: no answer
        _line(raw_answer="2.9", target_speed=2.9),  # reads as recorded
        _line(keyframe_id="k2", raw_answer="1.5", target_speed=9.0),  # damaged value
        _line(keyframe_id="k3", raw_answer=None, violation="provider_error", error="x"),
    ]) + "\n")
    out = tmp_path / "dis.jsonl"
    res = CliRunner().invoke(app, ["parse", str(f), "--out", str(out)])
    assert res.exit_code == 1, res.output
    assert f"{f}:3: m/base k2 decision 0: recorded 9.0 (compliant), today 1.5" in res.output
    assert "2 answers re-read" in res.output and "1 read differently today" in res.output
    (x,) = [json.loads(s) for s in out.read_text().splitlines()]
    assert x["line"] == 3 and x["today"]["target_speed"] == 1.5
    f.write_text(_line(raw_answer="2.9", target_speed=2.9) + "\n")
    ok = CliRunner().invoke(app, ["parse", str(f)])
    assert ok.exit_code == 0 and "1 answers re-read" in ok.output, ok.output


def test_an_answers_file_still_needs_out(tmp_path):
    f = tmp_path / "answers.jsonl"
    f.write_text('{"id": 1, "text": "2.0", "role": "ped", "current_speed": 1.0}\n')
    res = CliRunner().invoke(app, ["parse", str(f)])
    assert res.exit_code != 0 and "--out is required" in res.output
