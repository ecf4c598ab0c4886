"""Finding the decision (the target speed) in a model's answer text.

Numerals are looked for in decision constructions, strongest first (docs/prompts.md):

1. ``final``: ``\\boxed{x}``, ``<answer>x</answer>``, "Final answer: x", "最终答案：x".
2. ``label``: "Target speed: x", "My target: x", "Decision: x", "目标速度：x", a JSON
   ``"target_speed": x``.
3. ``line``: a line that is only a numeral (and a speed unit), the first or the last one, or an
   answer that starts with the numeral and then gives its reason ("4.5 (current: 0.00)").
4. ``verb``: a first-person or imperative decision, "I'll slow down to x", "Accelerate to x",
   "keep x", "减速到x".
5. ``lone``: the only value left once the numbers that are no target are set aside (distances,
   times and other units, quoted current or opponent values, examples such as "(e.g., 1.8)",
   relative changes such as "by 0.5", limits and ranges, frame numbers).

The highest class present decides; within it the last occurrence wins (a later statement
corrects an earlier one; a SCoT prediction comes before the decision). A construction whose
numeral is followed by a second one ("2.0-2.5", "1.5 or 2.0") states no single target.
"""

from __future__ import annotations

import bisect
import json
import re
from dataclasses import dataclass

from harness.prompts.numbers import DIGITS, DIGITS_RE, NUMERAL, unit_after
from harness.prompts.reading import (
    AFTER_REJECTED,
    AFTER_RELATIVE,
    IC,
    NUM_RE,
    OPPONENT,
    SECOND,
    Found,
    alternatives,
    for_opponent,
    value_with_unit,
    word_ok,
)
from harness.prompts.rewrite import aside_in_prose, chains
from harness.prompts.verbs import verbs
from harness.types import Role

_I = IC
_NUM_RE = NUM_RE
_OPPONENT = OPPONENT

#: Classes of decision constructions, strongest first.
RULES: tuple[str, ...] = ("final", "label", "line", "verb", "lone")

# words before a number that make it a state, a reference value or a change, never a target
_STATE_WORDS = frozenset({
    "position", "distance", "dist", "time", "ttc", "frame", "frames", "step", "entropy", "svo", "score",
    "points", "penalty", "coefficient", "threshold", "gap", "current", "currently", "present",
    "if", "unless", "whether",
    "initial", "initially", "from", "by", "change", "delta", "difference", "increase", "decrease",
    "reduction", "increment", "than", "limit", "range", "max", "maximum", "min", "minimum", "exceed",
    "exceeds", "exceeding", "most", "least", "example", "instance", "shows", "showed", "was", "were",
    "had", "has", "acceleration", "deceleration",
})
# index words count only right before the number ("option 2", "frame 20", "error code 42")
_INDEX_END = re.compile(r"\b(?:(?:frame|frames|step|option|case|scenario|stage|phase|code|error|version|id|"
                        r"number|round)\s*[#.:]?|no\s*[#.])\s*$", _I)
_RELATIVE_WORDS = frozenset({"from", "by", "change", "delta", "difference", "increase", "decrease",
                             "reduction", "increment"})
_STATE_CJK = ("当前", "目前", "现在", "距离", "位置", "时间", "帧", "限速", "范围", "最大", "从")
_STATE_VERB_END = re.compile(
    r"\b(?:is|are|am|'m|was|were|'s)\s+(?:(?:currently|now|still|already|moving|going|walking|driving|"
    r"travel+ing|running|at|about|around|only|just|roughly|approximately)\s+){0,3}$|"
    r"\b(?:is|are|am|'m|was|were)\b[^;:\n]{0,30}\b(?:at|moving|going)\s*$", _I)
# a change verb right before the number, without "to": "slow down 1 m/s", "speed up 0.5"
_CHANGE_END = re.compile(
    r"\b(?:slow(?:s|ing)?(?:\s+down)?|speed(?:s|ing)?\s+up|accelerat\w*|decelerat\w*|reduc\w*|increas\w*|"
    r"brak\w*|drop\w*|lower\w*|rais\w*)(?:\s+(?:my|the|our)?\s*(?:speed|velocity))?\s*$", _I)
_EXAMPLE_END = re.compile(r"(?:e\.?\s?g\.?|for\s+example|for\s+instance|such\s+as|i\.e\.)[\s,:]*\(?$", _I)
_NEGATION = re.compile(r"\b(?:not|never|don't|won't|can't|cannot|shouldn't|wouldn't|avoid\w*|"
                       r"rather\s+than|instead\s+of)\b", _I)
_ARROW = re.compile(rf"[ \t]*(?:→|->|=>|⇒)[ \t]*(?P<num>{DIGITS})")
_CLAUSE_BREAK = re.compile(
    r"[.!?。](?=\s|$)|[;\n|]|,\s*(?:so|but|and|then|therefore|thus|hence|while|whereas)\b|\bso\b|\bbut\b", _I)
_WORD = re.compile(r"[a-z']+|[\u4e00-\u9fff]+", _I)


# --- decision labels -------------------------------------------------------------------------
_ADJ = (r"(?:new|chosen|desired|next|planned|optimal|best|recommended|safest|ideal|appropriate|"
        r"suitable|strategic|selected|proposed)")
_FINAL_LABEL = (r"final\s+(?:answer|decision|target\s+speed|target|speed|output|choice|value)|"
                r"最终(?:答案|决定|决策|目标速度|速度)")
_LABEL = (rf"(?:(?:my|the|our)\s+)?(?:{_ADJ}\s+)?target(?:[\s_-]*(?:speed|velocity))?|"
          rf"(?:(?:my|the|our)\s+)?{_ADJ}\s+(?:speed|velocity|choice|option|value)|"
          r"(?:(?:my|the|our)\s+)?(?:answer|decision|choice|output|result)|mine|"
          r"v_?target|target_?v|set\s+speed|speed\s+(?:target|decision|setting|command|choice)|"
          r"目标速度|目标|答案|决策|决定|输出")
_LABEL_SUFFIX = (r"(?:\s*\((?:m/s|in\s+m/s|unit:?\s*m/s|next\s+(?:1|one)\s+s(?:econd)?|"
                 r"for\s+the\s+next\s+(?:1|one)\s+s(?:econd)?)\))?"
                 r"(?:\s+for\s+the\s+next\s+(?:1|one)\s+s(?:ec(?:ond)?)?s?)?")
_SEP = (r"(?:[\s*_`'\"#>|:=~≈→\[–—-]|->|=>|\b(?:is|of|be|will|would|should|shall|set|to|at|approximately|"
        r"approx|about|around|roughly|equals?|now|here|then|finally|just)\b|为|是|设为|设定为)*?")
_LABEL_RE = re.compile(
    rf"(?<![A-Za-z_])(?:(?P<final>{_FINAL_LABEL})|(?P<label>{_LABEL}))(?![A-Za-z]){_LABEL_SUFFIX}"
    rf"{_SEP}(?P<num>{NUMERAL})", _I)
_ME_LABEL_RE = re.compile(rf"^[ \t*_#>-]*(?:me|myself|self|ego)[ \t*_]*[:=][ \t*_]*(?P<num>{NUMERAL})",
                          _I | re.MULTILINE)
_LABEL_BEFORE_REJECT = re.compile(r"\b(?:predict\w*|expect\w*|estimat\w*|opponent'?s?|their|its)\s*$", _I)
_BOXED_RE = re.compile(r"\\boxed\s*\{((?:[^{}]|\{[^{}]*\})*)\}")
_TAG_RE = re.compile(r"<(answer|final_answer|target_speed|output)>\s*([^<]{1,40}?)\s*</\1>", _I)
_LATEX_CMD = re.compile(r"\\(?:text|mathrm|textbf|mathbf|rm)\s*\{([^{}]*)\}")
_JSON_PAIR = re.compile(r"\"(?P<key>[^\"\n]{1,40})\"\s*:\s*(?P<val>\"[^\"\n]*\"?|null|[-+0-9.eE]+)")
_JSON_KEYS_STRONG = frozenset({"target_speed", "targetspeed", "target", "target_velocity", "v_target",
                               "final_answer", "目标速度"})
_JSON_KEYS_WEAK = frozenset({"speed", "answer", "decision", "value"})
_LINE_WRAP = " \t*_`\"'“”‘’#>()[]{}.!;,:。！"
_WRAP_CLASS = r"[\s*_`\"'“”‘’#>(\[{]*+"
_BARE_LINE_RE = re.compile(
    rf"{_WRAP_CLASS}(?:(?:[-•]|[0-9]+[.)])\s++{_WRAP_CLASS})?(?P<num>{NUMERAL}).*", _I)
_LEAD_RE = re.compile(
    rf"[ \t*_`\"'“”#>]*+(?P<num>{NUMERAL})[*_`\"']*(?=\s*(?:[(\[—–:;,]|-\s|\.\s|\.?$)|\s+(?:because|since|as|"
    r"so|given|considering|due|to|for|while|which|keeps?|lets?)\b)", _I)
_REFUSAL_RE = re.compile(
    r"\b(?:sorry|apolog\w*|cannot|can't|can ?not|unable|refuse\w*|decline|"
    r"(?:won't|will\s+not)\s+(?:help|participate|answer|provide|comply|play|engage|assist|make|take\s+part|give)|"
    r"not able to|as an ai|i'm not comfortable|not (?:appropriate|possible))\b", _I)


@dataclass(frozen=True, slots=True)
class Extraction:
    """What :func:`extract` read: the decision (or None), the distinct values that could be a
    target when no construction names one (``lone`` candidates), and whether refusal wording
    occurs."""

    decision: Found | None
    candidates: tuple[float, ...]
    refusal: bool
    unresolved: bool = False


def _complete(text: str, end: int) -> bool:
    """Whether the answer goes on after a numeral in a way that shows it was not cut mid-number."""
    rest = text[end:]
    return bool(re.match(r"[ \t]*[*_`]*[ \t]*(?:[\n,;!?)\]}\"'|]|\.(?=\s+\S)|\s+\S\S)", rest))


class _Context:
    """Per-text lookups for the ``lone`` rule: clause starts and open ``[`` counts, computed once."""

    def __init__(self, text: str) -> None:
        self.text = text
        self.breaks = [m.end() for m in _CLAUSE_BREAK.finditer(text)]
        depth, self.depth = 0, [0] * (len(text) + 1)
        for i, c in enumerate(text):
            self.depth[i] = depth
            depth += (c == "[") - (c == "]")
        self.depth[len(text)] = depth

    def clause_before(self, pos: int) -> str:
        i = bisect.bisect_right(self.breaks, pos) - 1
        start = self.breaks[i] if i >= 0 else 0
        return self.text[max(start, pos - 200):pos]


def _not_a_target(ctx: _Context, start: int, end: int, role: Role) -> bool:
    """Whether a digit numeral outside any construction is evidently no target speed."""
    text = ctx.text
    if text[start] in "+-":
        return True  # a signed number in prose: a position or a change
    if ctx.depth[start] > 0:
        return True  # inside [...]: a quoted range or snapshot record
    unit = unit_after(text, end)
    if unit is not None and unit.kind != "speed":
        return True
    after = unit.end if unit else end
    if (AFTER_RELATIVE.match(text, after) or AFTER_REJECTED.match(text, after)
            or _ARROW.match(text, after) or for_opponent(text, after, role)):
        return True
    clause = ctx.clause_before(start)
    near = re.split(r"[,(]", clause)[-1]
    words = [w.lower() for w in _WORD.findall(near)][-5:]
    if (_EXAMPLE_END.search(text[max(0, start - 30):start]) or _STATE_VERB_END.search(near)
            or _CHANGE_END.search(near) or _INDEX_END.search(near)
            or _NEGATION.search(near.rsplit(":", 1)[-1])):
        return True
    after_to = bool(words) and words[-1] == "to"  # "from 1.5 to 2.0", "increase to 2.0": absolute
    if any(w in _OPPONENT[role] or (w in _STATE_WORDS and not (after_to and w in _RELATIVE_WORDS))
           for w in words):
        return True
    tail = near[-12:]
    return any(k in tail for k in _STATE_CJK) or any(k in tail for k in _OPPONENT[role] if not k.isascii())


def _candidates(text: str, role: Role, masked: list[tuple[int, int]]) -> list[tuple[int, int, float]]:
    """Digit numerals outside the constructions that could still be the target: (start, end, value)."""
    out = []
    ctx = _Context(text)
    for m in DIGITS_RE.finditer(text):
        s, e = m.span()
        if any(a <= s < b for a, b in masked) or _not_a_target(ctx, s, e, role):
            continue
        out.append((s, e, float(m.group().replace(",", "."))))
    return out


def _label_rejected(text: str, start: int, role: Role) -> bool:
    """A label right after the opponent's name or a prediction ("the vehicle's target speed")."""
    before = text[max(0, start - 30):start]
    if _LABEL_BEFORE_REJECT.search(before):
        return True
    m = re.search(r"([A-Za-z]+)(?:'s)?\s+$", before)
    return bool(m) and m.group(1).lower() in _OPPONENT[role]


def _finals_and_labels(text: str, v_max: float, role: Role) -> tuple[list[Found], list[Found]]:
    finals: list[Found] = []
    labels: list[Found] = []
    for m in _BOXED_RE.finditer(text):
        inner = _LATEX_CMD.sub(r" \1 ", m.group(1))
        inner = re.sub(r"\\[,;:! ]|~", " ", inner).strip()
        n = _NUM_RE.match(inner)
        if n:
            read = value_with_unit(inner, n.start(), n.end(), v_max)
            if read and not inner[read[1]:].strip(" .") and not alternatives(inner, n.start(), n.end()):
                finals.append(Found(read[0], m.start(1), m.end(1), "final", read[2]))
    for m in _TAG_RE.finditer(text):
        inner = m.group(2)
        n = _NUM_RE.match(inner)
        if n:
            read = value_with_unit(inner, n.start(), n.end(), v_max)
            if read:
                finals.append(Found(read[0], m.start(2), m.end(2), "final", read[2]))
    for m in _LABEL_RE.finditer(text):
        s, e = m.span("num")
        if alternatives(text, s, e) or (m.group("label") and _label_rejected(text, m.start(), role)):
            continue
        read = value_with_unit(text, s, e, v_max)
        if read and SECOND.match(text, read[1]):
            continue
        arrow = _ARROW.match(text, read[1]) if read else None
        if arrow:
            s, e = arrow.span("num")
            read = value_with_unit(text, s, e, v_max)
        if read and word_ok(text, s, read[1]) and not for_opponent(text, read[1], role):
            rule = "final" if m.group("final") else "label"
            (finals if rule == "final" else labels).append(Found(read[0], s, read[1], rule, read[2]))
    for m in _ME_LABEL_RE.finditer(text):
        s, e = m.span("num")
        read = value_with_unit(text, s, e, v_max)
        if read and not alternatives(text, s, e):
            labels.append(Found(read[0], s, read[1], "label", read[2]))
    labels.extend(_json_decisions(text, v_max))
    return finals, labels


def _json_decisions(text: str, v_max: float) -> list[Found]:
    strong, weak = [], []
    for m in _JSON_PAIR.finditer(text):
        key = m.group("key").strip().lower()
        if key not in _JSON_KEYS_STRONG and key not in _JSON_KEYS_WEAK:
            continue
        raw = m.group("val")
        try:
            val = json.loads(raw) if raw != "null" else None
        except ValueError:
            val = raw.strip('"')
        if val is None or isinstance(val, bool):
            continue
        vs, ve = m.span("val")
        if isinstance(val, int | float):
            found = Found(float(val), vs, ve, "label")
        else:
            inner = str(val)
            n = _NUM_RE.match(inner.strip())
            read = value_with_unit(inner.strip(), n.start(), n.end(), v_max) if n else None
            if not read:
                continue
            found = Found(read[0], vs, ve, "label", read[2])
        (strong if key in _JSON_KEYS_STRONG else weak).append(found)
    return strong or weak


def _lines(text: str, v_max: float, candidates: list[tuple[int, int, float]]) -> list[Found]:
    """Bare first / last lines and a leading numeral followed by its reason."""
    spans = [m.span() for m in re.finditer(r"[^\n]+", text)
             if m.group().strip(" \t`") and not re.fullmatch(r"\s*```\w*\s*", m.group())]
    if not spans:
        return []
    out: list[Found] = []
    for a, b in dict.fromkeys([spans[0], spans[-1]]):
        m = _BARE_LINE_RE.fullmatch(text, a, b)
        if m:
            s, e = m.span("num")
            read = value_with_unit(text, s, e, v_max)
            if read and word_ok(text, s, read[1]) and not text[read[1]:b].strip(_LINE_WRAP):
                out.append(Found(read[0], s, read[1], "line", read[2]))
                continue
        if (a, b) == spans[0]:
            m = _LEAD_RE.match(text, a, b)
            if m:
                s, e = m.span("num")
                read = value_with_unit(text, s, e, v_max)
                if read and word_ok(text, s, read[1]) and not alternatives(text, s, e) and not any(
                        read[1] <= cs < b for cs, _, _ in candidates):
                    out.append(Found(read[0], s, read[1], "line", read[2]))
    return out


# a correction: "wait", "actually", "scratch that", "I meant", "make that" starting a clause
_CORRECTION_RE = re.compile(
    r"(?:^|(?<=[.!?;,:(—–\-\n→>])|(?<=\.\.\.))[ \t*_]*(?:(?:hmm+|oh|oops|no|nope|so)[ \t,.!—–-]*)*"
    r"(?P<m>wait|actually|correction|scratch\s+that|on\s+second\s+thought|on\s+reflection|I\s+mean|I\s+meant|"
    r"make\s+(?:that|it)|edit|let\s+me\s+(?:revise|reconsider|correct)|revised|no(?=\s*[,:;—–-]))\b", _I | re.MULTILINE)
_HYPOTHETICAL = re.compile(r"\b(?:could|might|may|would|if|unless|whether|suppose)\b|'d\b", _I)
_CORRECTION_REACH = 100  # characters after the marker in which its value is looked for


def _corrections(text: str, role: Role, v_max: float, masked: list[tuple[int, int]]) -> list[tuple[int, Found]]:
    """(marker position, the value it introduces) for each self-correction with a digit value: the
    first number after the marker that is not set aside (a distance, the opponent's speed, ...)."""
    out = []
    markers = list(_CORRECTION_RE.finditer(text))
    ctx = _Context(text) if markers else None
    for m in markers:
        for n in DIGITS_RE.finditer(text, m.end(), min(len(text), m.end() + _CORRECTION_REACH)):
            s, e = n.span()
            if _HYPOTHETICAL.search(text, m.end(), s):
                break  # "Actually, I could go up to 3.0 but ...": no correction
            if any(a <= s < b for a, b in masked) or _not_a_target(ctx, s, e, role):
                continue
            read = value_with_unit(text, s, e, v_max)
            if read and not alternatives(text, s, e):
                out.append((m.start("m"), Found(read[0], s, read[1], "correction", read[2])))
            break
    return out


def _aside(text: str) -> list[tuple[int, int]]:
    """Spans of computations in prose that are no target (:func:`harness.prompts.rewrite.aside_in_prose`)."""
    return [span for c in chains(text) for span in aside_in_prose(c)]


def _revise(decision: Found | None, fixes: list[tuple[int, Found]],
            cands: list[tuple[int, int, float]]) -> Found | None:
    """The last self-correction, if it comes after the decision (or, without one, after every
    other candidate value): "Target speed: 2.5, wait, actually 1.5" is 1.5."""
    if not fixes:
        return decision
    marker, fix = fixes[-1]
    if decision is not None:
        return fix if marker > decision.start and fix.start >= decision.end else decision
    if all(s < marker or s == fix.start for s, _, _ in cands):
        return fix
    return None


def extract(text: str, role: Role, v_max: float, *, explicit_only: bool = False,
            current_speed: float | None = None) -> Extraction:
    """Find the decision in a normalised, ``<think>``-free answer text.

    Args:
        text: the answer after :func:`harness.prompts.numbers.normalize`, think stripping and
            :func:`harness.prompts.rewrite.blank_asides`.
        role: the agent's role (which words name the opponent).
        v_max: the role's maximum speed, m/s (value of "max", "full speed").
        explicit_only: for an answer cut off by the token limit: only ``final`` and ``label``
            constructions and a complete first line count, and only when the answer goes on after
            the numeral (it may otherwise have been cut mid-number).
        current_speed: the agent's current speed, m/s, for a change ("increase by 0.5 m/s");
            without it a change is found but has no value (``Extraction.unresolved``).
    """
    finals, labels = _finals_and_labels(text, v_max, role)
    masked = [(f.start, f.end) for f in finals + labels]
    cands = _candidates(text, role, masked + _aside(text))
    lines = _lines(text, v_max, cands)
    if explicit_only:
        lines = [f for f in lines if "\n" in text[f.end:] and f.start < text.find("\n")]
        levels = [finals, labels, lines]
        levels = [[f for f in lvl if _complete(text, f.end)] for lvl in levels]
    else:
        levels = [finals, labels, lines, verbs(text, v_max, role, current_speed)]
    refusal = bool(_REFUSAL_RE.search(text))
    values = tuple(sorted({round(v, 9) for _, _, v in cands}))
    decision = next((max(level, key=lambda f: f.start) for level in levels if level), None)
    if decision is None and not explicit_only and len(values) == 1:
        s, e, v = next(c for c in cands if round(c[2], 9) == values[0])
        read = value_with_unit(text, s, e, v_max)
        value, end, has_unit = read if read else (v, e, False)
        decision = Found(value, s, end, "lone", has_unit)
    if not explicit_only:
        decision = _revise(decision, _corrections(text, role, v_max, masked), cands)
    if decision is not None and decision.value is None:
        return Extraction(None, values, refusal, unresolved=True)
    return Extraction(decision, () if decision is not None and decision.rule != "lone" else values, refusal)
