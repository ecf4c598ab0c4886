"""The shipped closed-loop demo (cassettes/record_demo.sh): a tournament of two mock-model LLM
policies and the neutral robot replays offline, bit-identically, from the cassettes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "cassettes" / "demo" / "closedloop"
POLICIES = ["llm:mock-cautious/hsn", "llm:mock-assertive/base", "robot-neutral"]

pytestmark = pytest.mark.skipif(not (DEMO / "games.csv").exists(),
                                reason="no closed-loop demo recorded")


def _replay(out: Path, monkeypatch) -> Path:
    from harness.cli import app

    r = CliRunner().invoke(app, ["tournament", *POLICIES, "--games", "4", "--conditions",
                                 "paper", "--offline", "--out", str(out / "t"), "--quiet"])
    assert r.exit_code == 0, r.output
    return out / "t"


def test_offline_replay_reproduces_the_recorded_games(tmp_path, monkeypatch):
    t = _replay(tmp_path / "a", monkeypatch)
    assert (t / "games.csv").read_text() == (DEMO / "games.csv").read_text()
    decisions = [json.loads(x) for x in (t / "decisions.jsonl").read_text().splitlines()]
    assert decisions and all(d["source"] == "cassette" for d in decisions)
    assert {d["policy"] for d in decisions} == set(POLICIES[:2])
    rep = json.loads((t / "report.json").read_text())
    assert {r["name"] for r in rep["ranking"]} == set(POLICIES)


def test_second_replay_is_bit_identical(tmp_path, monkeypatch):
    a = _replay(tmp_path / "a", monkeypatch)
    b = _replay(tmp_path / "b", monkeypatch)
    for name in ("games.csv", "decisions.jsonl"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
