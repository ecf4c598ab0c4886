"""An unknown price stays unknown (issue 14 "What a user sees"): the accounting records
``None``, usage_summary carries it, the leaderboard shows ``?`` (terminal, Markdown, HTML) and
``null`` (JSON), never ``0.0000``; reference agents keep ``–``."""

from __future__ import annotations

import json
import os
from dataclasses import replace

import pytest

from harness.stats.behaviour import usage_summary
from harness.types import DecisionRecord


def _dec(cost, i=0):
    return DecisionRecord(agent="m/base", keyframe_id=f"k{i}", decision_index=0, role="ped",
                          current_speed=1.0, target_speed=1.0, human_class="con",
                          agent_class="con", prompt_tokens=10, completion_tokens=2,
                          cost_usd=cost, latency_s=1.0, source="live")


def test_accounting_records_an_unknown_price_as_none_not_zero():
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    from harness.providers.accounting import cost_usd
    from harness.providers.registry import ModelSpec

    unknown = ModelSpec(name="nowhere", litellm_model="openai/no-such-model-priced-anywhere")
    assert cost_usd(unknown, object(), 1000, 10) == (None, False)
    priced = ModelSpec(name="priced", litellm_model="openai/no-such-model-priced-anywhere",
                       prices={"input": 1.0, "output": 2.0})
    assert cost_usd(priced, object(), 1000, 10) == (pytest.approx(1000e-6 + 20e-6), True)


def test_usage_summary_carries_unknown():
    known = usage_summary([_dec(0.25, 0), _dec(0.5, 1)])
    assert known.cost_usd == pytest.approx(0.75) and known.unknown_cost_calls == 0
    part = usage_summary([_dec(0.25, 0), _dec(None, 1)])
    assert part.cost_usd is None and part.unknown_cost_calls == 1
    assert part.calls == 2 and part.tokens == 24  # the rest is still counted
    free = usage_summary([_dec(0.0, 0)])  # a known price of 0 is 0, not unknown
    assert free.cost_usd == 0.0


@pytest.fixture(scope="module")
def unknown_board(run_factory):
    from harness.report import build_leaderboard

    results, decisions = run_factory(n=24)
    decisions = [replace(d, cost_usd=None) if d.agent.startswith("m2/") else d
                 for d in decisions]
    return build_leaderboard(results, decisions, run_info={"data_name": "t"},
                             n_resamples=200, n_boot=50, ablation=False)


def test_leaderboard_rows_and_outputs(unknown_board):
    from harness.report.formats import cell, to_csv, to_json, to_markdown, to_text
    from harness.report.html import to_html

    rows = {r.agent: r for r in unknown_board.rows}
    assert rows["m2/base"].cost_usd is None and rows["m2/base"].calls == 48
    assert rows["m1/base"].cost_usd == pytest.approx(48e-4)
    assert cell(rows["m2/base"], "cost_usd") == "?"
    assert cell(rows["m1/base"], "cost_usd") == "0.0048"
    assert cell(rows["hold"], "cost_usd") == "–"  # no model behind it: not applicable

    md = [ln for ln in to_markdown(unknown_board).splitlines() if ln.startswith("| ")]
    head = [c.strip() for c in md[0].strip("|").split("|")]
    col = head.index("cost $")

    def cost_of(agent: str, lines) -> str:
        row = next(ln for ln in lines if f" {agent} " in ln)
        return [c.strip() for c in row.strip("|").split("|")][col]

    assert cost_of("m2/base", md) == "?" and cost_of("m2/hsn", md) == "?"
    assert cost_of("hold", md) == "–"
    text = to_text(unknown_board).splitlines()
    assert "0.0000" not in next(ln for ln in text if "m2/base" in ln)
    js = json.loads(to_json(unknown_board))
    j = {r["agent"]: r for r in js["rows"]}
    assert j["m2/base"]["cost_usd"] is None and j["m2/base"]["calls"] == 48
    assert j["m1/base"]["cost_usd"] == pytest.approx(48e-4)
    html = to_html(unknown_board, figures=False)
    tr = next(t for t in html.split("<tr>") if ">m2/base<" in t)
    assert "<td class=num>?</td>" in tr and "0.0000" not in tr
    import csv

    table = csv.DictReader(ln for ln in to_csv(unknown_board).splitlines()
                           if not ln.startswith("#"))
    c = {r["agent"]: r for r in table}
    assert c["m2/base"]["cost_usd"] == "" and c["m2/base"]["calls"] == "48"  # missing, never 0
    assert float(c["m1/base"]["cost_usd"]) == pytest.approx(48e-4)
