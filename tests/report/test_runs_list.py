"""``harness runs list`` / ``show`` (issue 33 item 6): past runs made here offline from the
shipped demo cassettes (and one budget-stopped against the fake server), a tournament and a
match, listed newest first with their status and spend, read through the typed manifest."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness import exitcodes
from harness.testing.fake_server import FakeServer

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "openloop"))
from openloop_helpers import DEMO, NEEDS_DEMO  # noqa: E402

pytestmark = NEEDS_DEMO


def _cli(*args):
    from harness.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def _demo(*extra):
    return ["run", "--strategies", "base", "--offline", "--data", DEMO / "data",
            "--keyframes-file", DEMO / "keyframes.csv", "--keyframes", "2", "--workers", "1",
            "--references", "hold", *extra]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Four runs in one runs directory, made in this order."""
    root = tmp_path_factory.mktemp("runs")
    mp = pytest.MonkeyPatch()
    mp.setenv("HARNESS_RUNS_DIR", str(root))
    try:
        made = {}
        r = _cli(*_demo("--models", "mock-assertive"))
        assert r.exit_code == 0, r.output
        made["one"] = next(root.glob("run-*"))
        r = _cli(*_demo("--models", "mock-*"))
        assert r.exit_code == 0, r.output
        made["two"] = next(p for p in root.glob("run-*") if p != made["one"])
        reg = root.parent / "models.yaml"
        with FakeServer() as srv:
            reg.write_text(f"""models:
  - name: priced
    litellm_model: openai/mock-cautious
    api_base: {srv.base_url}
    api_key_env: null
    params: {{temperature: 0.0, max_tokens: 64}}
    prices: {{input: 1000.0, output: 1000.0}}
    timeout_s: 10
""")
            r = _cli("run", "--models", "priced", "--strategies", "base", "--data",
                     DEMO / "data", "--keyframes-file", DEMO / "keyframes.csv", "--keyframes",
                     "4", "--workers", "1", "--references", "hold", "--registry", reg,
                     "--cassettes", root.parent / "cas", "--max-cost", "0.5", "--no-cache",
                     "--run-dir", root / "run-budget")
        assert r.exit_code == exitcodes.BUDGET, r.output
        made["budget"] = root / "run-budget"
        r = _cli("tournament", "hold", "robot-neutral", "--games", "1", "--out",
                 root / "tournament-x")
        assert r.exit_code == 0, r.output
        made["tournament"] = root / "tournament-x"
        r = _cli("match", "student:hum", "hold", "--games", "1", "--out", root / "m")
        assert r.exit_code == 0, r.output
        made["match"] = root / "m" / "student~hum--hold"
        yield root, made
    finally:
        mp.undo()


def test_runs_list_names_every_run_newest_first(runs, monkeypatch):
    root, made = runs
    monkeypatch.setenv("HARNESS_RUNS_DIR", str(root))
    r = _cli("runs", "list", "--json")
    assert r.exit_code == 0, r.output
    rows = json.loads(r.output)
    by_path = {Path(x["path"]): x for x in rows}
    assert set(by_path) == {p.resolve() for p in made.values()}
    dates = [x["date"] for x in rows if x["kind"] == "run"]
    assert dates == sorted(dates, reverse=True)  # newest first
    one, two = by_path[made["one"].resolve()], by_path[made["two"].resolve()]
    assert one["status"] == two["status"] == "complete"
    assert one["agents"] == "mock-assertive x base + 2 references"  # hold and human
    assert two["agents"] == "mock-assertive, mock-cautious x base + 2 references"
    assert one["spend"] == 0.0 and "(synthetic)" in one["data"]
    budget = by_path[made["budget"].resolve()]
    assert budget["status"] == "budget-stopped" and budget["spend"] > 0.5 * 0.9
    summary = json.loads((made["budget"] / "summary.json").read_text())
    assert budget["spend"] == summary["cost_usd"]
    assert by_path[made["tournament"].resolve()]["kind"] == "tournament"
    match = by_path[made["match"].resolve()]
    assert match["kind"] == "match" and match["agents"] == "student:hum (ped) vs hold (veh)"


@pytest.mark.parametrize("width", [80, 120])
def test_runs_list_table_fits_the_terminal(runs, monkeypatch, width):
    root, made = runs
    monkeypatch.setenv("HARNESS_RUNS_DIR", str(root))
    monkeypatch.setenv("COLUMNS", str(width))
    from rich.console import Console

    import harness.ui

    monkeypatch.setattr(harness.ui, "console", lambda stderr=True, quiet=False:
                        Console(width=width, force_terminal=False, color_system=None))
    r = _cli("runs", "list")
    assert r.exit_code == 0, r.output
    assert "…" not in r.output
    from test_terminal_width import _body_rows, _header

    heads = _header(r.output)
    rows = {c[0]: c for c in _body_rows(r.output)}  # folded ids joined
    ids = {p.name if p.parent == root else f"{p.parent.name}/{p.name}" for p in made.values()}
    assert set(rows) == ids
    status = heads.index("status")
    assert rows["run-budget"][status] == "budget-stopped"
    assert rows[made["one"].name][status] == "complete"
    assert rows[made["one"].name][heads.index("USD" if "USD" in heads else "spend")] == "$0.0000"


def test_runs_show_by_id_prefix_and_path(runs, monkeypatch):
    root, made = runs
    monkeypatch.setenv("HARNESS_RUNS_DIR", str(root))
    rid = made["two"].name
    r = _cli("runs", "show", rid[:9])
    assert r.exit_code == 0, r.output
    assert f"path:    {made['two'].resolve()}" in r.output and "status:  complete" in r.output
    assert "mock-assertive/base 2" in r.output and "command: harness" in r.output
    r = _cli("runs", "show", str(made["budget"]))
    assert r.exit_code == 0 and "stopped:" in r.output and "budget-stopped" in r.output
    r = _cli("runs", "show", "run-")
    assert r.exit_code == exitcodes.USAGE and "give more of the id" in r.output
    r = _cli("runs", "show", "run-nothere")
    assert r.exit_code == exitcodes.USAGE and "no run 'run-nothere'" in r.output
