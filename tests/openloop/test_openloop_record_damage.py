"""Issue 31: damage to a run directory's records is found and repaired, never resumed over: a
line that parses but holds a wrong value, and decisions truncated under committed results
(which used to resume silently with keyframes lacking their decisions)."""

from __future__ import annotations

import json

from openloop_helpers import DEMO, NEEDS_DEMO, run_records

import harness
from harness.openloop.rundir import read_run

pytestmark = NEEDS_DEMO


def _kw(tmp_path, run):
    return dict(models="mock-assertive", strategies="base", references="none", offline=True,
                data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv", keyframes=24,
                run_dir=tmp_path / run, workers=1, quiet=True)


def _complete(tmp_path):
    full = harness.run(**_kw(tmp_path, "full"))
    assert full.exit_code == 0, full.messages
    return run_records(tmp_path / "full")


def test_a_wrong_value_in_decisions_is_repaired_not_resumed_over(tmp_path, recwarn):
    want = _complete(tmp_path)
    harness.run(**_kw(tmp_path, "run"))
    p = tmp_path / "run" / "decisions.jsonl"
    lines = p.read_text().splitlines()
    i = next(j for j, s in enumerate(lines) if json.loads(s)["agent"] != "human")
    d = json.loads(lines[i])
    d["current_speed"] = "fast"  # parses, but is no speed
    lines[i] = json.dumps(d)
    p.write_text("\n".join(lines) + "\n")
    again = harness.run(**_kw(tmp_path, "run"))
    assert again.exit_code == 0, again.messages
    assert (tmp_path / "run" / "decisions.jsonl.damaged").exists()
    assert run_records(tmp_path / "run") == want  # repaired: the keyframes played again
    repaired = [e["message"] for e in read_run(tmp_path / "run").events
                if e["event"] == "repaired"]
    assert any(f"line(s) {i + 1}" in m for m in repaired), repaired  # named by its line


def test_decisions_truncated_under_committed_results_are_replayed(tmp_path, recwarn):
    want = _complete(tmp_path)
    harness.run(**_kw(tmp_path, "run"))
    p = tmp_path / "run" / "decisions.jsonl"
    lines = p.read_text().splitlines()
    p.write_text("\n".join(lines[: len(lines) - 40]) + "\n")  # whole lines lost at the end
    again = harness.run(**_kw(tmp_path, "run"))
    assert again.exit_code == 0, again.messages
    rec = read_run(tmp_path / "run")
    llm = {(r.agent, r.keyframe_id) for r in rec.results if "/" in r.agent}
    with_decisions = {(d.agent, d.keyframe_id) for d in rec.decisions if "/" in d.agent}
    assert llm == with_decisions and len(llm) == 24  # no keyframe lacks its decisions
    assert run_records(tmp_path / "run") == want
