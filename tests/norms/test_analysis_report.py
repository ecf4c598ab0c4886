"""`harness norms analyze`: progress on every step and a readable summary.md (issue 14)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from harness.norms.analysis import (
    ANALYZE_STEPS,
    DATA_FILES,
    FINDING_TITLES,
    PLOT_FILES,
    analyze,
    summary_markdown,
    write_analysis,
)


@pytest.fixture(scope="module")
def analysis(tiny_model, sep_ds):
    model, _ = tiny_model
    calls = []
    a = analyze(sep_ds, model, n_points=20, progress=lambda d, t: calls.append((d, t)))
    return a, calls


def test_analyze_reports_every_step(analysis):
    _, calls = analysis
    assert calls == [(i, ANALYZE_STEPS) for i in range(1, ANALYZE_STEPS + 1)]


def test_write_analysis_reports_every_file(analysis, tmp_path):
    a, _ = analysis
    calls = []
    files = write_analysis(a, tmp_path, plots=True, progress=lambda d, t: calls.append((d, t)))
    total = len(DATA_FILES) + len(PLOT_FILES)
    assert calls == [(i, total) for i in range(1, total + 1)]
    assert sorted(f.name for f in files) == sorted(DATA_FILES + PLOT_FILES)
    assert all(f.is_file() and f.stat().st_size > 0 for f in files)


def test_summary_is_a_readable_report(analysis):
    a, _ = analysis
    md = summary_markdown(a)
    assert "{" not in md and "}" not in md  # no JSON dump
    assert "> **The data are synthetic**" in md  # the toy set is marked synthetic
    for key, v in a.findings.items():
        row = next(ln for ln in md.splitlines() if ln.startswith(f"| {FINDING_TITLES[key]} |"))
        assert ("| yes |" in row) == bool(v["holds"])
    pot = a.findings["passing_order_follows_advantage"]
    for factor in ("position", "speed"):
        bal = pot[factor]["proportions"]["balanced"]
        if bal == bal:  # not NaN
            assert f"balanced {100 * bal:.1f} %" in md
    for section in ("## Findings (Results 2.3)", "## Games and cumulative entropy per category",
                    "## Vehicle first by initial advantage", "## Files"):
        assert section in md
    n_c1 = int((a.categories == 0).sum())
    assert any(ln.startswith(f"| C1 | {n_c1:,} |") for ln in md.splitlines())
    # every row of every table has the same number of cells as its header
    tables, cur = [], []
    for ln in md.splitlines() + [""]:
        if ln.startswith("|"):
            cur.append(ln)
        elif cur:
            tables.append(cur)
            cur = []
    for t in tables:
        widths = {ln.count("|") for ln in t}
        assert len(widths) == 1, t


def test_cli_shows_progress_for_each_step(tiny_model, sep_ds, tmp_path, monkeypatch):
    from harness.cli import app
    from harness.data import write_dataset

    model, _ = tiny_model
    data = write_dataset(sep_ds, tmp_path / "data")
    model.save(tmp_path / "model")
    res = CliRunner().invoke(app, ["norms", "analyze", str(data), "--out", str(tmp_path / "o"),
                                   "--model", str(tmp_path / "model"), "--points", "20",
                                   "--no-plots"])
    assert res.exit_code == 0, res.output
    err = res.stderr
    for step in ("recorded frames", "Fig. 3 analysis", "writing"):
        assert step in err, (step, err)
    assert json.loads((tmp_path / "o" / "findings.json").read_text())["synthetic"] is True
