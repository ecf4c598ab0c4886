"""Pieces shared by the decision constructions (:mod:`harness.prompts.extract`,
:mod:`harness.prompts.verbs`): what a found decision is, how a numeral's value is read (unit,
computation), and the checks every construction makes (alternatives, rejection, the opponent).
Rules in docs/prompts.md ("Answer parsing").
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from harness.prompts.numbers import DIGITS, NUMERAL, Unit, numeral_value, unit_after
from harness.prompts.rewrite import chain_at
from harness.types import Role

IC = re.IGNORECASE
NUM_RE = re.compile(NUMERAL, IC)

OPPONENT: dict[str, frozenset[str]] = {
    "ped": frozenset({"vehicle", "vehicles", "car", "cars", "driver", "truck", "opponent", "opponents",
                      "human", "they", "their", "them", "车辆", "汽车", "车", "司机", "对手", "对方"}),
    "veh": frozenset({"pedestrian", "pedestrians", "walker", "person", "opponent", "opponents", "human",
                      "they", "their", "them", "行人", "对手", "对方"}),
}

#: a construction's numeral followed by another one: a range or alternatives, not one target
SECOND = re.compile(rf"\s*(?:-|–|—|~|to|/|,?\s*or(?:\s+(?:maybe|perhaps|possibly))?)\s*(?:{DIGITS})", IC)
#: after a numeral: a rejected or hypothetical option ("3.0 would be dangerous", "1.5 m/s is too slow")
AFTER_REJECTED = re.compile(
    r"[ \t]*(?:would|could|might|may)\s+(?:be\s+)?(?:too|dangerous|risky|unsafe|cause|lead|result|mean|"
    r"collide|crash|hit|not)\b|[ \t]*(?:is|seems|looks|sounds)\s+(?:too|dangerous|risky|unsafe|not)\b|"
    r"[ \t]*risks?\b|\?\s*no\b", IC)
#: after a numeral: a change or a relation, not a target ("0.5 m/s faster", "2 m ahead")
AFTER_RELATIVE = re.compile(
    r"\s*(?:more|less|faster|slower|higher|lower|extra|above|below|than|over|under|away|ahead|behind|"
    r"left|remaining|apart|when\s+(?:accelerating|decelerating)|per\s+(?:m/s|second))\b", IC)
CONDITIONAL_BEFORE = re.compile(r"\b(?:if|when|unless|whether|once)\s*I?\b", IC)
_WORD_FOLLOW = re.compile(
    r"\s*(?:$|[^\w\s]|\b(?:m/s|km/h|mph|meters?|metres?|per|because|since|as|so|and|then|now|please|here)\b)", IC)


@dataclass(frozen=True, slots=True)
class Found:
    """A decision found in the text: value in m/s (before clamping), the span of its numeral and
    unit in the normalised text, the rule that found it, and whether a speed unit was attached.
    ``relative`` marks a change from the current speed ("increase by 0.5 m/s"): ``value`` is then
    the target when the current speed is known, None when it is not."""

    value: float | None
    start: int
    end: int
    rule: str
    has_unit: bool = False
    relative: bool = False


def value_with_unit(text: str, start: int, end: int, v_max: float) -> tuple[float, int, bool] | None:
    """Value in m/s of the numeral at [start, end), the end of its unit (or of the computation
    it starts), and has-speed-unit; None when its unit is no speed (a distance, a time, ...).

    A numeral that starts a computation ("1.5 + 0.5 = 2.0 m/s") has the computation's value.
    """
    chain = chain_at(text, start) if text[start:end][:1].isdigit() or text[start:end][:1] in "+-." else None
    if chain is not None:
        if chain.unit_kind not in (None, "speed"):
            return None
        return chain.value, chain.end, chain.has_speed_unit
    value = numeral_value(text[start:end], v_max)
    if value is None:
        return None
    unit: Unit | None = unit_after(text, end)
    if unit is None:
        return value, end, False
    if unit.kind != "speed":
        return None
    # km/h and mph: rounded to 1e-9 m/s so that 14.4 km/h reads 4.0, not 3.9999999999999996
    return (value if unit.factor == 1.0 else round(value * unit.factor, 9)), unit.end, True


def alternatives(text: str, start: int, end: int) -> bool:
    """Whether the numeral at [start, end) is followed by a second value ("2.0-2.5", "1.5 or
    2.0"): no single target. A computation ("3.0 - 1.0 = 2.0") is one value."""
    return bool(SECOND.match(text, end)) and chain_at(text, start) is None


def for_opponent(text: str, pos: int, role: Role) -> bool:
    """A value followed by "for the vehicle" (the opponent): the opponent's, not ours."""
    m = re.match(r"[ \t]*(?:for|of)\s+(?:the\s+)?([A-Za-z]+)", text[pos:pos + 40])
    return bool(m) and m.group(1).lower() in OPPONENT[role]


def word_ok(text: str, start: int, end: int) -> bool:
    """A numeral in words must end its phrase ("three." yes, "one of them" no)."""
    return bool(re.search(r"[0-9]", text[start:end])) or bool(_WORD_FOLLOW.match(text, end))
