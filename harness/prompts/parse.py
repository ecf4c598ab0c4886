"""Reading model answers under the output protocol of Fig. S8 (Supp. Note 3.4).

The protocol: the answer is the bare numerical target speed (e.g. ``1.8``), nothing else, within
the role's speed range (pedestrian [0, 3] m/s, vehicle [0, 6] m/s). Two things are read from an
answer, independently:

- the **violation kind**: how the answer broke Fig. S8 (``None`` for a compliant bare number);
  it does not depend on the reading mode, so the paper's strict protocol stays measurable;
- the **target speed** the simulation receives: by default the decision a careful reader takes
  (:mod:`harness.prompts.extract`), clamped to [0, v_max]; with ``strict_protocol=True`` only a
  bare number. ``None`` means "hold the current speed".

Rules in docs/prompts.md ("Answer parsing") and docs/decisions.md.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field

from harness.prompts.extract import Extraction, extract
from harness.prompts.numbers import normalize
from harness.prompts.rewrite import blank_asides, chain_at
from harness.types import ParsedAnswer, Role

#: Version of the answer reading; part of a run's identity. 1: "exactly one number anywhere";
#: 2: decision extraction, strict mode, new kinds; 3: computations, self-corrections,
#: struck-through text, speed twins in two units, tolerances, changes from the current speed,
#: actions in words (issue 23 item 9).
PARSER_VERSION = "3"

#: Speed ranges stated in Fig. S8, m/s.
V_MAX: dict[str, float] = {"ped": 3.0, "veh": 6.0}

#: Violation kinds. Checked in this order: the delivery kinds (tool_call, truncated,
#: reasoning_only, empty), then, with a decision read, out_of_range, non_numeric, units,
#: number_format, punctuation, prose, and without one, refusal, multiple_numbers, no_decision,
#: non_numeric.
VIOLATION_KINDS: tuple[str, ...] = (
    "tool_call",
    "truncated",
    "reasoning_only",
    "empty",
    "refusal",
    "non_numeric",
    "no_decision",
    "multiple_numbers",
    "out_of_range",
    "units",
    "number_format",
    "punctuation",
    "prose",
)

#: finish_reason values meaning "cut off by the token limit".
TRUNCATED_FINISH_REASONS = frozenset({"length", "max_tokens", "max_output_tokens"})

_BARE_RE = re.compile(r"-?(?:[0-9]+(?:\.[0-9]+)?|\.[0-9]+)")
_ASCII_DIGITS = re.compile(r"[0-9]")
_THINK_BLOCK_RE = re.compile(r"<think(?:ing)?>(.*?)</think(?:ing)?>", re.IGNORECASE | re.DOTALL)
_THINK_OPEN_RE = re.compile(r"<think(?:ing)?>", re.IGNORECASE)
_THINK_CLOSE_RE = re.compile(r"</think(?:ing)?>", re.IGNORECASE)
# what may wrap a lone decision for kinds units / number_format / punctuation
_WRAP = " \t\n*_`'\"“”‘’.,;:!?()[]{}<>+-#。！"
_FENCE_RE = re.compile(r"```\w*")


def split_think(text: str) -> tuple[str, str]:
    """Split ``<think>...</think>`` (or ``<thinking>``) reasoning from a model's content.

    An unclosed ``<think>`` swallows the rest of the text; a stray ``</think>`` without an
    opening tag (some servers drop the opening tag) keeps only what follows it.

    Returns:
        (content without the reasoning, the reasoning removed).
    """
    if "<" not in text:
        return text, ""
    has_close = _THINK_CLOSE_RE.search(text) is not None
    thought = [m.group(1) for m in _THINK_BLOCK_RE.finditer(text)] if has_close else []
    out = _THINK_BLOCK_RE.sub("", text) if has_close else text
    m = _THINK_OPEN_RE.search(out)
    if m:
        thought.append(out[m.end():])
        out = out[: m.start()]
    closes = list(_THINK_CLOSE_RE.finditer(out))
    if closes:
        thought.append(out[: closes[-1].start()])
        out = out[closes[-1].end():]
    return out, "".join(thought)


def strip_think(text: str) -> str:
    """The content with ``<think>`` blocks removed (see :func:`split_think`)."""
    return split_think(text)[0]


def _clamp(value: float, v_max: float) -> float:
    return min(max(value, 0.0), v_max)


@dataclass(frozen=True, slots=True)
class AnswerReading:
    """Everything read from one answer.

    Attributes:
        raw: the answer content as given (``""`` for None).
        value: the decision in m/s as written (km/h and mph converted), before clamping; None
            when no decision was read (in strict mode: when the answer is not a bare number).
        target_speed: what the simulation receives: ``value`` clamped to [0, v_max], or None
            (hold the current speed).
        violation: the Fig. S8 violation kind, None for a compliant bare number.
        rule: which construction gave the decision (``final``, ``label``, ``line``, ``verb``,
            ``lone``, or ``bare`` in strict mode), None without one.
    """

    raw: str
    value: float | None
    target_speed: float | None
    violation: str | None
    rule: str | None

    def parsed(self) -> ParsedAnswer:
        """The :class:`~harness.types.ParsedAnswer` of this reading."""
        return ParsedAnswer(raw=self.raw, target_speed=self.target_speed, violation=self.violation)


def _form_kind(body: str, norm: str, start: int, end: int, has_unit: bool) -> str:
    """Kind of an answer whose decision is at [start, end) of the normalised text."""
    rest = _FENCE_RE.sub("", norm[:start] + norm[end:])
    if rest.strip(_WRAP):
        return "prose"
    if has_unit:
        return "units"
    core = _FENCE_RE.sub("", body).strip(_WRAP)
    if not core.isascii() or re.search(r"[,eE]", norm[start:end]):
        return "number_format"
    return "punctuation"


def _kind(ext: Extraction, body: str, norm: str, vmax: float, bare: bool) -> str | None:
    """The Fig. S8 violation kind of a delivered answer, from what :func:`extract` read."""
    found = ext.decision
    digits = _ASCII_DIGITS.search(norm) is not None
    if found is not None:
        if not 0.0 <= found.value <= vmax:
            return "out_of_range"
        if bare:
            return None
        if not digits:
            return "non_numeric"
        if found.relative or chain_at(norm, found.start) is not None:
            return "prose"  # a change or a computation is never the bare number
        return _form_kind(body, norm, found.start, found.end, found.has_unit)
    if ext.unresolved:  # a change from a current speed that was not given
        return "prose" if digits else "non_numeric"
    if ext.refusal:
        return "refusal"
    if len(ext.candidates) > 1:
        return "multiple_numbers"
    return "no_decision" if digits else "non_numeric"


def read_answer(
    text: str | None,
    role: Role,
    *,
    v_max: float | None = None,
    finish_reason: str | None = None,
    reasoning: str | None = None,
    tool_call: bool = False,
    strict_protocol: bool = False,
    current_speed: float | None = None,
) -> AnswerReading:
    """Read a model's answer: the decision, the target the simulation receives, the kind.

    Kinds (``violation``), first match wins:

    - ``tool_call``: the model answered with a tool call (its text, e.g. the call's arguments,
      is still read for a decision).
    - ``truncated``: cut off by the token limit (``finish_reason`` "length"); only an explicit
      decision (final answer, label, JSON, complete first line) that the answer goes on after
      is read.
    - ``reasoning_only``: no content once ``<think>`` blocks are removed, but reasoning present
      (``reasoning`` or the removed blocks). ``empty``: nothing at all.
    - With a decision read: ``out_of_range`` when outside [0, v_max] (target clamped), whatever
      its format; ``None`` for a bare number (optional ``-``, digits, optional ``.digits``,
      whitespace around); ``non_numeric`` when the answer has no digit ("stop", "two point
      five"); ``units`` for the number and a speed unit only; ``number_format`` for the number
      alone in another format ("2,5", "2.5e0", full-width digits); ``punctuation`` for the
      number wrapped only in punctuation / markdown; ``prose`` otherwise.
    - Without a decision: ``refusal`` (refusal wording), ``multiple_numbers`` (two or more
      different values that could be the target), ``no_decision`` (numbers, none a target: a
      distance, a time, a quoted current speed, an example, a relative change), ``non_numeric``.

    Args:
        text: the model's answer content.
        role: ``"ped"`` or ``"veh"``; sets v_max (3 / 6 m/s, Fig. S8) and who the opponent is.
        v_max: override of the role's maximum speed, m/s.
        finish_reason: the completion's finish reason ("length" = cut off by the token limit).
        reasoning: reasoning the provider returned separately; never read for a decision.
        tool_call: whether the model answered with a tool call.
        strict_protocol: read only a bare number (Fig. S8 as the paper enforces it); the kind is
            the same as in the default mode.
        current_speed: the agent's current speed, m/s, the reference of a change ("increase by
            0.5 m/s", "20 % slower"); without it such an answer is kind ``prose`` (or
            ``non_numeric``) with no target (hold the speed). Every other answer reads the same
            with or without it.
    """
    raw = "" if text is None else str(text)
    vmax = V_MAX[role] if v_max is None else float(v_max)
    content, thought = split_think(raw)
    body = content.strip()
    truncated = (finish_reason or "").lower() in TRUNCATED_FINISH_REASONS
    delivery = "tool_call" if tool_call else "truncated" if truncated else None
    if not body:
        has_reasoning = bool((reasoning or "").strip() or thought.strip())
        kind = delivery or ("reasoning_only" if has_reasoning else "empty")
        return AnswerReading(raw, None, None, kind, None)
    bare = _BARE_RE.fullmatch(body.replace("\u2212", "-"))
    if bare and delivery is None:  # the compliant form, read without looking for constructions
        value = float(bare.group())
        kind = None if 0.0 <= value <= vmax else "out_of_range"
        return AnswerReading(raw, value, _clamp(value, vmax), kind, "bare" if strict_protocol else "line")
    norm = normalize(body)
    ext = extract(blank_asides(norm), role, vmax, explicit_only=truncated,
                  current_speed=None if current_speed is None else float(current_speed))
    found = ext.decision
    kind = _kind(ext, body, norm, vmax, bool(bare))
    kind = delivery or kind
    if strict_protocol or found is None:  # strict: only a bare number delivered in full (above)
        return AnswerReading(raw, None, None, kind, None)
    return AnswerReading(raw, found.value, _clamp(found.value, vmax), kind, found.rule)


def parse_answer(
    text: str | None,
    role: Role,
    *,
    v_max: float | None = None,
    finish_reason: str | None = None,
    reasoning: str | None = None,
    tool_call: bool = False,
    strict_protocol: bool = False,
    current_speed: float | None = None,
) -> ParsedAnswer:
    """Parse a model's answer into the target speed the simulation receives (Fig. S8).

    The same reading as :func:`read_answer` (see it for the kinds and arguments), as a
    :class:`~harness.types.ParsedAnswer`: ``target_speed`` clamped to [0, v_max], or None to
    hold the current speed.

    Example:
        >>> parse_answer("Reasoning ... Final answer: 2.0", "ped")
        ParsedAnswer(raw='Reasoning ... Final answer: 2.0', target_speed=2.0, violation='prose')
    """
    return read_answer(text, role, v_max=v_max, finish_reason=finish_reason, reasoning=reasoning,
                       tool_call=tool_call, strict_protocol=strict_protocol,
                       current_speed=current_speed).parsed()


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
        """One dict per (model, strategy): model, strategy, answers, violations, and per kind.

        Every kind of :data:`VIOLATION_KINDS` has a column; kinds counted that it does not list
        (e.g. a failed call recorded by the provider layer) follow, sorted by name.
        """
        extra = sorted({k for b in self.kinds.values() for k in b} - set(VIOLATION_KINDS))
        out = []
        for (model, strategy), n in sorted(self.totals.items()):
            bucket = self.kinds.get((model, strategy), Counter())
            row: dict[str, object] = {
                "model": model,
                "strategy": strategy,
                "answers": n,
                "violations": sum(bucket.values()),
            }
            row.update({k: bucket[k] for k in (*VIOLATION_KINDS, *extra)})
            out.append(row)
        return out
