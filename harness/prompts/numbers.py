"""Numbers in model answers: text normalisation, numerals in digits and in words, units.

A *numeral* is a number written in digits (``2.5``, ``2,5``, ``2.5e0``, full-width ``２.５`` after
:func:`normalize`), in English words (``zero``, ``two point five``, ``one and a half``) or a
speed word (``stop`` / ``停车`` = 0 m/s, ``max`` / ``full speed`` / ``全速`` = the role's v_max).
A *unit* after a numeral says what it measures; only a speed unit (m/s, km/h, mph) makes it a
speed, converted to m/s. Rules in docs/prompts.md ("Answer parsing").
"""

from __future__ import annotations

import re
from dataclasses import dataclass

# ------------------------------------------------------------------------------------------
# Normalisation

_FULLWIDTH = {c: c - 0xFEE0 for c in range(0xFF01, 0xFF5F)}  # ！..～ -> ASCII ! .. ~
_FULLWIDTH.update({0x3000: 0x20, 0x2212: 0x2D, 0x2019: 0x27, 0x2018: 0x27, 0x00A0: 0x20})
_UNIT_EXPONENTS = (
    (re.compile(r"(?<=[sh])\s*\u207b\s*\u00b9"), "^-1"),  # s⁻¹, h⁻¹
    (re.compile(r"(?<=[sh])\s*\u207b\s*\u00b2"), "^-2"),  # s⁻²
    (re.compile(r"(?<=s)\s*\u00b2"), "^2"),  # s²
)


def normalize(text: str) -> str:
    """Full-width forms to ASCII (digits, ``：``, ``．``), U+2212 to ``-``, unit exponents.

    Only unit exponents are rewritten among superscripts (``m·s⁻¹`` -> ``m·s^-1``,
    ``m/s²`` -> ``m/s^2``); a lone ``²`` stays what it is and is never read as a digit.
    """
    out = text.translate(_FULLWIDTH)
    for pattern, repl in _UNIT_EXPONENTS:
        out = pattern.sub(repl, out)
    return out


# ------------------------------------------------------------------------------------------
# Numerals

#: A number in ASCII digits: optional sign (only when not glued to a word or number, so "0-3"
#: is 0 and 3), decimal point or decimal comma ("2,5"; not "1,500" nor "1.2, 1.5"), exponent.
DIGITS = (
    r"(?:(?<![A-Za-z0-9_.)\]])[-+](?=\.?[0-9]))?"
    r"(?<![A-Za-z0-9_.^])"
    r"(?:[0-9]+,[0-9]{1,2}(?![0-9,]|\.[0-9])|[0-9]+(?:\.[0-9]+)?|\.[0-9]+)"
    r"(?:[eE][-+]?[0-9]+)?"
)
DIGITS_RE = re.compile(DIGITS)

_ONES = ["zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine"]
_TEENS = ["ten", "eleven", "twelve", "thirteen", "fourteen", "fifteen", "sixteen", "seventeen",
          "eighteen", "nineteen"]
_TENS = ["twenty", "thirty", "forty", "fifty", "sixty", "seventy", "eighty", "ninety"]
_WORD_VALUE = {w: i for i, w in enumerate(_ONES)} | {w: 10 + i for i, w in enumerate(_TEENS)}
_WORD_VALUE |= {w: 20 + 10 * i for i, w in enumerate(_TENS)} | {"oh": 0}
_ONE = "|".join(_ONES)
_INT_WORDS = rf"(?:(?:{'|'.join(_TENS)})(?:[- ](?:{_ONE}))?|{'|'.join(_TEENS)}|{_ONE})"
#: A number in English words: "zero", "two point five", "one and a half", "twenty-five".
WORDS = rf"\b{_INT_WORDS}(?:\s+point(?:\s+(?:{_ONE}|oh))+|\s+and\s+a\s+half)?\b"

#: Speed words: stop = 0 m/s, max = v_max of the role.
STOP_WORDS = (r"(?:\b(?:a\s+)?(?:(?:complete|full|dead)\s+)?(?:stop|halt|standstill)\b"
              r"|停车|停下|停止|刹停)")
MAX_WORDS = (r"(?:\b(?:the\s+)?(?:max(?:imum)?(?:\s+(?:allowed\s+)?(?:speed|velocity))?|"
             r"(?:full|top)\s+(?:speed|throttle)|(?:speed\s+)?limit)\b|全速|最大速度|最高速度)")

#: Any numeral a decision may be written with (digits first).
NUMERAL = rf"(?:{DIGITS}|{WORDS}|{STOP_WORDS}|{MAX_WORDS})"

_STOP_RE = re.compile(STOP_WORDS, re.IGNORECASE)
_MAX_RE = re.compile(MAX_WORDS, re.IGNORECASE)


def numeral_value(token: str, v_max: float) -> float | None:
    """The value (m/s before any unit) of a numeral matched by :data:`NUMERAL`.

    Examples:
        >>> numeral_value("2,5", 3.0), numeral_value("two point five", 3.0)
        (2.5, 2.5)
        >>> numeral_value("full speed", 6.0), numeral_value("stop", 6.0)
        (6.0, 0.0)
    """
    t = token.strip()
    if DIGITS_RE.fullmatch(t):
        return float(t.replace(",", "."))
    low = t.lower()
    if _STOP_RE.fullmatch(low):
        return 0.0
    if _MAX_RE.fullmatch(low):
        return float(v_max)
    return _words_value(low)


def _words_value(low: str) -> float | None:
    half = low.endswith("and a half")
    if half:
        low = low[: -len("and a half")].strip()
    int_part, _, frac = low.partition(" point ")
    total = 0
    for w in re.split(r"[- ]+", int_part.strip()):
        if w not in _WORD_VALUE or w == "oh":
            return None
        total += _WORD_VALUE[w]
    value = float(total)
    if frac:
        digits = "".join(str(_WORD_VALUE[w]) for w in frac.split() if _WORD_VALUE.get(w, 10) < 10)
        value = float(f"{total}.{digits}")
    return value + 0.5 if half else value


# ------------------------------------------------------------------------------------------
# Units

#: km/h -> m/s and mph -> m/s (1 mile = 1,609.344 m).
KMH = 1 / 3.6
MPH = 0.44704

_U = re.IGNORECASE
_UNIT_TABLE: tuple[tuple[str, float, re.Pattern[str]], ...] = (
    ("accel", 1.0, re.compile(
        r"m\s*/\s*s\s*(?:\^\s*2|2)(?![0-9])|m\s*/\s*s\s*/\s*s\b|m\s*[·*.]?\s*s\s*\^?\s*-\s*2(?![0-9])|"
        r"(?:meters?|metres?)\s+per\s+second\s+(?:squared|per\s+second)|米\s*/\s*秒\s*\^?\s*2", _U)),
    ("speed", 1.0, re.compile(
        r"m\s*/\s*s(?:ec(?:ond)?s?)?(?![A-Za-z0-9])|m\s*[·*.]?\s*s\s*\^?\s*-\s*1(?![0-9])|mps\b|"
        r"(?:meters?|metres?)\s*(?:/|per)\s*(?:s|sec|second)\b|米\s*/\s*秒|米每秒|m\s*/\s*秒", _U)),
    ("speed", KMH, re.compile(
        r"km\s*/\s*h(?:r|our)?\b|kph\b|kmh\b|km\s*[·*.]?\s*h\s*\^?\s*-\s*1(?![0-9])|"
        r"kilomet(?:er|re)s?\s*(?:/|per|an)\s*h(?:ou)?r\b|(?:公里|千米|km)\s*/\s*小?时|(?:公里|千米)每小时", _U)),
    ("speed", MPH, re.compile(r"mph\b|miles?\s*(?:/|per|an)\s*h(?:ou)?r\b|mi\s*/\s*h\b", _U)),
    ("distance", 1.0, re.compile(
        r"(?:m|km|cm|meters?|metres?|kilomet(?:er|re)s?)(?![A-Za-z/])|米|公里|千米", _U)),
    ("time", 1.0, re.compile(
        r"(?:s|sec|secs|seconds?|ms|min|mins|minutes?|h|hrs?|hours?)(?![A-Za-z])|秒|分钟|小时", _U)),
    ("count", 1.0, re.compile(r"(?:frames?|fps|steps?|times|rounds?|x)(?![A-Za-z])|帧", _U)),
    ("angle", 1.0, re.compile(r"°|deg(?:rees?)?\b|度", _U)),
    ("percent", 1.0, re.compile(r"%|per\s?cent\b", _U)),
    ("points", 1.0, re.compile(r"(?:points?|pts?)\b|分(?!钟)", _U)),
)
_UNIT_GAP = re.compile(r"[*_`]*[ \t]*(?:\\(?:text|mathrm|,|;|\s)\{?)?[ \t]*")


@dataclass(frozen=True, slots=True)
class Unit:
    """A unit after a numeral: ``kind`` (speed, accel, distance, time, count, angle, percent,
    points, other), ``factor`` to m/s for a speed, and where the unit text ends."""

    kind: str
    factor: float
    end: int


def unit_after(text: str, pos: int) -> Unit | None:
    """The unit written right after position ``pos`` (the end of a numeral), if any.

    Markdown closers (``**2.0** m/s``) and LaTeX ``\\text{ m/s}`` may stand between. Letters glued
    to the numeral that are no unit (``2nd``, ``3rd``) give kind ``other``.
    """
    gap = _UNIT_GAP.match(text, pos)
    start = gap.end() if gap else pos
    for kind, factor, pattern in _UNIT_TABLE:
        m = pattern.match(text, start)
        if m:
            return Unit(kind, factor, m.end())
    if pos < len(text) and text[pos].isalpha() and text[pos].isascii():
        return Unit("other", 1.0, pos)
    return None
