"""The policy registry: one naming scheme, clear refusals."""

from __future__ import annotations

import numpy as np
import pytest

from harness.game.episode import GameBatch, pairing, play_sync
from harness.policies import PolicyContext, UnknownPolicy, known_names, resolve


@pytest.mark.parametrize("name", ["hold", "robot-aggressive", "robot-neutral", "robot-yielding",
                                  "ROBOT-Neutral", "proxy:H01-1", "proxy:h32-3"])
def test_reference_names_resolve_and_play(name):
    pol = resolve(name)
    assert pol.output in ("action", "target") and pol.interval >= 1
    b = GameBatch.from_initial([-15.0] * 4, [-30.0] * 4, [1.5] * 4, [3.0] * 4)
    ep = play_sync(b, pairing(pol, resolve("hold"), 4))
    assert (ep.terminal_frame > 0).all()


def test_unknown_names_suggest_close_ones():
    with pytest.raises(UnknownPolicy, match="did you mean robot-neutral"):
        resolve("robot-netural")
    with pytest.raises(UnknownPolicy, match="did you mean proxy:H01-"):
        resolve("proxy:H01-9")
    assert "hold" in known_names()


def test_human_needs_a_recording_and_llm_needs_a_run():
    with pytest.raises(ValueError, match="open loop"):
        resolve("human")
    with pytest.raises(ValueError, match="model registry"):
        resolve("llm:mock-cautious/hsn")
    with pytest.raises(UnknownPolicy, match="llm:<model>/<strategy>"):
        resolve("llm:nostrategy", PolicyContext(llm=object()))


def test_a_proxy_is_a_stochastic_but_seeded_player():
    pol = resolve("proxy:H05-2")
    b = GameBatch.from_initial([-15.0] * 50, [-30.0] * 50, [1.5] * 50, [3.0] * 50)
    a = play_sync(b, pairing(pol, resolve("robot-neutral"), 50, seed=3))
    c = play_sync(b, pairing(pol, resolve("robot-neutral"), 50, seed=3))
    d = play_sync(b, pairing(pol, resolve("robot-neutral"), 50, seed=4))
    assert np.array_equal(a.terminal_frame, c.terminal_frame)
    assert not np.array_equal(a.terminal_frame, d.terminal_frame)


@pytest.fixture
def registry_snapshot():
    """Leave the process's registry as it was (a test registers a name of its own)."""
    from harness.policies import registry

    saved = (dict(registry._NAMES), dict(registry._KINDS), dict(registry._ENTRIES))
    yield
    for live, old in zip((registry._NAMES, registry._KINDS, registry._ENTRIES), saved,
                         strict=True):
        live.clear()
        live.update(old)


def _docs_example() -> str:
    """The code block of docs/policies.md "Adding a policy: one class, one registration"."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "docs" / "policies.md").read_text()
    section = text.split("### Adding a policy: one class, one registration", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_a_policy_added_as_the_docs_show_plays_the_open_loop(tmp_path, monkeypatch,
                                                            registry_snapshot):
    import json

    import harness
    from harness.policies import entries

    exec(compile(_docs_example(), "docs/policies.md", "exec"), {"__name__": "my_policies"})
    assert ("cruise", "name", "my_policies") in {(e.name, e.kind, e.source) for e in entries()}
    assert "cruise" in known_names()
    demo = __import__("pathlib").Path(__file__).resolve().parents[2] / "cassettes" / "demo"
    if not (demo / "keyframes.csv").exists():
        pytest.skip("no demo data")
    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "cache"))
    out = harness.run(models="none", references="human,cruise", data=demo / "data",
                      keyframes_file=demo / "keyframes.csv", keyframes=6, workers=1,
                      decision_interval=5, horizon=20, run_dir=tmp_path / "run")
    assert out.exit_code == 0, out.messages
    assert [r.agent for r in out.leaderboard.rows if r.agent == "cruise"] == ["cruise"]
    decisions = [json.loads(x) for x in (out.run_dir / "decisions.jsonl").read_text()
                 .splitlines() if '"agent":"cruise"' in x]
    # it decided on the run's cadence (every 5 frames), at 80 % of its role's maximum speed
    assert {d["decision_index"] for d in decisions} == {0, 1, 2, 3}
    vmax = {"ped": 3.0, "veh": 6.0}  # Table S1 (harness.game.config)
    assert all(d["target_speed"] == pytest.approx(0.8 * vmax[d["role"]]) for d in decisions)


def test_references_take_any_registered_policy_and_refuse_others():
    from harness.openloop.config import ConfigError
    from harness.openloop.plan import reference_names

    assert reference_names("human,hold,student:hum,rl:hsn,robot-*") == [
        "human", "hold", "student:hum", "rl:hsn", "robot-aggressive", "robot-neutral",
        "robot-yielding"]
    with pytest.raises(ConfigError, match="did you mean hold"):
        reference_names("human,hlod")
    with pytest.raises(ConfigError, match="--models"):
        reference_names("llm:mock-cautious/hsn")


def test_the_robot_names_are_the_robots_types():
    from harness.population.robot import ROBOT_TYPES

    assert {n for n in known_names() if n.startswith("robot-")} == {
        f"robot-{t}" for t in ROBOT_TYPES}


def test_policies_list_names_every_kind_and_the_info_commands_take_registry_names():
    import json

    from typer.testing import CliRunner

    from harness.cli import app

    res = CliRunner().invoke(app, ["policies", "list", "--json"])
    assert res.exit_code == 0, res.output
    rows = [json.loads(x) for x in res.output.splitlines()]
    by = {r["name"]: r for r in rows}
    assert {"hold", "human", "robot-neutral", "proxy:<...>", "llm:<...>", "student:<...>",
            "rl:<...>"} <= set(by)
    assert "student:hum" in by["student:<...>"]["names"] and "rl:hsn" in by["rl:<...>"]["names"]
    assert by["rl:<...>"]["source"] == "harness.policies.rl" and by["rl:<...>"]["description"]
    for cmd in (["distill", "info", "student:hum"], ["rl", "info", "rl:hsn"]):
        res = CliRunner().invoke(app, cmd)
        assert res.exit_code == 0 and json.loads(res.output), (cmd, res.output)
