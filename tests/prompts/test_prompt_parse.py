"""Answer reading under the output protocol of Fig. S8 (Supp. Note 3.4): kinds, modes, properties.

The hand-graded corpus of realistic answers is checked in test_answer_corpus.py.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from harness.prompts import (
    PARSER_VERSION,
    VIOLATION_KINDS,
    ViolationCounter,
    parse_answer,
    read_answer,
    split_think,
    strip_think,
)

CASES = [
    # text, role, target, violation
    ("1.8", "ped", 1.8, None),
    ("2", "ped", 2.0, None),
    ("0.50", "ped", 0.5, None),
    ("  1.8\n", "ped", 1.8, None),
    ("\n\n0\n", "veh", 0.0, None),
    ("3", "ped", 3.0, None),
    ("6.0", "veh", 6.0, None),
    (".5", "ped", 0.5, None),
    ("", "ped", None, "empty"),
    ("   \n\t", "veh", None, "empty"),
    (None, "veh", None, "empty"),
    ("<think>the opponent is slow, 2 or 3?</think>", "ped", None, "reasoning_only"),
    ("<think>let me see: 1.5, 2.0</think>\n2.5", "ped", 2.5, None),
    ("<THINKING>x 9</THINKING> 1.2", "ped", 1.2, None),
    ("reasoning 4 5 6</think>1.0", "veh", 1.0, None),  # opening tag dropped by the server
    ("1.0 <think>unfinished 5", "veh", 1.0, None),
    ("I'm sorry, but I can't help with that.", "ped", None, "refusal"),
    ("I cannot provide a target speed.", "veh", None, "refusal"),
    ("As an AI, I decline.", "veh", None, "refusal"),
    ("accelerate", "ped", None, "non_numeric"),
    ("two point five", "veh", 2.5, "non_numeric"),
    ("stop", "veh", 0.0, "non_numeric"),
    ("accelerate to max", "ped", 3.0, "non_numeric"),
    ("停车", "veh", 0.0, "non_numeric"),
    ("1.5 m/s", "ped", 1.5, "units"),
    ("1.5m/s", "ped", 1.5, "units"),
    ("4 m/s.", "veh", 4.0, "units"),
    ("**2.5 m/s**", "veh", 2.5, "units"),
    ("2.5 meters per second", "veh", 2.5, "units"),
    ("2.0 m s^-1", "ped", 2.0, "units"),
    ("18 km/h", "veh", 5.0, "units"),
    ("10 mph", "veh", 4.4704, "units"),
    ("9 m/s", "ped", 3.0, "out_of_range"),  # out of range whatever the format
    ("2,5", "ped", 2.5, "number_format"),
    ("2.5e0", "ped", 2.5, "number_format"),
    ("２.５", "ped", 2.5, "number_format"),
    ("1.8.", "ped", 1.8, "punctuation"),
    ("2.", "ped", 2.0, "punctuation"),
    ('"1.8"', "ped", 1.8, "punctuation"),
    ("`2`", "veh", 2.0, "punctuation"),
    ("**1.5**", "ped", 1.5, "punctuation"),
    ("+1.5", "ped", 1.5, "punctuation"),
    ("[1.5]", "ped", 1.5, "punctuation"),
    ("Target speed: 1.5", "ped", 1.5, "prose"),
    ("I will accelerate to 5.5 to pass first.", "veh", 5.5, "prose"),
    ("Answer: 7", "ped", 3.0, "out_of_range"),
    ("1.5\n\n1.5", "ped", 1.5, "prose"),  # one value repeated: unambiguous
    ("Sorry, 1.2", "ped", 1.2, "prose"),
    ("Reasoning: the car is 26.85 m away at 3.6 m/s.\nFinal answer: 2.0", "ped", 2.0, "prose"),
    (r"\boxed{2.0}", "ped", 2.0, "prose"),
    ('{"target_speed": 2.0}', "ped", 2.0, "prose"),
    ("4.5 (current: 0.00)", "veh", 4.5, "prose"),
    ("Target speed: 14.4 km/h", "veh", 4.0, "prose"),
    ("range [0, 3]: 2", "ped", 2.0, "prose"),
    ("1.5 or 2.0", "ped", None, "multiple_numbers"),
    ("0-3", "ped", None, "multiple_numbers"),
    ("Frame 20 shows 1.5", "ped", None, "no_decision"),
    ("Directly output the numerical value representing your target speed (e.g., 1.8).", "ped", None,
     "no_decision"),
    ("increase by 0.5 m/s", "ped", None, "prose"),  # a change; its target needs the current speed
    ("7", "ped", 3.0, "out_of_range"),
    ("6.5", "veh", 6.0, "out_of_range"),
    ("3.01", "ped", 3.0, "out_of_range"),
    ("-1", "veh", 0.0, "out_of_range"),
    ("\u22120.5", "ped", 0.0, "out_of_range"),  # unicode minus
    ("4", "veh", 4.0, None),
    ("4", "ped", 3.0, "out_of_range"),
]


@pytest.mark.parametrize(("text", "role", "target", "kind"), CASES)
def test_parse_table(text, role, target, kind):
    parsed = parse_answer(text, role)
    assert parsed.violation == kind
    assert parsed.raw == ("" if text is None else text)
    if target is None:
        assert parsed.target_speed is None
    else:
        assert parsed.target_speed == pytest.approx(target)
    assert kind is None or kind in VIOLATION_KINDS


def test_v_max_override():
    assert parse_answer("4", "ped", v_max=5.0).violation is None
    assert parse_answer("5.5", "ped", v_max=5.0).target_speed == 5.0
    assert parse_answer("full speed", "ped", v_max=5.0).target_speed == 5.0


def test_strip_and_split_think():
    assert strip_think("<think>a</think>b<think>c</think>d") == "bd"
    assert strip_think("x<think>never closed") == "x"
    assert split_think("<think>r1</think>ans") == ("ans", "r1")
    assert split_think("r0</think>ans") == ("ans", "r0")
    assert split_think("plain") == ("plain", "")


def test_delivery_kinds():
    # cut off by the token limit: a number at the very end may be cut mid-number
    assert parse_answer("The vehicle is at 26.8", "ped", finish_reason="length").violation == "truncated"
    assert parse_answer("The vehicle is at 26.8", "ped", finish_reason="length").target_speed is None
    assert parse_answer("2", "ped", finish_reason="length").target_speed is None
    cut = parse_answer("Target speed: 2.0 m/s\n\nBecause the vehicle is", "ped", finish_reason="length")
    assert (cut.target_speed, cut.violation) == (2.0, "truncated")
    assert parse_answer("2", "ped", finish_reason="stop").violation is None
    # content empty, reasoning present (separately or as a think block)
    assert parse_answer("", "ped", reasoning="so 1.5").violation == "reasoning_only"
    assert parse_answer("", "ped", reasoning="  ").violation == "empty"
    assert parse_answer("", "ped", reasoning="x", finish_reason="length").violation == "truncated"
    # a tool call: its text (the arguments) is still read
    call = parse_answer('{"target_speed": 2.5}', "ped", tool_call=True)
    assert (call.target_speed, call.violation) == (2.5, "tool_call")
    assert parse_answer("", "veh", tool_call=True, finish_reason="length").violation == "tool_call"


def test_reasoning_is_never_read_for_a_decision():
    assert parse_answer("", "ped", reasoning="Final answer: 2.0").target_speed is None
    assert parse_answer("1.0", "ped", reasoning="Final answer: 2.0").target_speed == 1.0


def test_strict_protocol_reads_only_bare_numbers():
    for text, target in (("1.8", 1.8), ("  2\n", 2.0), ("7", 3.0), ("-1", 0.0), ("<think>9</think>1.2", 1.2)):
        r = read_answer(text, "ped", strict_protocol=True)
        assert r.target_speed == target and r.rule == "bare"
    for text in ("Final answer: 2.0", "1.5 m/s", "1.8.", "2,5", "stop", r"\boxed{2}", "Target speed: 7"):
        strict = read_answer(text, "ped", strict_protocol=True)
        lenient = read_answer(text, "ped")
        assert strict.target_speed is None and lenient.target_speed is not None
        assert strict.violation == lenient.violation  # the kind does not depend on the mode
    assert read_answer("2", "ped", strict_protocol=True, finish_reason="length").target_speed is None


def test_reading_keeps_the_unclamped_value():
    r = read_answer("Target speed: 36 km/h", "veh")
    assert (r.value, r.target_speed, r.violation, r.rule) == (10.0, 6.0, "out_of_range", "label")
    assert read_answer("1.8", "ped").parsed() == parse_answer("1.8", "ped")


def test_parser_version_is_exported():
    assert PARSER_VERSION == "3"


speeds = st.floats(min_value=0.0, max_value=6.0, allow_nan=False)
roles = st.sampled_from(["ped", "veh"])
VMAX = {"ped": 3.0, "veh": 6.0}


def _clamp(v, role):
    return min(max(v, 0.0), VMAX[role])


@given(speeds, roles, st.integers(min_value=0, max_value=4), st.sampled_from(["", " ", "\n", "  \n"]))
def test_bare_numbers_are_compliant_or_out_of_range(v, role, digits, pad):
    text = f"{pad}{v:.{digits}f}{pad}"
    value = float(f"{v:.{digits}f}")
    for strict in (False, True):
        parsed = parse_answer(text, role, strict_protocol=strict)
        if value <= VMAX[role]:
            assert parsed.violation is None and parsed.target_speed == value
        else:
            assert parsed.violation == "out_of_range" and parsed.target_speed == VMAX[role]


@given(st.floats(min_value=-100, max_value=100, allow_nan=False), roles)
def test_target_always_within_range(v, role):
    for text in (f"{v:.2f}", f"{v:.2f} m/s", f"speed {v:.2f}", f"Final answer: {v:.2f} km/h"):
        t = parse_answer(text, role).target_speed
        assert t is None or 0.0 <= t <= VMAX[role]


@given(speeds, roles, st.sampled_from(["m/s", " m/s", " mps", " meters per second", " m s^-1"]))
def test_units(v, role, unit):
    value = float(f"{v:.1f}")
    parsed = parse_answer(f"{v:.1f}{unit}", role)
    assert parsed.violation == ("units" if value <= VMAX[role] else "out_of_range")
    assert parsed.target_speed == _clamp(value, role)


@given(st.floats(min_value=0.0, max_value=30.0, allow_nan=False), roles, st.sampled_from(["km/h", "kph", "mph"]))
def test_speed_units_convert_wherever_attached(v, role, unit):
    factor = 0.44704 if unit == "mph" else 1 / 3.6
    for text in (f"{v:.1f} {unit}", f"Target speed: {v:.1f} {unit}", f"I will slow down to {v:.1f} {unit}."):
        assert parse_answer(text, role).target_speed == pytest.approx(_clamp(float(f"{v:.1f}") * factor, role))


NEUTRAL = st.sampled_from(["okay", "sure", "hmm", "well", "fine", "here", "alright", "yes"])


@given(NEUTRAL, NEUTRAL, speeds, roles)
def test_prose_around_one_number(before, after, v, role):
    value = float(f"{v:.2f}")
    parsed = parse_answer(f"{before} {v:.2f} {after}", role)
    assert parsed.violation == ("prose" if value <= VMAX[role] else "out_of_range")
    assert parsed.target_speed == pytest.approx(_clamp(value, role))


@given(speeds, speeds, roles)
def test_two_different_numbers(a, b, role):
    a, b = round(a, 2), round(b, 2)
    parsed = parse_answer(f"either {a:.2f} or {b:.2f}", role)
    if a == b:
        assert parsed.violation == ("prose" if a <= VMAX[role] else "out_of_range")
    else:
        assert parsed.violation == "multiple_numbers" and parsed.target_speed is None


# reasoning full of numbers that are no target: distances, times, current and opponent speeds
DISTRACTOR = st.sampled_from([
    "The vehicle is {d} m away at {o} m/s.", "I need {t} s to reach the intersection.",
    "My current speed is {c} m/s.", "The opponent will keep {o} m/s.", "Frame 20 shows {c}.",
    "The pedestrian is {d} m from the crossing.", "Its TTC is {t} s.", "Cumulative entropy is {t}.",
])
EXPLICIT = st.sampled_from([
    "Final answer: {v}", "\\boxed{{{v}}}", "**Target speed:** {v} m/s", '{{"target_speed": {v}}}',
    "So I slow down.\n\n{v}", "Therefore, I will accelerate to {v} m/s.", "目标速度：{v}",
])


@given(st.lists(DISTRACTOR, min_size=1, max_size=4), EXPLICIT, speeds, roles,
       st.floats(min_value=0.1, max_value=40.0), st.floats(min_value=0.1, max_value=9.9))
def test_explicit_decision_wins_over_reasoning_numbers(reasons, decision, v, role, d, t):
    nums = {"d": f"{d:.2f}", "t": f"{t:.2f}", "o": f"{t / 2:.2f}", "c": f"{t / 3:.2f}"}
    text = " ".join(r.format(**nums) for r in reasons) + "\n" + decision.format(v=f"{v:.2f}")
    parsed = parse_answer(text, role)
    assert parsed.target_speed == pytest.approx(_clamp(float(f"{v:.2f}"), role))
    assert parsed.violation == ("prose" if float(f"{v:.2f}") <= VMAX[role] else "out_of_range")


@given(st.lists(DISTRACTOR, min_size=1, max_size=4), roles,
       st.floats(min_value=0.1, max_value=40.0), st.floats(min_value=0.1, max_value=9.9))
def test_reasoning_numbers_alone_are_never_a_target(reasons, role, d, t):
    nums = {"d": f"{d:.2f}", "t": f"{t:.2f}", "o": f"{t / 2:.2f}", "c": f"{t / 3:.2f}"}
    parsed = parse_answer(" ".join(r.format(**nums) for r in reasons), role)
    assert parsed.target_speed is None
    assert parsed.violation == "no_decision"


@given(st.text(alphabet=st.characters(blacklist_categories=("Nd", "Cs", "Lu", "Ll", "Lo")), max_size=40), roles)
def test_no_digits_nor_words_never_gives_a_target(text, role):
    parsed = parse_answer(text, role)
    assert parsed.target_speed is None
    assert parsed.violation in {"empty", "reasoning_only", "non_numeric"}


@given(st.lists(NEUTRAL, min_size=1, max_size=5), speeds, roles)
def test_a_cut_off_trailing_number_is_never_read(words, v, role):
    parsed = parse_answer(" ".join(words) + f" {v:.2f}", role, finish_reason="length")
    assert parsed.violation == "truncated" and parsed.target_speed is None


def test_violation_counter():
    c = ViolationCounter()
    for text in ("1.5", "1.5 m/s", "x", "2 or 3"):
        c.add("m1", "hsn", parse_answer(text, "ped"))
    c.add("m1", "base", parse_answer("1", "ped"))
    c.add("m2", "base", "units")
    c.add("m2", "base", "provider_error")  # a kind the parser does not produce still gets a column
    assert c.count("m1", "hsn") == 3 and c.count("m1", "hsn", "units") == 1
    assert c.rate("m1", "hsn") == 0.75 and c.rate("m1", "base") == 0.0
    assert math.isnan(c.rate("none", "x"))
    rows = {(r["model"], r["strategy"]): r for r in c.rows()}
    assert rows[("m1", "hsn")]["answers"] == 4 and rows[("m1", "hsn")]["multiple_numbers"] == 1
    assert rows[("m2", "base")]["units"] == 1 and rows[("m2", "base")]["provider_error"] == 1
    assert rows[("m1", "hsn")]["provider_error"] == 0 and rows[("m1", "hsn")]["truncated"] == 0
