"""The terminal layouts at 80 and 120 columns (issue 33 item 3): the leaderboard, the preflight,
the usage table and the progress lines fit the console without emptying or cutting a cell;
every value is shown in full and every agent name stays distinguishable."""

from __future__ import annotations

import io
from types import SimpleNamespace

import pytest
from rich.cells import cell_len
from rich.console import Console

from harness.commands.display import RichDisplay, progress_info
from harness.openloop.counters import AgentCounters, RunStats
from harness.openloop.estimate import Estimate
from harness.openloop.preflight import PreflightRow

WIDTHS = (80, 120)
LONG = "openrouter.meta-llama.llama-3.1-70b-instruct"


def _console(width: int) -> tuple[Console, io.StringIO]:
    buf = io.StringIO()
    return Console(file=buf, width=width, color_system=None, force_terminal=False,
                   legacy_windows=False), buf


def _body_rows(text: str) -> list[list[str]]:
    """The cells of a boxed table's body rows (``│ a │ b │``)."""
    rows: list[list[str]] = []
    for ln in text.splitlines():
        if "│" not in ln:
            continue
        cells = _cells(ln, "│")
        if rows and sum(not c for c in cells) > len(cells) // 2:  # a folded cell goes on
            rows[-1] = [a + b for a, b in zip(rows[-1], cells, strict=True)]
        else:
            rows.append(cells)
    return rows


def _cells(line: str, sep: str) -> list[str]:
    """A table line's cells, with or without the outer frame (the compact layout has none)."""
    line = line.rstrip()
    if line.startswith(sep):  # framed: "│ a │ b │"
        line = line[1:-1]
    return [c.strip() for c in line.split(sep)]


def _header(text: str) -> list[str]:
    """The headers (a header wrapped over two lines joined)."""
    lines = [_cells(ln, "┃") for ln in text.splitlines() if "┃" in ln]
    return [" ".join(p for p in parts if p) for parts in zip(*lines, strict=True)]


def _fits(text: str, width: int) -> None:
    assert "…" not in text
    assert max(cell_len(ln) for ln in text.splitlines()) <= width


@pytest.fixture(scope="module")
def long_board(run_factory):
    """A leaderboard whose model names are long (an ad-hoc model named after its litellm
    id) beside short ones."""
    from dataclasses import replace

    from harness.report import build_leaderboard

    results, decisions = run_factory(n=24)
    results = [replace(r, agent=r.agent.replace("m2", LONG), model=LONG)
               if r.agent.startswith("m2/") else r for r in results]
    decisions = [replace(d, agent=d.agent.replace("m2", LONG)) if d.agent.startswith("m2/")
                 else d for d in decisions]
    return build_leaderboard(results, decisions, n_resamples=200, n_boot=50, ablation=False,
                             run_info={"data_name": "synthetic", "synthetic": True})


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("which", ["board", "long_board"])
def test_leaderboard_fits_without_an_empty_or_cut_cell(width, which, request):
    from harness.report.formats import DISPLAY, SHORT_HEADERS, cell, to_rich_table

    lb = request.getfixturevalue(which)
    con, buf = _console(width)
    con.print(to_rich_table(lb, width=width))
    text = buf.getvalue()
    _fits(text, width)
    heads = _header(text)
    keys = {h: k for h, k in DISPLAY} | {s: k for k, s in SHORT_HEADERS.items()}
    assert all(heads) and {"agent", "p̄C", "p̄F"} <= set(heads)
    assert any(h.startswith("Δp̄C") for h in heads) and any(h.startswith("Δp̄F") for h in heads)
    rows = _body_rows(text)
    played = [r for r in lb.rows if r.n_keyframes]
    assert len(rows) == len(played)
    by_agent = {r.agent: r for r in played}
    for cells in rows:
        assert len(cells) == len(heads) and all(cells), cells  # no emptied cell
        row = by_agent[cells[heads.index("agent")]]  # the name in full: distinguishable
        for h, shown in zip(heads, cells, strict=True):
            assert shown == cell(row, keys[h], lb.baseline), (h, shown)  # the whole value
    assert {c[heads.index("agent")] for c in rows} == set(by_agent)
    if width == 80:
        assert "left out at 80 columns:" in " ".join(text.split())


def _plan(models: list[str], checked: bool):
    rows = [PreflightRow(m, "present" if i else "missing OPENAI_API_KEY", 12 * i,
                         "live" if i else "skip", 13_848 * 4, None,
                         reason="" if i else "no key: set OPENAI_API_KEY",
                         check="checked: GET /models (HTTP 200)" if checked and i else "")
            for i, m in enumerate(models)]
    ests = [Estimate(f"{m}/{s}", m, s, "live", calls=13_848, live_calls=13_848,
                     prompt_tokens=2_310, prompt_source="tokenizer",
                     completion_tokens=(1, 2048), cost_usd=(1.47, 1.53 + i))
            for i, m in enumerate(models[1:]) for s in ("base", "scot", "ra", "hsn")]
    return SimpleNamespace(preflight=rows, estimate=lambda: ests, keyframes=[0] * 6924,
                           cadence=SimpleNamespace(n_decisions=2), run_dir="/tmp/run-x",
                           planned_calls=lambda: 13_848 * 8)


@pytest.mark.parametrize("width", WIDTHS)
@pytest.mark.parametrize("checked", [False, True])
def test_preflight_keeps_the_cost_and_the_model_name(width, checked):
    con, buf = _console(width)
    models = ["gpt-5.4-mini", "deepseek-v4-flash", LONG]
    RichDisplay(con).preflight(_plan(models, checked))
    text = buf.getvalue()
    _fits(text, width)
    heads = _header(text)
    rows = {r[0]: r for r in _body_rows(text)}  # a folded name and wrapped texts joined
    assert set(rows) == set(models) and all(heads)
    for cells in rows.values():
        assert cells[heads.index("mode")] in ("live", "skip")
        assert cells[heads.index("calls")] == "55,392"  # a number is never cut
    usd = heads.index("USD" if "USD" in heads else "est. cost")
    assert rows[models[1]][usd] == "$5.88-6.12" and rows[LONG][usd] == "$5.88-10.12"
    assert rows[models[0]][usd] == "–"
    key = heads.index("key" if "key" in heads else "credentials")
    assert rows[models[0]][key].replace(" ", "") == "missingOPENAI_API_KEY"
    if checked:
        check = heads.index("check" if "check" in heads else "endpoint check")
        assert rows[LONG][check].replace(" ", "") == "checked:GET/models(HTTP200)"


@pytest.mark.parametrize("width", WIDTHS)
def test_dry_run_table_fits(width, monkeypatch):
    con, buf = _console(width)
    monkeypatch.setattr("harness.ui.console", lambda stderr=True, quiet=False: con)
    plan = _plan(["none", "deepseek-v4-flash", LONG], False)
    RichDisplay(con).estimates(plan)
    text = buf.getvalue()
    table = "\n".join(ln for ln in text.splitlines() if "│" in ln or "┃" in ln)
    _fits(table, width)  # the totals line after it is soft-wrapped by the terminal
    rows = {r[0]: r for r in _body_rows(table)}  # folded names joined
    assert set(rows) == {f"{m}/{s}" for m in ("deepseek-v4-flash", LONG)
                         for s in ("base", "scot", "ra", "hsn")}
    heads = _header(table)
    for name, cells in rows.items():
        assert cells[heads.index("USD")] == ("$1.47-2.53" if LONG in name else "$1.47-1.53")
        assert cells[heads.index("live")] == "13,848" and cells[heads.index("time")] == "0 s"


@pytest.mark.parametrize("width", WIDTHS)
def test_usage_table_keeps_conditions_distinguishable(width):
    con, buf = _console(width)
    stats = RunStats()
    for i, a in enumerate(("llm:fake-mini/hsn", "llm:fake-mini/base", f"llm:{LONG}/hsn")):
        stats.per_agent[a] = AgentCounters(calls=1200 + i, live_calls=1200, retries=3,
                                           violations=7, cost_usd=0.1234 * (i + 1),
                                           prompt_tokens=2_500_000, completion_tokens=12_345)
    stats.calls, stats.cost_usd = 3603, 0.7404
    stats.prompt_tokens, stats.completion_tokens = 7_500_000, 37_035
    RichDisplay(con).usage(stats)
    text = buf.getvalue()
    _fits(text, width)
    heads = _header(text)
    rows = {r[0]: r for r in _body_rows(text)}  # a folded name joined
    assert set(rows) == {*stats.per_agent, "total"}
    usd = heads.index("USD" if "USD" in heads else "cost $")
    for i, a in enumerate(stats.per_agent):
        assert rows[a][heads.index("calls")] == f"{1200 + i:,}"
        assert rows[a][usd] == f"{0.1234 * (i + 1):.4f}"
        assert "2,500,000" in rows[a] and "12,345" in rows[a]
    assert rows["total"][usd] == "0.7404" and "7,500,000" in rows["total"]


@pytest.mark.parametrize("width", WIDTHS)
def test_progress_line_keeps_the_usd_and_the_budget(width):
    con, buf = _console(width)
    agents = ["human", "llm-model-with-a-long-name/hsn"]
    stats = RunStats()
    stats.per_agent[agents[1]] = AgentCounters(calls=4321, retries=12, violations=3,
                                               cost_usd=1.2345, prompt_tokens=9_876_543,
                                               completion_tokens=54_321, failed=2)
    stats.cost_usd = 3.2
    stats.keyframes_done = {"human": 6924, agents[1]: 2100}
    ledger = SimpleNamespace(stats=stats, planned={a: [0] * 6924 for a in agents},
                             on_progress=None)
    plan = SimpleNamespace(agents=agents, config=SimpleNamespace(max_cost=5.0))
    with RichDisplay(con).playing(plan, ledger):
        ledger.on_progress(stats)
    text = buf.getvalue()
    _fits(text, width)
    (line,) = [ln for ln in text.splitlines() if agents[1] in ln]
    assert "$1.2345" in line and "$3.20/$5.00" in line and "2100/6924" in line
    if width == 120:
        assert "calls 4321" in line and "failed 2" in line


def test_progress_info_shows_only_whole_items():
    c = AgentCounters(calls=12, retries=1, violations=0, cost_usd=0.5, failures={"x": 1})
    full = progress_info(c)
    assert full.startswith("$0.5000") and "(failures: x 1)" in full
    short = progress_info(c, budget=2.0, room=30, spent=0.75)
    assert short == "$0.5000 · run $0.75/$2.00" and len(short) <= 30
    assert progress_info(c, room=18) == "$0.5000  calls 12"
