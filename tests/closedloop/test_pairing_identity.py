"""Per-pairing identities of a tournament (issue 30): a resume keeps the games of unchanged
pairings and plays again exactly those of a policy whose template or weights changed."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from harness.testing.fake_server import FakeServer
from harness.testing.registry import write_registry

REPO = Path(__file__).resolve().parents[2]


def _registry(path: Path, base_url: str) -> Path:
    return write_registry(path, base_url, name="fake-a", litellm_model="openai/fake-a")


def _rows(out: Path) -> dict[tuple[str, str], list[list[str]]]:
    with (out / "games.csv").open() as fh:
        rows = list(csv.reader(fh))[1:]
    by: dict[tuple[str, str], list[list[str]]] = {}
    for r in rows:
        by.setdefault((r[0], r[1]), []).append(r)
    return by


def test_resume_replays_only_the_pairings_of_a_changed_template_or_student(tmp_path):
    from harness.cli import app

    templates = tmp_path / "templates"
    shutil.copytree(REPO / "prompt_templates", templates)
    student = tmp_path / "student"
    shutil.copytree(REPO / "harness" / "resources" / "students" / "h1-2", student)
    llm, stu = "llm:fake-a/base", f"student:{student}"
    out = tmp_path / "t"
    with FakeServer() as srv:
        reg = _registry(tmp_path / "models.yaml", srv.base_url)
        args = ["tournament", llm, stu, "hold", "--games", "2", "--no-self-play",
                "--conditions", "paper", "--registry", str(reg), "--templates",
                str(templates), "--cassettes", str(tmp_path / "cas"), "--out", str(out),
                "--quiet"]
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 0, r.output
        first = _rows(out)
        assert len(first) == 6
        calls = srv.stats.requests
        # unchanged: nothing is played again, no call
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 0, r.output
        assert srv.stats.requests == calls and _rows(out) == first
        # a sentence added to the template: the LLM's four pairings are played again
        t = templates / "base.md.j2"
        t.write_text(t.read_text() + "\nStay calm.\n")
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 0, r.output
        assert "4 pairing(s) changed since they were played" in r.output
        assert f"{llm}: template_hash" in r.output
        assert srv.stats.requests > calls  # new prompts: new calls
        second = _rows(out)
        assert second[(stu, "hold")] == first[(stu, "hold")]  # kept
        assert second[("hold", stu)] == first[("hold", stu)]
        assert sorted(second) == sorted(first)  # every pairing once, none twice
        assert sum(len(v) for v in second.values()) == 12
        # a retrained student (one weight perturbed): its four pairings are played again
        w = np.load(student / "weights.npz")
        state = {k: w[k].copy() for k in w.files}
        k0 = sorted(state)[0]
        state[k0].flat[0] += 0.5
        np.savez(student / "weights.npz", **state)
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 0, r.output
        assert "4 pairing(s) changed since they were played" in r.output
        assert f"{stu}: weights" in r.output
    third = _rows(out)
    assert third[(llm, "hold")] == second[(llm, "hold")]  # the LLM's pairings with hold kept
    assert third[("hold", llm)] == second[("hold", llm)]
    assert sum(len(v) for v in third.values()) == 12


def test_cli_and_python_resume_each_others_tournament(tmp_path, monkeypatch):
    # the same experiment, the same default directory: a tournament started by the command
    # is resumed (nothing played again) by harness.tournament(), and the other way round
    import harness
    from harness.api import tournament_dir
    from harness.cli import app
    from harness.closedloop.tournament import TournamentConfig

    monkeypatch.setenv("HARNESS_RUNS_DIR", str(tmp_path / "runs"))
    args = ["tournament", "hold", "robot-neutral", "--games", "3", "--quiet"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    cfg = TournamentConfig(policies=("hold", "robot-neutral"), games=3)
    d = tournament_dir(cfg)
    assert d.parent == tmp_path / "runs" and (d / "games.csv").is_file()
    games = (d / "games.csv").read_text()
    logs: list[str] = []
    res = harness.tournament(cfg, log=logs.append)
    assert res.out == d and any("complete" in m for m in logs)
    assert (d / "games.csv").read_text() == games and len(res.games) == 12
    cfg2 = TournamentConfig(policies=("hold", "robot-yielding"), games=2)
    harness.tournament(cfg2)
    r = CliRunner().invoke(app, ["tournament", "hold", "robot-yielding", "--games", "2"])
    assert r.exit_code == 0, r.output
    assert f"{tournament_dir(cfg2)}: complete" in r.output.replace("\n", "")


def test_match_out_refuses_games_of_a_retrained_student_naming_it(tmp_path):
    from harness.cli import app

    student = tmp_path / "student"
    shutil.copytree(REPO / "harness" / "resources" / "students" / "h1-2", student)
    out = tmp_path / "m"
    args = ["match", f"student:{student}", "hold", "--games", "2", "--out", str(out)]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    frames = next(p for p in out.iterdir() if p.is_dir()) / "frames.csv"
    before = frames.read_text()
    w = np.load(student / "weights.npz")
    state = {k: w[k].copy() for k in w.files}
    state[sorted(state)[0]].flat[0] += 0.5
    np.savez(student / "weights.npz", **state)
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2, r.output
    line = r.output.strip().splitlines()[-1]
    assert line.startswith("error: ") and f"student:{student}: weights" in line
    assert frames.read_text() == before  # nothing overwritten
