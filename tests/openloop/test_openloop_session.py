"""LLMSetup: one decision = render -> provider -> parse; budget counts live spend only."""

from __future__ import annotations

import asyncio

import pytest
from openloop_helpers import make_data

from harness.openloop.accounting import BudgetExceeded, LLMSetup
from harness.prompts import load_registry, sample_context
from harness.types import Completion, Usage


class FakeClient:
    def __init__(self, text: str, source: str, cost: float):
        self.text, self.source, self.cost = text, source, cost
        self.prompts = []

    async def complete(self, model, prompt, *, meta):
        self.prompts.append((model, prompt, dict(meta)))
        return Completion(self.text, None, Usage(10, 2, self.cost, 0.1), self.source, "k")


def _decide(setup, model, strategy):
    pol = setup.llm_policy(model, strategy)
    ctx = sample_context("veh")
    return lambda: asyncio.run(pol.decide(ctx, {"keyframe_id": "kf", "decision_index": 0}))


def test_decision_is_parsed_and_meta_names_the_call():
    client = FakeClient("I will go 7.5 m/s", "live", 0.01)
    setup = LLMSetup.for_data(load_registry([]), client, make_data())
    dec = _decide(setup, "m", "hsn")()
    assert dec.target_speed == 6.0 and dec.violation is not None  # clamped to the vehicle's v_max
    _, prompt, meta = client.prompts[0]
    assert prompt.template_id == "hsn"
    assert meta == {"strategy": "hsn", "keyframe_id": "kf", "decision_index": 0}
    st = setup.stats
    assert st.calls == 1 and st.violations == 1 and st.cost_usd == pytest.approx(0.01)


def test_budget_counts_live_spend_only():
    data = make_data()
    replay = LLMSetup.for_data(load_registry([]), FakeClient("1.0", "cassette", 5.0), data, max_cost=1.0)
    decide = _decide(replay, "m", "base")
    for _ in range(3):
        decide()  # recorded costs are not spent again
    live = LLMSetup.for_data(load_registry([]), FakeClient("1.0", "live", 0.6), data, max_cost=1.0)
    decide = _decide(live, "m", "base")
    decide()
    decide()
    with pytest.raises(BudgetExceeded):
        decide()
