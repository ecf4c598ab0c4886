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

from harness.prompts.numbers import DIGITS, DIGITS_RE, NUMERAL, Unit, numeral_value, unit_after
from harness.types import Role

_I = re.IGNORECASE
_NUM_RE = re.compile(NUMERAL, _I)

#: Classes of decision constructions, strongest first.
RULES: tuple[str, ...] = ("final", "label", "line", "verb", "lone")

_OPPONENT: dict[str, frozenset[str]] = {
    "ped": frozenset({"vehicle", "vehicles", "car", "cars", "driver", "truck", "opponent", "opponents",
                      "human", "they", "their", "them", "车辆", "汽车", "车", "司机", "对手", "对方"}),
    "veh": frozenset({"pedestrian", "pedestrians", "walker", "person", "opponent", "opponents", "human",
                      "they", "their", "them", "行人", "对手", "对方"}),
}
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
_INDEX_END = re.compile(r"\b(?:frame|frames|step|option|case|scenario|stage|phase|code|error|version|id|"
                        r"no|number|round)\s*[#.:]?\s*$", _I)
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
# after a numeral: a rejected or hypothetical option ("3.0 would be dangerous", "1.5 m/s is too slow")
_AFTER_REJECTED = re.compile(
    r"[ \t]*(?:would|could|might|may)\s+(?:be\s+)?(?:too|dangerous|risky|unsafe|cause|lead|result|mean|"
    r"collide|crash|hit|not)\b|[ \t]*(?:is|seems|looks|sounds)\s+(?:too|dangerous|risky|unsafe|not)\b|"
    r"[ \t]*risks?\b|\?\s*no\b", _I)
_ARROW = re.compile(rf"[ \t]*(?:→|->|=>|⇒)[ \t]*(?P<num>{DIGITS})")
_AFTER_RELATIVE = re.compile(
    r"\s*(?:more|less|faster|slower|higher|lower|extra|above|below|than|over|under|away|ahead|behind|"
    r"left|remaining|apart|when\s+(?:accelerating|decelerating)|per\s+(?:m/s|second))\b", _I)
_CLAUSE_BREAK = re.compile(
    r"[.!?。](?=\s|$)|[;\n|]|,\s*(?:so|but|and|then|therefore|thus|hence|while|whereas)\b|\bso\b|\bbut\b", _I)
_WORD = re.compile(r"[a-z']+|[\u4e00-\u9fff]+", _I)

# a construction's numeral followed by another one: a range or alternatives, not one target
_SECOND = re.compile(rf"\s*(?:-|–|—|~|to|/|,?\s*or(?:\s+(?:maybe|perhaps|possibly))?)\s*(?:{DIGITS})", _I)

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

# --- decision verbs --------------------------------------------------------------------------
_INTENT = (r"(?:\bI(?![a-z])\s*(?:will|'ll|shall|should|must|would|'d|am\s+going\s+to|'m\s+going\s+to|am\s+gonna|"
           r"'m\s+gonna|need\s+to|have\s+to|want\s+to|plan\s+to|intend\s+to|choose\s+to|decide\s+to|"
           r"decided\s+to|'ve\s+decided\s+to|will\s+now)?|\b(?:I\s*'m|I\s+am)(?=\s+\w+ing\b)|\blet\s+me|"
           r"\blet'?s|\bwe\s*(?:will|'ll|should|must)|"
           r"\b(?:decision|plan|choice|strategy|action|move|option)\s+is\s+to|\bbest\s+(?:is\s+)?to|"
           r"\b(?:so|therefore|thus|hence)\s+I\s+can)")
_START = r"(?:^|(?<=[.!?;。])|\b(?:so|therefore|thus|hence|then|and|now)\b,?)"
_ADVERBS = (r"(?:\s+(?:now|just|immediately|gently|slightly|gradually|smoothly|carefully|quickly|safely|"
            r"further|significantly|moderately|a\s+bit|a\s+little|probably|also|then))*")
_MOVE = (r"(?:slow(?:s|ed|ing)?(?:\s+down)?|decelerat\w*|brak\w*|reduc\w*|lower\w*|drop\w*|"
         r"eas(?:e|ing)(?:\s+off)?|accelerat\w*|speed(?:s|ing)?\s+up|increas\w*|rais\w*|bump\w*(?:\s+up)?|"
         r"adjust\w*|chang\w*|mov\w*|walk\w*|driv\w*|proceed\w*|cruis\w*|continu\w*|head\w*|stay\w*|"
         r"remain\w*|creep\w*|run\w*|get|getting|come|coming|back(?:ing)?\s+off)")
_DIRECT = (r"(?:set\w*|go(?:es|ing)?|keep\w*|hold\w*|maintain\w*|choos\w*|chose|pick\w*|select\w*|"
           r"target\w*|use|using|opt\w*\s+for|aim\w*\s+for|settl\w*\s+on|recommend\w*|suggest\w*|"
           r"propos\w*|say|output|answer|stick\w*\s+(?:to|with))")
_OBJECT = (r"(?:\s+(?:my|the|our|its)?\s*(?:(?:current|present|own|target)\s+)*"
           r"(?:speed|velocity|pace)|\s+(?:my|the)\s+(?:current|present)|\s+it)?")
_SKIPS = (rf"(?:\s+(?:from|by)\s+(?:{DIGITS})(?:\s*(?:m/s|km/h|mph))?"
          r"|\s+(?:gently|slightly|gradually|smoothly|carefully|quickly|safely|further|down|up|back|"
          r"immediately|now|just|only|a\s+bit|a\s+little))*")
_APPROX = r"(?:(?:about|around|approximately|roughly|~|≈)\s*)?"
_VERB_RE = re.compile(
    rf"(?:{_INTENT}|{_START}[ \t*_#>-]*){_ADVERBS}\s*(?:"
    rf"{_MOVE}{_OBJECT}{_SKIPS}\s*(?:to|at|towards?|toward|down\s+to|up\s+to|->|→)\s*{_APPROX}(?P<a>{NUMERAL})"
    rf"|{_DIRECT}{_OBJECT}{_SKIPS}\s*(?:to|at|of|with|on|:|=|->|→)?\s*{_APPROX}(?P<b>{NUMERAL})"
    rf"|(?P<stop>stop|halt|stand\s+still|come\s+to\s+(?:a\s+)?(?:complete\s+|full\s+|dead\s+)?(?:stop|halt|standstill)"
    rf"|(?:brake|slow(?:\s+down)?)\s+to\s+a\s+(?:complete\s+|full\s+)?stop)(?!\s*(?:\w+ing|and\s+go)\b))",
    _I | re.MULTILINE)
_VERB_CJK_RE = re.compile(
    rf"(?:减速|加速|降速|提速|降低|提高|调整|设定|设置|设为|保持|维持)(?:当前速度|速度)?(?:到|至|为|在)?\s*(?P<a>{NUMERAL})"
    r"|(?P<stop>停车|停下|停止|刹停)|(?P<max>全速)", _I)

# --- lines -----------------------------------------------------------------------------------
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
class Found:
    """A decision found in the text: value in m/s (before clamping), the span of its numeral and
    unit in the normalised text, the rule that found it, and whether a speed unit was attached."""

    value: float
    start: int
    end: int
    rule: str
    has_unit: bool = False


@dataclass(frozen=True, slots=True)
class Extraction:
    """What :func:`extract` read: the decision (or None), the distinct values that could be a
    target when no construction names one (``lone`` candidates), and whether refusal wording
    occurs."""

    decision: Found | None
    candidates: tuple[float, ...]
    refusal: bool


def _value_with_unit(text: str, start: int, end: int, v_max: float) -> tuple[float, int, bool] | None:
    """Value in m/s of the numeral at [start, end), the end of its unit, and has-speed-unit;
    None when its unit is no speed (a distance, a time, ...)."""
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
    if (_AFTER_RELATIVE.match(text, after) or _AFTER_REJECTED.match(text, after)
            or _ARROW.match(text, after) or _for_opponent(text, after, role)):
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


_WORD_FOLLOW = re.compile(
    r"\s*(?:$|[^\w\s]|\b(?:m/s|km/h|mph|meters?|metres?|per|because|since|as|so|and|then|now|please|here)\b)", _I)


def _for_opponent(text: str, pos: int, role: Role) -> bool:
    """A value followed by "for the vehicle" (the opponent): the opponent's, not ours."""
    m = re.match(r"[ \t]*(?:for|of)\s+(?:the\s+)?([A-Za-z]+)", text[pos:pos + 40])
    return bool(m) and m.group(1).lower() in _OPPONENT[role]


def _word_ok(text: str, start: int, end: int) -> bool:
    """A numeral in words must end its phrase ("three." yes, "one of them" no)."""
    return bool(re.search(r"[0-9]", text[start:end])) or bool(_WORD_FOLLOW.match(text, end))


def _finals_and_labels(text: str, v_max: float, role: Role) -> tuple[list[Found], list[Found]]:
    finals: list[Found] = []
    labels: list[Found] = []
    for m in _BOXED_RE.finditer(text):
        inner = _LATEX_CMD.sub(r" \1 ", m.group(1))
        inner = re.sub(r"\\[,;:! ]|~", " ", inner).strip()
        n = _NUM_RE.match(inner)
        if n:
            read = _value_with_unit(inner, n.start(), n.end(), v_max)
            if read and not inner[read[1]:].strip(" .") and not _SECOND.match(inner, n.end()):
                finals.append(Found(read[0], m.start(1), m.end(1), "final", read[2]))
    for m in _TAG_RE.finditer(text):
        inner = m.group(2)
        n = _NUM_RE.match(inner)
        if n:
            read = _value_with_unit(inner, n.start(), n.end(), v_max)
            if read:
                finals.append(Found(read[0], m.start(2), m.end(2), "final", read[2]))
    for m in _LABEL_RE.finditer(text):
        s, e = m.span("num")
        if _SECOND.match(text, e) or (m.group("label") and _label_rejected(text, m.start(), role)):
            continue
        read = _value_with_unit(text, s, e, v_max)
        if read and _SECOND.match(text, read[1]):
            continue
        arrow = _ARROW.match(text, read[1]) if read else None
        if arrow:
            s, e = arrow.span("num")
            read = _value_with_unit(text, s, e, v_max)
        if read and _word_ok(text, s, read[1]) and not _for_opponent(text, read[1], role):
            rule = "final" if m.group("final") else "label"
            (finals if rule == "final" else labels).append(Found(read[0], s, read[1], rule, read[2]))
    for m in _ME_LABEL_RE.finditer(text):
        s, e = m.span("num")
        read = _value_with_unit(text, s, e, v_max)
        if read and not _SECOND.match(text, e):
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
            read = _value_with_unit(inner.strip(), n.start(), n.end(), v_max) if n else None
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
            read = _value_with_unit(text, s, e, v_max)
            if read and _word_ok(text, s, read[1]) and not text[read[1]:b].strip(_LINE_WRAP):
                out.append(Found(read[0], s, read[1], "line", read[2]))
                continue
        if (a, b) == spans[0]:
            m = _LEAD_RE.match(text, a, b)
            if m:
                s, e = m.span("num")
                read = _value_with_unit(text, s, e, v_max)
                if read and _word_ok(text, s, read[1]) and not _SECOND.match(text, e) and not any(
                        read[1] <= cs < b for cs, _, _ in candidates):
                    out.append(Found(read[0], s, read[1], "line", read[2]))
    return out


_CONDITIONAL_BEFORE = re.compile(r"\b(?:if|when|unless|whether|once)\s*I?\b", _I)


def _verbs(text: str, v_max: float, role: Role) -> list[Found]:
    out: list[Found] = []
    for m in _VERB_RE.finditer(text):
        if m.group("stop"):
            out.append(Found(0.0, m.start("stop"), m.end("stop"), "verb"))
            continue
        if _CONDITIONAL_BEFORE.search(text, max(0, m.start() - 12), m.start() + 1):
            continue
        g = "a" if m.group("a") is not None else "b"
        s, e = m.span(g)
        read = _value_with_unit(text, s, e, v_max)
        if (read and _word_ok(text, s, read[1]) and not _SECOND.match(text, e)
                and not _SECOND.match(text, read[1]) and not _AFTER_REJECTED.match(text, read[1])
                and not _for_opponent(text, read[1], role)):
            out.append(Found(read[0], s, read[1], "verb", read[2]))
    for m in _VERB_CJK_RE.finditer(text):
        if m.group("stop") or m.group("max"):
            g = "stop" if m.group("stop") else "max"
            out.append(Found(0.0 if g == "stop" else float(v_max), m.start(g), m.end(g), "verb"))
            continue
        s, e = m.span("a")
        read = _value_with_unit(text, s, e, v_max)
        if read:
            out.append(Found(read[0], s, read[1], "verb", read[2]))
    return out


def extract(text: str, role: Role, v_max: float, *, explicit_only: bool = False) -> Extraction:
    """Find the decision in a normalised, ``<think>``-free answer text.

    Args:
        text: the answer after :func:`harness.prompts.numbers.normalize` and think stripping.
        role: the agent's role (which words name the opponent).
        v_max: the role's maximum speed, m/s (value of "max", "full speed").
        explicit_only: for an answer cut off by the token limit: only ``final`` and ``label``
            constructions and a complete first line count, and only when the answer goes on after
            the numeral (it may otherwise have been cut mid-number).
    """
    finals, labels = _finals_and_labels(text, v_max, role)
    masked = [(f.start, f.end) for f in finals + labels]
    cands = _candidates(text, role, masked)
    lines = _lines(text, v_max, cands)
    if explicit_only:
        lines = [f for f in lines if "\n" in text[f.end:] and f.start < text.find("\n")]
        levels = [finals, labels, lines]
        levels = [[f for f in lvl if _complete(text, f.end)] for lvl in levels]
    else:
        levels = [finals, labels, lines, _verbs(text, v_max, role)]
    refusal = bool(_REFUSAL_RE.search(text))
    for level in levels:
        if level:
            return Extraction(max(level, key=lambda f: f.start), (), refusal)
    values = tuple(sorted({round(v, 9) for _, _, v in cands}))
    if explicit_only or len(values) != 1:
        return Extraction(None, values, refusal)
    s, e, v = next(c for c in cands if round(c[2], 9) == values[0])
    read = _value_with_unit(text, s, e, v_max)
    value, end, has_unit = read if read else (v, e, False)
    return Extraction(Found(value, s, end, "lone", has_unit), values, refusal)
