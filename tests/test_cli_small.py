"""Small command-line items of issue 33 item 7: help texts as written (``harness[ray]``, no
``<bool>`` on flags), ``leaderboard``'s usage, ``--sort`` suggestions, the price columns of
``models list``, ``policies list`` without markup, ``outcome info`` without another machine's
paths, and the fake server run as a module without runpy's warning."""

from __future__ import annotations

import json
import subprocess
import sys

from typer.testing import CliRunner

from harness import exitcodes


def _cli(*args, env=None):
    from harness.cli import app

    return CliRunner().invoke(app, [str(a) for a in args], env=env)


def test_help_shows_brackets_and_no_bool_on_flags():
    r = _cli("run", "--help", env={"COLUMNS": "200"})
    assert r.exit_code == 0
    assert "pip install 'harness[ray]'" in r.output
    assert "<bool>" not in r.output and "--offline" in r.output
    r = _cli("tournament", "--help", env={"COLUMNS": "200"})
    assert "'harness[ray]'" in r.output and "<bool>" not in r.output


def test_leaderboard_usage_has_no_subcommand():
    r = _cli("leaderboard", "--help", env={"COLUMNS": "200"})
    assert r.exit_code == 0
    usage = next(ln for ln in r.output.splitlines() if "Usage:" in ln)
    assert "COMMAND" not in usage and "[ARGS]" not in usage


def test_sort_takes_the_columns_names_and_suggests_the_nearest():
    from harness.commands.leaderboard import SORT_NAMES, sort_column
    from harness.report import COLUMNS

    assert sort_column("pC", COLUMNS) == "p_c" and sort_column("p̄F", COLUMNS) == "p_f"
    assert sort_column("cost", COLUMNS) == "cost_usd" and sort_column("tier", COLUMNS) == "tier"
    r = _cli("leaderboard", ".", "--sort", "cots")
    assert r.exit_code == exitcodes.USAGE
    line = r.output.strip().splitlines()[-1]
    assert "did you mean cost?" in line and ", ".join(SORT_NAMES) in line
    assert "latency_p50_s, latency_p95_s, tier" not in line  # not the 40 internal fields


def test_models_list_has_prices_per_million_tokens(monkeypatch):
    from rich.console import Console

    import harness.ui
    from harness.providers.pricemap import map_prices

    r = _cli("models", "list", "--json")
    specs = {m["name"]: m for m in json.loads(r.output)}
    monkeypatch.setattr(harness.ui, "console", lambda stderr=True, quiet=False:
                        Console(width=300, color_system=None))
    r = _cli("models", "list")
    assert r.exit_code == 0 and "USD / 1M in" in r.output and "USD / 1M out" in r.output
    p = map_prices(specs["gpt-5.4-mini"]["litellm_model"])
    assert p is not None
    row = next(ln for ln in r.output.splitlines() if "gpt-5.4-mini" in ln)
    assert f"{p[0]:,.4g}" in row and f"{p[1]:,.4g}" in row
    mock = next(ln for ln in r.output.splitlines() if "mock-assertive" in ln)
    assert [c.strip() for c in mock.split("│")][-4:-2] == ["0", "0"]  # the registry's price


def test_policies_list_shows_names_as_written():
    r = _cli("policies", "list", env={"COLUMNS": "250"})
    assert r.exit_code == 0
    assert "llm:<model>/<strategy>" in r.output and "student:<dir>" in r.output


def test_outcome_info_shows_no_foreign_path():
    from harness.commands.outcome import shown_path
    from harness.paths import repo_root

    r = _cli("outcome", "info")
    assert r.exit_code == 0, r.output
    meta = json.loads(r.output)
    assert meta["path"].startswith("<package>/")
    assert not str(meta.get("data_dir", "")).startswith("/")
    assert shown_path(str(repo_root() / "a" / "b")) == "<package>/a/b"
    assert shown_path("/elsewhere/x/y/z") == "<training machine>/y/z"


def test_fake_server_module_runs_without_runpy_warning():
    r = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-m",
                        "harness.testing.fake_server", "--help"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "RuntimeWarning" not in r.stderr
