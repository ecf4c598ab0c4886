"""LLMSetup: one decision = render -> provider -> parse; budget counts live spend only."""

from __future__ import annotations

import asyncio

import pytest

from harness.openloop.runner import BudgetExceeded, LLMCondition, RunStats
from harness.openloop.session import LLMSetup
from harness.prompts import load_registry, sample_context
from harness.types import Completion, DecisionRequest, Usage


class FakeClient:
    def __init__(self, text: str, source: str, cost: float):
        self.text, self.source, self.cost = text, source, cost
        self.prompts = []

    async def complete(self, model, prompt, *, meta):
        self.prompts.append((model, prompt, dict(meta)))
        return Completion(self.text, None, Usage(10, 2, self.cost, 0.1), self.source, "k")


def _req():
    ctx = sample_context("veh")
    return DecisionRequest("kf", 0, "veh", ctx.frames[-1].veh_v, ctx)


def test_decision_is_parsed_and_meta_names_the_call():
    client = FakeClient("I will go 7.5 m/s", "live", 0.01)
    setup = LLMSetup(load_registry([]), client)
    stats = RunStats()
    dec = asyncio.run(setup.make_decide(LLMCondition("m", "hsn", "live"), stats)(_req()))
    assert dec.target_speed == 6.0 and dec.violation is not None  # clamped to the vehicle's v_max
    _, prompt, meta = client.prompts[0]
    assert prompt.template_id == "hsn"
    assert meta == {"strategy": "hsn", "keyframe_id": "kf", "decision_index": 0}
    assert stats.calls == 1 and stats.violations == 1 and stats.cost_usd == pytest.approx(0.01)


def test_budget_counts_live_spend_only():
    replay = LLMSetup(load_registry([]), FakeClient("1.0", "cassette", 5.0), max_cost=1.0)
    decide = replay.make_decide(LLMCondition("m", "base", "replay"), RunStats())
    for _ in range(3):
        asyncio.run(decide(_req()))  # recorded costs are not spent again
    live = LLMSetup(load_registry([]), FakeClient("1.0", "live", 0.6), max_cost=1.0)
    decide = live.make_decide(LLMCondition("m", "base", "live"), RunStats())
    asyncio.run(decide(_req()))
    asyncio.run(decide(_req()))
    with pytest.raises(BudgetExceeded):
        asyncio.run(decide(_req()))
