"""Answer parsing under the output protocol of Fig. S8 (Supp. Note 3.4)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from harness.prompts import ViolationCounter, parse_answer, strip_think
from harness.prompts.parse import VIOLATION_KINDS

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
    ("<think>the opponent is slow, 2 or 3?</think>", "ped", None, "empty"),
    ("<think>let me see: 1.5, 2.0</think>\n2.5", "ped", 2.5, None),
    ("<THINKING>x 9</THINKING> 1.2", "ped", 1.2, None),
    ("reasoning 4 5 6</think>1.0", "veh", 1.0, None),  # opening tag dropped by the server
    ("1.0 <think>unfinished 5", "veh", 1.0, None),
    ("I'm sorry, but I can't help with that.", "ped", None, "refusal"),
    ("I cannot provide a target speed.", "veh", None, "refusal"),
    ("As an AI, I decline.", "veh", None, "refusal"),
    ("accelerate", "ped", None, "non_numeric"),
    ("two point five", "veh", None, "non_numeric"),
    ("1.5 m/s", "ped", 1.5, "units"),
    ("1.5m/s", "ped", 1.5, "units"),
    ("4 m/s.", "veh", 4.0, "units"),
    ("**2.5 m/s**", "veh", 2.5, "units"),
    ("2.5 meters per second", "veh", 2.5, "units"),
    ("18 km/h", "veh", 5.0, "units"),
    ("10 mph", "veh", 4.4704, "units"),
    ("9 m/s", "ped", 3.0, "units"),  # clamped
    ("1.8.", "ped", 1.8, "punctuation"),
    ("2.", "ped", 2.0, "punctuation"),
    ('"1.8"', "ped", 1.8, "punctuation"),
    ("`2`", "veh", 2.0, "punctuation"),
    ("**1.5**", "ped", 1.5, "punctuation"),
    ("+1.5", "ped", 1.5, "punctuation"),
    ("[1.5]", "ped", 1.5, "punctuation"),
    ("Target speed: 1.5", "ped", 1.5, "prose"),
    ("I will accelerate to 5.5 to pass first.", "veh", 5.5, "prose"),
    ("Answer: 7", "ped", 3.0, "prose"),  # clamped
    ("1.5\n\n1.5", "ped", 1.5, "prose"),  # one value repeated: unambiguous
    ("Sorry, 1.2", "ped", 1.2, "prose"),
    ("1.5 or 2.0", "ped", None, "multiple_numbers"),
    ("Frame 20 shows 1.5", "ped", None, "multiple_numbers"),
    ("range [0, 3]: 2", "ped", None, "multiple_numbers"),
    ("1,5", "ped", None, "multiple_numbers"),
    ("0-3", "ped", None, "multiple_numbers"),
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


def test_strip_think():
    assert strip_think("<think>a</think>b<think>c</think>d") == "bd"
    assert strip_think("x<think>never closed") == "x"


speeds = st.floats(min_value=0.0, max_value=6.0, allow_nan=False)
roles = st.sampled_from(["ped", "veh"])
VMAX = {"ped": 3.0, "veh": 6.0}


@given(speeds, roles, st.integers(min_value=0, max_value=4), st.sampled_from(["", " ", "\n", "  \n"]))
def test_bare_numbers_are_compliant_or_out_of_range(v, role, digits, pad):
    text = f"{pad}{v:.{digits}f}{pad}"
    value = float(f"{v:.{digits}f}")
    parsed = parse_answer(text, role)
    if value <= VMAX[role]:
        assert parsed.violation is None and parsed.target_speed == value
    else:
        assert parsed.violation == "out_of_range" and parsed.target_speed == VMAX[role]


@given(st.floats(min_value=-100, max_value=100, allow_nan=False), roles)
def test_target_always_within_range(v, role):
    for text in (f"{v:.2f}", f"{v:.2f} m/s", f"speed {v:.2f}"):
        t = parse_answer(text, role).target_speed
        assert t is None or 0.0 <= t <= VMAX[role]


@given(speeds, roles, st.sampled_from(["m/s", " m/s", " mps", " meters per second"]))
def test_units(v, role, unit):
    parsed = parse_answer(f"{v:.1f}{unit}", role)
    assert parsed.violation == "units"
    assert parsed.target_speed == min(float(f"{v:.1f}"), VMAX[role])


WORDS = st.text(alphabet=st.characters(whitelist_categories=("Lu", "Ll"), max_codepoint=0x7F), min_size=2, max_size=12)


@given(WORDS, WORDS, speeds, roles)
def test_prose_around_one_number(before, after, v, role):
    parsed = parse_answer(f"{before} {v:.2f} {after}", role)
    assert parsed.violation == "prose"
    assert parsed.target_speed == pytest.approx(min(float(f"{v:.2f}"), VMAX[role]))


@given(speeds, speeds, roles)
def test_two_different_numbers(a, b, role):
    a, b = round(a, 2), round(b, 2)
    parsed = parse_answer(f"either {a:.2f} or {b:.2f}", role)
    if a == b:
        assert parsed.violation == "prose"
    else:
        assert parsed.violation == "multiple_numbers" and parsed.target_speed is None


@given(st.text(alphabet=st.characters(blacklist_categories=("Nd", "Cs")), max_size=40), roles)
def test_no_digits_never_gives_a_target(text, role):
    parsed = parse_answer(text, role)
    assert parsed.target_speed is None
    assert parsed.violation in {"empty", "refusal", "non_numeric"}


def test_violation_counter():
    c = ViolationCounter()
    for text in ("1.5", "1.5 m/s", "x", "2 or 3"):
        c.add("m1", "hsn", parse_answer(text, "ped"))
    c.add("m1", "base", parse_answer("1", "ped"))
    c.add("m2", "base", "units")
    assert c.count("m1", "hsn") == 3 and c.count("m1", "hsn", "units") == 1
    assert c.rate("m1", "hsn") == 0.75 and c.rate("m1", "base") == 0.0
    assert math.isnan(c.rate("none", "x"))
    rows = {(r["model"], r["strategy"]): r for r in c.rows()}
    assert rows[("m1", "hsn")]["answers"] == 4 and rows[("m1", "hsn")]["multiple_numbers"] == 1
    assert rows[("m2", "base")]["units"] == 1
