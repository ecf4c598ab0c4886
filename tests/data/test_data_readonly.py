"""Loading the shipped demo data (the README's offline replay) writes nothing into the checkout."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness.data import load_dataset

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "cassettes" / "demo"
#: Tool caches of the test run itself (pytest, hypothesis, ruff, bytecode) are not the harness's.
TOOL_CACHES = ("__pycache__", ".pytest_cache", ".hypothesis", ".ruff_cache", ".egg-info")

pytestmark = pytest.mark.skipif(
    shutil.which("git") is None or not (REPO / ".git").exists() or not (DEMO / "data" / "games.csv").exists(),
    reason="needs a git checkout with the demo data",
)


def _tree_state() -> list[str]:
    """Changed, untracked and ignored paths of the checkout (tool caches left out)."""
    out = subprocess.run(["git", "status", "--porcelain", "--ignored", "--untracked-files=all"],
                         cwd=REPO, capture_output=True, text=True, check=True).stdout
    return sorted(ln for ln in out.splitlines() if not any(c in ln for c in TOOL_CACHES))


def test_demo_load_and_data_commands_leave_the_checkout_clean(tmp_path, monkeypatch):
    from harness.commands.data import app as data_app
    from harness.commands.templates import app as templates_app

    before = _tree_state()
    data = DEMO / "data"
    ds = load_dataset(data, cache=True)  # what `harness run --data cassettes/demo/data` calls
    assert len(ds) > 0 and ds.synthetic
    runner = CliRunner()
    for args in (["verify", str(data)], ["summary", str(data), "--head", "0"],
                 ["keyframes", str(data), "--count", "3", "--out", str(tmp_path / "kf.csv")]):
        res = runner.invoke(data_app, args)
        assert res.exit_code == 0, (args, res.output)
    for args in (["list"], ["validate"], ["render", "hsn"]):
        res = runner.invoke(templates_app, args)
        assert res.exit_code == 0, (args, res.output)
    assert _tree_state() == before
    assert not (data / ".cache.npz").exists()
