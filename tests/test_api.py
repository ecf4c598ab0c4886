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

    from harness.openloop.counters import RunStats

    def fake_run(cfg, **_):
        seen.append(cfg)
        return api.RunOutcome(tmp_path, stats=RunStats())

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


def test_an_interrupt_keeps_finished_units_and_the_cli_exits_130(tmp_path, monkeypatch):
    """Ctrl-C mid-play: the library re-raises after committing what finished and writing the
    summary; the same call resumes; the command exits 130 (README "Exit codes")."""
    import json

    from typer.testing import CliRunner

    import harness.api as api
    from harness.cli import app
    from harness.openloop.work import UnitPlayer

    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "cache"))
    real = UnitPlayer.play
    calls = {"n": 0}

    async def interrupted(self, unit):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return await real(self, unit)

    monkeypatch.setattr(UnitPlayer, "play", interrupted)
    kw = dict(models="none", references="human,hold,robot-neutral,robot-yielding",
              data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv", keyframes=8,
              workers=1, run_dir=tmp_path / "run")
    with pytest.raises(KeyboardInterrupt):
        harness.run(**kw)
    done = {json.loads(x)["agent"] for x in (tmp_path / "run" / "results.jsonl").read_text()
            .splitlines()}
    assert done == {"human", "hold"}  # the two units played before the interrupt
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["keyframes_done"]
    monkeypatch.setattr(UnitPlayer, "play", real)
    again = harness.run(**kw)  # resumes: the two others only
    assert again.exit_code == 0 and again.stats.keyframes_done["robot-yielding"] == 8

    def stopped(cfg, **_):
        raise KeyboardInterrupt

    monkeypatch.setattr(api, "run", stopped)
    res = CliRunner().invoke(app, ["run", "--models", "none"])
    assert res.exit_code == 130 and "interrupted" in res.output


def test_paths_in_a_config_file_are_relative_to_the_file(tmp_path, monkeypatch):
    """A run configuration kept beside its data works from any working directory."""
    from harness.openloop.config import load_config_file

    conf_dir = tmp_path / "study"
    conf_dir.mkdir()
    conf = conf_dir / "run.yaml"
    conf.write_text("run:\n  data: data/human-human\n  keyframes_file: kf.csv\n"
                    f"  registry: {tmp_path / 'abs' / 'models.yaml'}\n")
    monkeypatch.chdir(tmp_path)  # not the file's directory
    cfg = load_config_file(conf, {"run_dir": Path("out")})
    assert cfg.data == conf_dir / "data" / "human-human"
    assert cfg.keyframes_file == conf_dir / "kf.csv"
    assert cfg.registry == tmp_path / "abs" / "models.yaml"  # absolute: as written
    assert cfg.run_dir == Path("out")  # the command line's: relative to the working directory
