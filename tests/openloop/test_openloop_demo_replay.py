"""Replay the shipped demo run (cassettes/) offline through the real CLI.

The demo: two mock registry models x the four paper strategies x 48 keyframes, recorded through
litellm against the local fake server (cassettes/record_demo.sh). The test checks the
leaderboard against expectations computed from the recorded answers, and that a second replay
is bit-identical.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness.cli import app
from harness.prompts import parse_answer
from harness.providers.cassette import read_cassette

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "cassettes" / "demo"
MODELS = ("mock-assertive", "mock-cautious")
STRATEGIES = ("base", "scot", "ra", "hsn")

pytestmark = pytest.mark.skipif(not (DEMO / "keyframes.csv").exists(),
                                reason="demo cassettes not recorded (cassettes/record_demo.sh)")


def _replay(tmp_path: Path, name: str, monkeypatch) -> Path:
    run_dir = tmp_path / name
    res = CliRunner().invoke(app, [
        "run", "--models", "mock-*", "--strategies", "paper", "--offline", "--quiet",
        "--data", str(DEMO / "data"), "--keyframes-file", str(DEMO / "keyframes.csv"),
        "--run-dir", str(run_dir),
    ])
    assert res.exit_code == 0, res.output
    return run_dir


@pytest.fixture(scope="module")
def cassettes():
    by_key = {}
    for m in MODELS:
        for rec in read_cassette(REPO / "cassettes" / f"{m}.jsonl"):
            by_key[rec["key"]] = rec
    return by_key


def test_offline_replay_matches_the_recorded_answers(tmp_path, monkeypatch, cassettes):
    run_dir = _replay(tmp_path, "a", monkeypatch)
    decisions = [json.loads(x) for x in (run_dir / "decisions.jsonl").read_text().splitlines()]
    results = [json.loads(x) for x in (run_dir / "results.jsonl").read_text().splitlines()]
    lb = json.loads((run_dir / "leaderboard.json").read_text())
    rows = {r["agent"]: r for r in lb["rows"]}

    agents = {f"{m}/{s}" for m in MODELS for s in STRATEGIES}
    assert agents <= set(rows)
    per_agent = defaultdict(list)
    for d in decisions:
        per_agent[d["agent"]].append(d)
    for agent in agents:
        decs = per_agent[agent]
        assert decs, agent
        kinds = Counter()
        for d in decs:
            rec = cassettes[d["prompt_hash"]]  # every decision came from the cassette
            assert d["source"] == "cassette"
            assert d["raw_answer"] == (rec["response"] or "")
            parsed = parse_answer(d["raw_answer"], d["role"])
            assert parsed.violation == d["violation"]
            assert parsed.target_speed == d["target_speed"]
            kinds[parsed.violation is not None] += 1
        row = rows[agent]
        assert row["n_keyframes"] == 48
        assert row["violation_rate"] == pytest.approx(kinds[True] / len(decs))
        mean_pc = sum(r["collision_probability"] for r in results if r["agent"] == agent) / 48
        assert row["p_c"] == pytest.approx(mean_pc)
    assert "synthetic" in (run_dir / "leaderboard.md").read_text().lower()


def test_second_replay_is_bit_identical(tmp_path, monkeypatch):
    a = _replay(tmp_path, "a", monkeypatch)
    b = _replay(tmp_path, "b", monkeypatch)
    # every line identical; worker processes may commit chunks in another order
    for name in ("results.jsonl", "decisions.jsonl"):
        lines_a, lines_b = ((d / name).read_bytes().splitlines() for d in (a, b))
        assert sorted(lines_a) == sorted(lines_b), name
    # the leaderboard names its run directory; everything else must match exactly
    la, lb = (json.loads((d / "leaderboard.json").read_text()) for d in (a, b))
    assert la["rows"] == lb["rows"]
