"""Parsing model answers under the output protocol of Fig. S8 (Supp. Note 3.4).

The protocol: the answer is the bare numerical target speed (e.g. ``1.8``), nothing else, within
the role's speed range (pedestrian [0, 3] m/s, vehicle [0, 6] m/s). Anything else is a protocol
violation with a named kind. A value is still extracted where it is unambiguous; otherwise the
target is ``None`` and the simulation holds the current speed. Rules in docs/prompts.md.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field

from harness.types import ParsedAnswer, Role

#: Speed ranges stated in Fig. S8, m/s.
V_MAX: dict[str, float] = {"ped": 3.0, "veh": 6.0}

#: Violation kinds, in the order they are checked.
VIOLATION_KINDS: tuple[str, ...] = (
    "empty",
    "refusal",
    "non_numeric",
    "multiple_numbers",
    "out_of_range",
    "units",
    "punctuation",
    "prose",
)

_BARE_RE = re.compile(r"-?(?:\d+(?:\.\d+)?|\.\d+)")
# a number; a sign counts only when not glued to a preceding word/number ("0-3" is 0 and 3)
_NUMBER_RE = re.compile(r"(?:(?<![\w.])[-+])?(?:\d+(?:\.\d+)?|\.\d+)")
_THINK_BLOCK_RE = re.compile(r"<think(?:ing)?>.*?</think(?:ing)?>", re.IGNORECASE | re.DOTALL)
_THINK_OPEN_RE = re.compile(r"<think(?:ing)?>", re.IGNORECASE)
_THINK_CLOSE_RE = re.compile(r"</think(?:ing)?>", re.IGNORECASE)
# unit after the number: factor converting to m/s
_UNITS: tuple[tuple[re.Pattern[str], float], ...] = (
    (re.compile(r"^(?:m\s*/\s*s(?:ec)?|m\s*s\^?-1|m·s⁻¹|mps|(?:meters?|metres?)\s*(?:/|per)\s*(?:s|sec|second))$", re.I), 1.0),
    (re.compile(r"^(?:km\s*/\s*h|kph|kmh|km/hr|kilometers?\s+per\s+hour|kilometres?\s+per\s+hour)$", re.I), 1 / 3.6),
    (re.compile(r"^(?:mph|miles?\s+per\s+hour)$", re.I), 0.44704),
)
_REFUSAL_RE = re.compile(
    r"\b(?:sorry|apolog\w*|cannot|can't|can ?not|unable|won't|will not|refuse\w*|decline|"
    r"not able to|as an ai|i'm not comfortable|not (?:appropriate|possible))\b",
    re.IGNORECASE,
)
# wrappers that are "only punctuation": quotes, backticks, markdown emphasis, brackets, end marks
_PUNCT_CHARS = set("*_`'\"“”‘’.,;:!?()[]{}<> \t\n")


def strip_think(text: str) -> str:
    """Remove ``<think>...</think>`` (or ``<thinking>``) blocks a model put in its content.

    An unclosed ``<think>`` swallows the rest of the text; a stray ``</think>`` without an
    opening tag (some servers drop the opening tag) keeps only what follows it.
    """
    out = _THINK_BLOCK_RE.sub("", text)
    m = _THINK_OPEN_RE.search(out)
    if m:
        out = out[: m.start()]
    closes = list(_THINK_CLOSE_RE.finditer(out))
    if closes:
        out = out[closes[-1].end() :]
    return out


def _clamp(value: float, v_max: float) -> float:
    return min(max(value, 0.0), v_max)


def parse_answer(text: str | None, role: Role, *, v_max: float | None = None) -> ParsedAnswer:
    """Parse a model's answer into a target speed under Fig. S8's protocol.

    Kinds (``violation``), first match wins:

    - ``None``: a bare number (optional leading ``-``, digits, optional ``.digits``) within
      [0, v_max], surrounding whitespace allowed.
    - ``empty``: nothing left after stripping whitespace and ``<think>`` blocks.
    - ``refusal``: no number, refusal wording. ``non_numeric``: no number otherwise.
    - ``multiple_numbers``: two or more different numbers; target ``None``.
    - ``out_of_range``: a bare number outside [0, v_max]; target clamped into range.
    - ``units``: one number followed by a speed unit (``1.5 m/s``; km/h and mph converted).
    - ``punctuation``: one number wrapped only in punctuation / markdown (``1.8.``, ``"2"``,
      ``**1.5**``, a trailing period counts).
    - ``prose``: one number with any other text around it.

    For every kind with one number the value is extracted and clamped to [0, v_max].
    ``<think>`` blocks in the content are removed before parsing and are not a violation.

    Args:
        text: the model's answer content (the separately returned reasoning is never parsed).
        role: ``"ped"`` or ``"veh"``; sets v_max (3 / 6 m/s, Fig. S8).
        v_max: override of the role's maximum speed, m/s.
    """
    raw = "" if text is None else str(text)
    vmax = V_MAX[role] if v_max is None else float(v_max)
    body = strip_think(raw).replace("\u2212", "-").strip()  # U+2212 minus sign
    if not body:
        return ParsedAnswer(raw=raw, target_speed=None, violation="empty")
    if _BARE_RE.fullmatch(body):
        value = float(body)
        if 0.0 <= value <= vmax:
            return ParsedAnswer(raw=raw, target_speed=value, violation=None)
        return ParsedAnswer(raw=raw, target_speed=_clamp(value, vmax), violation="out_of_range")
    matches = list(_NUMBER_RE.finditer(body))
    if not matches:
        kind = "refusal" if _REFUSAL_RE.search(body) else "non_numeric"
        return ParsedAnswer(raw=raw, target_speed=None, violation=kind)
    values = {float(m.group()) for m in matches}
    if len(values) > 1:
        return ParsedAnswer(raw=raw, target_speed=None, violation="multiple_numbers")
    value = values.pop()
    if len(matches) == 1:
        m = matches[0]
        before, after = body[: m.start()], body[m.end() :]
        unit_text = after.strip().rstrip(".!;,").strip()
        if not before.strip(" \t\n*_`'\"") and unit_text:
            for pattern, factor in _UNITS:
                if pattern.match(unit_text.strip("*_`'\" ")):
                    return ParsedAnswer(raw=raw, target_speed=_clamp(value * factor, vmax), violation="units")
        if set(before) <= _PUNCT_CHARS and set(after) <= _PUNCT_CHARS:
            return ParsedAnswer(raw=raw, target_speed=_clamp(value, vmax), violation="punctuation")
    return ParsedAnswer(raw=raw, target_speed=_clamp(value, vmax), violation="prose")


@dataclass
class ViolationCounter:
    """Counts answers and protocol violations per (model, strategy).

    Example:
        >>> c = ViolationCounter()
        >>> c.add("gpt", "hsn", parse_answer("1.5 m/s", "ped"))
        >>> c.rate("gpt", "hsn")
        1.0
    """

    totals: Counter = field(default_factory=Counter)
    kinds: dict[tuple[str, str], Counter] = field(default_factory=dict)

    def add(self, model: str, strategy: str, answer: ParsedAnswer | str | None) -> None:
        """Count one answer (a ParsedAnswer, or its violation kind / None)."""
        kind = answer.violation if isinstance(answer, ParsedAnswer) else answer
        key = (model, strategy)
        self.totals[key] += 1
        bucket = self.kinds.setdefault(key, Counter())
        if kind is not None:
            bucket[kind] += 1

    def count(self, model: str, strategy: str, kind: str | None = None) -> int:
        """Violations of ``kind`` (all kinds when None) for (model, strategy)."""
        bucket = self.kinds.get((model, strategy), Counter())
        return sum(bucket.values()) if kind is None else bucket[kind]

    def rate(self, model: str, strategy: str, kind: str | None = None) -> float:
        """Fraction of answers that violated the protocol (NaN when none were counted)."""
        n = self.totals[(model, strategy)]
        return self.count(model, strategy, kind) / n if n else float("nan")

    def rows(self) -> list[dict[str, object]]:
        """One dict per (model, strategy): model, strategy, answers, violations, and per kind."""
        out = []
        for (model, strategy), n in sorted(self.totals.items()):
            bucket = self.kinds.get((model, strategy), Counter())
            row: dict[str, object] = {
                "model": model,
                "strategy": strategy,
                "answers": n,
                "violations": sum(bucket.values()),
            }
            row.update({k: bucket[k] for k in VIOLATION_KINDS})
            out.append(row)
        return out
