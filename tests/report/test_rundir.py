"""load_run / load_runs and the leaderboard CLI on run directories."""

from __future__ import annotations

import json
from dataclasses import asdict

import pytest
import typer
from typer.testing import CliRunner

from harness.commands import leaderboard as cmd
from harness.report.rundir import load_run, load_runs


def write_run(path, results, decisions, *, run_id="r1", synthetic=True, truncate=False):
    path.mkdir(parents=True, exist_ok=True)
    manifest = {"run_id": run_id, "data": {"name": "synthetic-v1", "synthetic": synthetic,
                                           "hash": "h1"}}
    (path / "manifest.json").write_text(json.dumps(manifest))
    lines = [json.dumps(asdict(r)) for r in results]
    text = "\n".join(lines) + "\n"
    if truncate:
        text += lines[0][: len(lines[0]) // 2]  # a kill mid-write
    (path / "results.jsonl").write_text(text)
    (path / "decisions.jsonl").write_text("".join(json.dumps(asdict(d)) + "\n"
                                                  for d in decisions))
    return path


def test_load_run_roundtrip_and_truncated_line(tmp_path, run):
    results, decisions = run
    d = write_run(tmp_path / "a", results, decisions, truncate=True)
    with pytest.warns(UserWarning, match="truncated"):
        res, decs, info = load_run(d)
    # every record, in the canonical order (agent, keyframe[, decision]): statistics do not
    # depend on the order chunks were committed in
    assert res == sorted(results, key=lambda r: (r.agent, r.keyframe_id))
    assert decs == sorted(decisions, key=lambda d: (d.agent, d.keyframe_id, d.decision_index))
    assert info["data_name"] == "synthetic-v1" and info["synthetic"] is True
    assert info["run_id"] == "r1" and info["n_keyframes"] == 60


def test_bad_line_in_the_middle_names_file_and_line(tmp_path, run):
    results, decisions = run
    d = write_run(tmp_path / "b", results[:3], decisions[:2])
    lines = (d / "results.jsonl").read_text().splitlines()
    lines[1] = "{not json"
    (d / "results.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"results.jsonl:2"):
        load_run(d)


def test_missing_manifest(tmp_path):
    with pytest.raises(FileNotFoundError, match="manifest.json"):
        load_run(tmp_path)


def test_load_runs_dedupes(tmp_path, run):
    results, decisions = run
    a = write_run(tmp_path / "a", results[:100], decisions[:50], run_id="r1")
    b = write_run(tmp_path / "b", results[50:], decisions[25:], run_id="r2", synthetic=False)
    res, decs, info = load_runs([a, b])
    assert len(res) == len(results) and len(decs) == len(decisions)
    assert info["run_id"] == "r1, r2" and info["synthetic"] is True


@pytest.fixture()
def cli():
    top = typer.Typer()
    top.add_typer(cmd.app, name="leaderboard")

    @top.command()
    def version() -> None:  # a second command, as in the real CLI
        pass

    return top


def test_cli_formats(tmp_path, run, cli):
    results, decisions = run
    d = write_run(tmp_path / "a", results, decisions)
    runner = CliRunner()
    r = runner.invoke(cli, ["leaderboard", str(d), "--format", "md", "--sort", "p_f",
                            "--n-resamples", "300", "--holm"])
    assert r.exit_code == 0, r.output
    assert "synthetic-v1" in r.output and "SYNTHETIC DATA" in r.output
    out = tmp_path / "rep.html"
    r = runner.invoke(cli, ["leaderboard", str(d), "--format", "html", "--out", str(out),
                            "--n-resamples", "200", "--unpaired"])
    assert r.exit_code == 0, r.output
    assert out.read_text().startswith("<!DOCTYPE html>")
    r = runner.invoke(cli, ["leaderboard", str(d), "--n-resamples", "200"])
    assert r.exit_code == 0 and "m1/hsn" in r.output


def test_cli_errors(tmp_path, cli):
    runner = CliRunner()
    r = runner.invoke(cli, ["leaderboard", str(tmp_path)])
    assert r.exit_code == 2 and "manifest.json" in r.output
    r = runner.invoke(cli, ["leaderboard", str(tmp_path), "--sort", "bogus"])
    assert r.exit_code != 0
