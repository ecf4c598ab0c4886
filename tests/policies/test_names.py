"""One name per agent in every command (issue 33 item 4): the open loop's ``M/S`` and the
closed loop's ``llm:M/S`` name the same LLM condition; a misspelt one gets the closest name
across both spellings; match directories keep the policies' names readable and reversible."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness import exitcodes
from harness.policies.registry import (
    UnknownPolicy,
    agent_name,
    name_from_path,
    path_name,
    policy_name,
    validate_name,
)
from harness.testing.fake_server import FakeServer
from harness.testing.registry import write_registry


def _registry(path: Path, base_url: str) -> Path:
    return write_registry(path, base_url, name="fake-mini", litellm_model="openai/mock-cautious",
                          prices=(1.0, 2.0), concurrency=None)


def _cli(*args):
    from harness.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def test_both_spellings_are_one_name():
    assert policy_name("fake-mini/hsn") == policy_name("llm:fake-mini/hsn") == \
        "llm:fake-mini/hsn"
    assert agent_name("llm:fake-mini/hsn") == agent_name("fake-mini/hsn") == "fake-mini/hsn"
    for bare in ("hold", "robot-neutral", "student:hum", "rl:/tmp/agent/dir", "proxy:H01-1"):
        assert policy_name(bare) == bare and agent_name(bare) == bare
    assert validate_name(" fake-mini/HSN ") == "llm:fake-mini/HSN"
    with pytest.raises(UnknownPolicy, match="did you mean robot-neutral"):
        validate_name("robot-nutral")


@pytest.mark.parametrize("name", ["student:hum", "llm:fake-mini/hsn", "robot-neutral",
                                  "rl:/tmp/a b/agent", "a--b", "-x-", "x%y~z+w", "ü:é",
                                  "proxy:H01-1"])
def test_path_names_are_safe_readable_and_reversible(name):
    p = path_name(name)
    assert name_from_path(p) == name
    assert all(ch.isascii() and (ch.isalnum() or ch in "._-~+%") for ch in p)
    assert "--" not in p and not p.startswith("-") and not p.endswith("-")
    a, b = (path_name(x) for x in (name, "hold"))
    assert [name_from_path(x) for x in f"{a}--{b}".split("--")] == [name, "hold"]


def test_readable_forms():
    assert path_name("student:hum") == "student~hum"
    assert path_name("llm:fake-mini/hsn") == "llm~fake-mini+hsn"
    assert path_name("robot-neutral") == "robot-neutral"


def test_match_takes_the_open_loops_name_and_keeps_names_in_its_directories(tmp_path):
    with FakeServer() as srv:
        reg = _registry(tmp_path / "models.yaml", srv.base_url)
        out = tmp_path / "m"
        r = _cli("match", "fake-mini/base", "student:hum", "--games", "1", "--registry", reg,
                 "--cassettes", tmp_path / "cas", "--out", out, "--swap")
        assert r.exit_code == 0, r.output
        assert srv.stats.requests > 0
    subs = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert subs == ["llm~fake-mini+base--student~hum", "student~hum--llm~fake-mini+base"]
    import json

    info = json.loads((out / subs[0] / "dataset.json").read_text())
    assert info["match"]["ped"] == "llm:fake-mini/base" and info["match"]["veh"] == "student:hum"
    assert [name_from_path(x) for x in subs[0].split("--")] == ["llm:fake-mini/base",
                                                                "student:hum"]


@pytest.mark.parametrize("typo", ["fake-mni/base", "llm:fake-mni/base", "fake-mini/bsae"])
def test_a_misspelt_llm_name_suggests_the_closest_in_either_spelling(tmp_path, typo):
    reg = _registry(tmp_path / "models.yaml", "http://127.0.0.1:9/v1")
    r = _cli("match", "robot-neutral", typo, "--games", "1", "--registry", reg, "--dry-run")
    assert r.exit_code == exitcodes.USAGE, r.output
    line = r.output.strip().splitlines()[-1]
    assert line.startswith("error: ") and "did you mean llm:fake-mini/base?" in line, line
    assert "unknown policy" not in line


def test_distill_takes_the_closed_loops_name_of_an_open_loop_agent(tmp_path):
    """``distill from-run --agent llm:M/S`` reads the decisions the open loop logged as M/S."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "openloop"))
    from openloop_helpers import DEMO

    if not (DEMO / "keyframes.csv").exists():
        pytest.skip("no demo data")
    run = tmp_path / "run"
    r = _cli("run", "--models", "mock-cautious", "--strategies", "base", "--offline",
             "--data", DEMO / "data", "--keyframes-file", DEMO / "keyframes.csv",
             "--keyframes", "2", "--references", "none", "--workers", "1", "--run-dir", run)
    assert r.exit_code == 0, r.output
    outs = {}
    for name in ("mock-cautious/base", "llm:mock-cautious/base"):
        out = tmp_path / name.replace(":", "_").replace("/", "_")
        r = _cli("distill", "from-run", run, "--agent", name, "--out", out, "--data",
                 DEMO / "data")
        assert r.exit_code == 0, r.output
        outs[name] = sorted(p.read_bytes() for p in out.iterdir() if p.suffix != ".json")
    assert len(outs["mock-cautious/base"]) == 2  # windows.npz, decisions.csv
    assert outs["mock-cautious/base"] == outs["llm:mock-cautious/base"]  # the same examples
