"""The library entry points: harness.run(config), harness.load_run(dir), harness.tournament."""

from __future__ import annotations

from pathlib import Path

import pytest

import harness

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "cassettes" / "demo"


def test_run_from_a_notebook_and_load_as_dataframes(tmp_path, monkeypatch):
    cfg = harness.RunConfig(models="mock-cautious", strategies="base", offline=True,
                            data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv",
                            keyframes=12, references="hold", run_dir=tmp_path / "run")
    out = harness.run(cfg)
    assert out.exit_code == 0, out.messages
    results, decisions = harness.load_run(out.run_dir)
    assert set(results["agent"]) == {"human", "hold", "mock-cautious/base"}
    assert len(results) == 3 * 12
    llm = decisions[decisions["agent"] == "mock-cautious/base"]
    assert (llm["source"] == "cassette").all() and len(llm) > 12
    assert results.attrs["manifest"]["conditions"]["mock-cautious/base"]["kind"] == "llm"
    best = out.leaderboard.rows[0]
    assert best.agent in set(results["agent"])


def test_bad_options_are_refused_with_the_option_named():
    with pytest.raises(ValueError, match="--max-cost"):
        harness.run(max_cost=-1)
    with pytest.raises(ValueError, match="unknown option; did you mean models"):
        harness.run(modles="all")


def test_tournament_from_python(tmp_path):
    cfg = harness.TournamentConfig(policies=("hold", "robot-yielding"), games=5)
    rep, games = harness.tournament(cfg, out=tmp_path / "t")
    assert len(games) == 4 * 5
    assert {r.name for r in rep.ranking} == {"hold", "robot-yielding"}
    assert (tmp_path / "t" / "report.html").exists()


def test_command_line_options_override_the_config_file(tmp_path, monkeypatch):
    """``harness run --config FILE --seed 7``: the command line wins where it gives an option;
    every option it does not give takes the file's value (not the command's default)."""
    from typer.testing import CliRunner

    import harness.api as api
    from harness.cli import app

    seen = []

    def fake_run(cfg, **_):
        seen.append(cfg)
        return api.RunOutcome(0)

    monkeypatch.setattr(api, "run", fake_run)
    conf = tmp_path / "run.yaml"
    conf.write_text("run:\n  seed: 5\n  strategies: base\n  max_failures: 0.5\n"
                    "  offline: true\n  use_cache: false\n")
    res = CliRunner().invoke(app, ["run", "--config", str(conf), "--seed", "7",
                                   "--models", "none"])
    assert res.exit_code == 0, res.output
    (cfg,) = seen
    assert (cfg.seed, cfg.models) == (7, "none")  # the command line's
    assert (cfg.strategies, cfg.max_failures, cfg.offline, cfg.use_cache) == (
        "base", 0.5, True, False)  # the file's, though the command has defaults for them
    res = CliRunner().invoke(app, ["run", "--config", str(conf), "--strategies", "hsn",
                                   "--no-cache"])
    assert res.exit_code == 0, res.output
    assert (seen[1].strategies, seen[1].seed, seen[1].use_cache) == ("hsn", 5, False)
