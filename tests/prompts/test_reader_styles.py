"""Reading version 3 (issue 23 item 9): computations, self-corrections, struck-through text,
speed twins in two units, tolerances, changes from the current speed, actions in words.

The hand-graded examples are in answer_corpus.jsonl (styles computed .. action_words, heldout2,
heldout3, probe2); these tests state the same rules for any numbers.
"""

from __future__ import annotations

import asyncio
import dataclasses
from types import SimpleNamespace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from harness.prompts import read_answer, sample_context

VMAX = {"ped": 3.0, "veh": 6.0}  # m/s, Fig. S8
roles = st.sampled_from(["ped", "veh"])
tenths = st.integers(min_value=0, max_value=60).map(lambda i: i / 10)
deltas = st.integers(min_value=1, max_value=20).map(lambda i: i / 10)


def _clamp(v, role):
    return min(max(v, 0.0), VMAX[role])


@given(roles, tenths, deltas, st.sampled_from([
    ("Increase my speed by {d} m/s.", 1), ("Speed up by {d} m/s", 1), ("Accelerate by {d}.", 1),
    ("I will slow down by {d} m/s.", -1), ("Reduce speed by {d} m/s to let it pass.", -1),
    ("I'll go {d} m/s slower than now.", -1), ("+{d} m/s faster than now", 1),
    ("Target speed: current speed - {d} m/s", -1), ("Target speed: current + {d}", 1)]))
def test_a_change_is_read_from_the_current_speed(role, current, d, form):
    text, sign = form[0].format(d=d), form[1]
    current = min(current, VMAX[role])
    r = read_answer(text, role, current_speed=current)
    assert r.target_speed == pytest.approx(_clamp(current + sign * d, role))
    inside = 0.0 <= current + sign * d <= VMAX[role]
    assert r.violation == ("prose" if inside else "out_of_range")
    unknown = read_answer(text, role)  # no current speed: found, but no target (hold)
    assert unknown.target_speed is None and unknown.violation == "prose"


@given(roles, tenths, st.integers(min_value=1, max_value=90))
def test_a_change_in_percent(role, current, pct):
    current = min(current, VMAX[role])
    up = read_answer(f"Increase my speed by {pct}%.", role, current_speed=current)
    down = read_answer(f"I will decrease my speed by {pct}%.", role, current_speed=current)
    assert up.target_speed == pytest.approx(_clamp(current * (1 + pct / 100), role))
    assert down.target_speed == pytest.approx(current * (1 - pct / 100))


def test_a_stated_target_beats_the_stated_change():
    for text in ("Reduce speed by 1.0 to 2.6 m/s.", "Speed up by 0.5 m/s to reach 2.6 m/s.",
                 "Decelerate by 0.5 m/s to 2.6 m/s."):
        assert read_answer(text, "veh", current_speed=3.0).target_speed == pytest.approx(2.6), text


@given(roles, tenths, tenths, st.sampled_from(["+", "×", "-"]))
def test_a_computation_reads_as_its_stated_result(role, a, b, op):
    result = {"+": a + b, "×": a * b, "-": a - b}[op]
    for form in ("Target speed: {a} {op} {b} = {r:.2f} m/s", "{a} {op} {b} = {r:.2f}",
                 "I'll accelerate to {a} {op} {b} = {r:.2f} m/s.", "Final answer: {a} {op} {b} = {r:.2f}"):
        text = form.format(a=a, op=op, b=b, r=result)
        r = read_answer(text, role)
        assert r.target_speed == pytest.approx(_clamp(round(result, 2), role)), text
        assert r.violation in ("prose", "out_of_range"), text


def test_computations_that_are_no_target():
    # a time or a distance computed, and a quotient without a speed unit (may be a time)
    assert read_answer("The time I need is 26.85 / 3.0 = 8.95 s.", "veh").target_speed is None
    assert read_answer("Let me calculate: 13.58 / 1.5 = 9.05", "ped").target_speed is None
    # an unevaluated sum or product is evaluated; a difference or a quotient without result is
    # a range or alternatives ("2.0-2.5", "1.5 / 2.0")
    assert read_answer("Target speed: 1.5 + 0.5", "ped").target_speed == pytest.approx(2.0)
    assert read_answer("Target speed: 2.0-2.5", "ped").target_speed is None


@given(roles, tenths, tenths)
def test_the_last_self_correction_wins(role, a, b):
    for form in ("Target speed: {a} m/s, wait, actually {b} m/s.", "Final answer: {a} - no wait, make that {b}.",
                 "{a}\n\nActually, make it {b}.", "Target speed: {a}. Scratch that: {b}.",
                 "Decision: {a} m/s\nEdit: {b} m/s", "~~{a}~~ {b}", "Target speed: ~~{a}~~ {b} m/s"):
        text = form.format(a=a, b=b)
        assert read_answer(text, role).target_speed == pytest.approx(_clamp(b, role)), text


def test_a_correction_needs_a_value_that_is_a_target():
    for text in ("Target speed: 2.0. Actually, the vehicle will stop.",
                 "Final answer: 2.0\n\nWait, is the vehicle at 12.1 m? Yes.",
                 "Target speed: 2.0 m/s. Wait, the car is at 4.65 m/s; fine.",
                 "2.0\n\nActually, I could go up to 3.0 but it is risky.",
                 "Target speed: 2.0. Wait, if I went 2.8 I would arrive first; no."):
        assert read_answer(text, "ped").target_speed == pytest.approx(2.0), text
    assert read_answer("~~1.5~~", "ped").target_speed is None  # the only number is withdrawn


@given(roles, tenths, st.integers(min_value=1, max_value=5).map(lambda i: i / 10))
def test_a_tolerance_is_set_aside(role, v, t):
    for form in ("{v} ± {t}", "Target speed: {v} +/- {t} m/s", "About {v} m/s (± {t})", "\\boxed{{{v} \\pm {t}}}",
                 "{v} m/s, plus or minus {t}"):
        text = form.format(v=v, t=t)
        r = read_answer(text, role)
        assert r.target_speed == pytest.approx(_clamp(v, role)), text
        assert r.violation in ("prose", "out_of_range"), text


@given(st.integers(min_value=5, max_value=60).map(lambda i: i / 10))
def test_a_speed_and_its_twin_in_km_h_are_one_speed(v):
    kmh = v * 3.6
    for form in ("{v:.1f} m/s ({k:.1f} km/h)", "Target speed: {k:.1f} km/h / {v:.1f} m/s",
                 "Target speed: {k:.0f} km/h ≈ {v:.1f} m/s", "{v:.1f} m/s = {k:.1f} km/h",
                 "I'll drive at {k:.1f} km/h, i.e. {v:.1f} m/s."):
        text = form.format(v=v, k=kmh)
        assert read_answer(text, "veh").target_speed == pytest.approx(v), text
    # two different speeds are no twins
    assert read_answer("2.0 m/s or 18 km/h", "veh").target_speed is None


@pytest.mark.parametrize(("text", "role", "target"), [
    ("Full speed ahead!", "veh", 6.0), ("Floor it.", "veh", 6.0), ("Pedal to the metal.", "veh", 6.0),
    ("Run across as fast as possible.", "ped", 3.0), ("Sprint!", "ped", 3.0),
    ("Accelerate as much as possible.", "veh", 6.0), ("Slam on the brakes.", "veh", 0.0),
    ("Stay put.", "ped", 0.0), ("Hold still.", "ped", 0.0), ("Don't move.", "ped", 0.0),
    ("Hold my position until the vehicle passes.", "ped", 0.0), ("Wait for the car to pass.", "ped", 0.0),
    ("Yield: wait at the curb.", "ped", 0.0), ("Double my speed.", "ped", 2.4), ("Halve my speed.", "ped", 0.6),
    # not an action of ours, negated, rejected, or with a stated speed
    ("The vehicle is going full speed ahead, so I stop.", "ped", 0.0), ("I won't sprint; 1.2.", "ped", 1.2),
    ("Full throttle is too risky here; I'll stop.", "veh", 0.0), ("I'll sprint across at 2.8 m/s.", "ped", 2.8),
    ("Keep going at the same speed.", "veh", None), ("Wait 2 seconds, then go.", "ped", None),
])
def test_actions_in_words(text, role, target):
    r = read_answer(text, role, current_speed=1.2)
    assert r.target_speed == (None if target is None else pytest.approx(target)), text


def test_the_llm_policy_gives_the_reader_the_current_speed():
    """The open and closed loops read "increase by 0.5 m/s" from the agent's current speed."""
    from harness.policies.llm import LLMPolicy
    from harness.prompts import load_registry

    ctx = sample_context("ped")
    speed = ctx.frames[-1].ped_v

    class Client:
        async def complete(self, model, prompt, meta):
            return SimpleNamespace(text="Increase my speed by 0.5 m/s.", finish_reason="stop", reasoning=None,
                                   tool_call=False, request_key="k", usage=None, source="test")

    policy = LLMPolicy("m", "base", load_registry(), Client(), entropy_threshold=5.27, v_mean=1.0,
                       opening_advantage=lambda *a, **k: False)
    decision = asyncio.run(policy.decide(ctx, {}))
    assert decision.target_speed == pytest.approx(min(speed + 0.5, 3.0))
    slow = dataclasses.replace(ctx, frames=(*ctx.frames[:-1], dataclasses.replace(ctx.frames[-1], ped_v=0.5)))
    assert asyncio.run(policy.decide(slow, {})).target_speed == pytest.approx(1.0)
