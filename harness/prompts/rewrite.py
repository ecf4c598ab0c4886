"""Answer styles read by looking past part of the text: struck-through text, tolerances, one
speed written in two units, and computations (issue 23 item 9; docs/prompts.md "Answer parsing").

:func:`blank_asides` blanks what a careful reader skips, keeping every other character where it
was (spans found in the blanked text are spans of the answer): struck-through text (``~~3.0~~``,
``<del>``, ``<s>``, characters overlaid with U+0336), tolerances (``± 0.2``, ``+/- 0.1``,
``plus or minus 0.5``, ``\\pm 0.2``, ``±10%``) and the km/h or mph twin of a speed written
beside its m/s value ("18 km/h (5 m/s)", "2.0 m/s = 7.2 km/h"). :func:`chain_at` reads a
computation ("2.03 + 0.5 = 2.53", "3.6 × 1.25 = 4.5 m/s"): its value is the stated result.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from harness.prompts.numbers import DIGITS, DIGITS_RE, unit_after

_I = re.IGNORECASE
_PLAIN = r"(?:[0-9]+(?:\.[0-9]+)?|\.[0-9]+)"

# ------------------------------------------------------------------------------------------
# Blanking

_STRUCK_RE = re.compile(r"~~(?=\S)[^\n]*?(?<=\S)~~|<(del|s|strike)>.*?</\1>", _I | re.DOTALL)
_OVERLAY_RE = re.compile(r"(?:[^\s][\u0335\u0336\u0338]+)+")
_TOL = rf"(?:±|\+/-|\+-|\\pm\b|plus\s+or\s+minus)[ \t]*{_PLAIN}[ \t]*(?:%|m/s|km/h|mph)?"
_TOLERANCE_RE = re.compile(rf"[ \t]*(?:\([ \t]*{_TOL}[ \t]*\)|{_TOL})", _I)
#: between a speed and its twin in another unit: "=", "≈", "/", "(", ", i.e.", "which is", ...
_TWIN_GAP = re.compile(
    r"[ \t]*(?:(?:[(=≈~/,:→]|->|\bi\.e\.|\b(?:is|which\s+is|that\s+is|or|roughly|about|around|approx\.?|"
    r"approximately|equals?|equivalent\s+to)\b)[ \t]*)+", _I)
#: twins agree within 5 % or 0.15 m/s (a km/h value rounded to an integer is off by <= 0.14 m/s):
#: "5 km/h (≈1.4 m/s)" is one speed, "5 km/h or 2 m/s" two
_TWIN_RELATIVE, _TWIN_ABSOLUTE = 0.05, 0.15


_OTHER_SPEED_UNIT = re.compile(r"km|kph|mph|mi\s*/|miles?|kilomet|公里|千米", _I)


def _blank(chars: list[str], start: int, end: int) -> None:
    for i in range(start, end):
        if chars[i] != "\n":
            chars[i] = " "


def _speeds(text: str) -> list[tuple[int, int, float, float]]:
    """Digit numerals with a speed unit: (start, end of unit, value in m/s, factor)."""
    out = []
    for m in DIGITS_RE.finditer(text):
        unit = unit_after(text, m.end())
        if unit is not None and unit.kind == "speed":
            out.append((m.start(), unit.end, float(m.group().replace(",", ".")) * unit.factor, unit.factor))
    return out


def _twins(text: str, chars: list[str]) -> None:
    """Blank the km/h / mph twin of an m/s speed written beside it (the m/s value is read)."""
    if not _OTHER_SPEED_UNIT.search(text):
        return
    speeds = _speeds(text)
    for (s1, e1, v1, f1), (s2, e2, v2, f2) in zip(speeds, speeds[1:], strict=False):
        gap = _TWIN_GAP.fullmatch(text, e1, s2)
        if gap is None or (f1 == 1.0) == (f2 == 1.0) or abs(v1 - v2) > max(_TWIN_RELATIVE * max(v1, v2), _TWIN_ABSOLUTE):
            continue
        if f1 != 1.0:  # "18 km/h / 5 m/s": keep the second
            _blank(chars, s1, s2)
            continue
        close = re.match(r"[ \t]*\)", text[e2:]) if "(" in gap.group() else None
        _blank(chars, e1, e2 + (close.end() if close else 0))


def blank_asides(text: str) -> str:
    """The text with struck-through passages, tolerances and speed twins blanked (same length)."""
    chars = list(text)
    for m in _STRUCK_RE.finditer(text):
        _blank(chars, *m.span())
    for m in _OVERLAY_RE.finditer(text):
        _blank(chars, *m.span())
    for m in _TOLERANCE_RE.finditer(text):
        _blank(chars, *m.span())
    blanked = "".join(chars)
    _twins(blanked, chars)
    return "".join(chars)


# ------------------------------------------------------------------------------------------
# Computations

_OP_RE = re.compile(
    r"[ \t]*\)?[ \t]*(?P<op>[+×*÷/-]|plus\b|minus\b|times\b|divided\s+by\b|multiplied\s+by\b)[ \t]*\(?[ \t]*", _I)
_EQ_RE = re.compile(r"[ \t]*\)?[ \t]*(?:=|≈|≃)[ \t]*")
_PLAIN_RE = re.compile(_PLAIN + r"(?![0-9.])")
_RESULT_RE = re.compile(DIGITS)
_ANY_OP = re.compile(r"[0-9][^0-9\n]{0,30}?(?:[+×*÷/-]|plus|minus|times|divided|multiplied)[^0-9\n]{0,8}[0-9]", _I)
_SUMS = frozenset({"+", "plus", "×", "*", "times", "multiplied by"})


@dataclass(frozen=True, slots=True)
class Chain:
    """A computation starting at a numeral: its operands' spans, its value (the stated result,
    or the sum / product when no result is stated) in the unit of ``unit_kind`` (m/s for a
    speed), where it ends, whether the result carries a speed unit, and its operators."""

    operands: tuple[tuple[int, int], ...]
    value: float
    end: int
    unit_kind: str | None
    has_speed_unit: bool
    ops: tuple[str, ...]
    stated: bool


def _after_unit(text: str, pos: int) -> tuple[int, str | None, float]:
    unit = unit_after(text, pos)
    if unit is None or unit.kind == "other":
        return pos, None, 1.0
    return unit.end, unit.kind, unit.factor


def chain_at(text: str, start: int) -> Chain | None:
    """The computation whose first operand is the digit numeral at ``start``, if any.

    ``a op b (op c ...) = r`` (op: ``+ - × * ÷ /``, plus, minus, times, divided by) has the value
    ``r``; without a stated result only sums and products are evaluated ("1.5 + 0.5" = 2.0),
    because "2.0-2.5" and "1.5 / 2.0" are ranges or alternatives.
    """
    m = DIGITS_RE.match(text, start)
    if m is None:
        return None
    pos, kind, factor = _after_unit(text, m.end())
    operands = [(m.start(), m.end())]
    values = [float(m.group().replace(",", ".")) * factor]
    kinds = [kind]
    ops: list[str] = []
    while True:
        op = _OP_RE.match(text, pos)
        n = _PLAIN_RE.match(text, op.end()) if op else None
        if not (op and n):
            break
        ops.append(" ".join(op.group("op").lower().split()))
        operands.append(n.span())
        pos, kind, factor = _after_unit(text, n.end())
        values.append(float(n.group()) * factor)
        kinds.append(kind)
    if not ops:
        return None
    eq = _EQ_RE.match(text, pos)
    r = _RESULT_RE.match(text, eq.end()) if eq else None
    if r is not None:
        end, kind, factor = _after_unit(text, r.end())
        value = round(float(r.group().replace(",", ".")) * factor, 9)
        return Chain(tuple(operands), value, end, kind, kind == "speed", tuple(ops), True)
    if not set(ops) <= _SUMS or any(k not in (None, "speed") for k in kinds):
        return None
    value = values[0]
    for op, v in zip(ops, values[1:], strict=True):
        value = value + v if op in ("+", "plus") else value * v
    return Chain(tuple(operands), round(value, 9), pos, "speed" if "speed" in kinds else None,
                 "speed" in kinds, tuple(ops), False)


def chains(text: str) -> list[Chain]:
    """Every computation in the text, left to right, none inside another."""
    out: list[Chain] = []
    end = -1
    if not _ANY_OP.search(text):
        return out
    for m in DIGITS_RE.finditer(text):
        if m.start() < end:
            continue
        c = chain_at(text, m.start())
        if c is not None:
            out.append(c)
            end = c.end
    return out


def aside_in_prose(c: Chain) -> list[tuple[int, int]]:
    """Spans of a computation in prose (outside any construction) that are no target.

    A computation whose result is no speed (a time, a distance) is no target at all; a quotient
    without a speed unit ("13.58 / 1.5 = 9.05" may be a time) is left as it is; otherwise the
    operands are set aside and the result stands for the computation.
    """
    if c.unit_kind not in (None, "speed"):
        return [(c.operands[0][0], c.end)]
    if not c.has_speed_unit and any(op in ("/", "÷", "divided by") for op in c.ops):
        return []
    return list(c.operands[1:] if not c.stated else c.operands)
