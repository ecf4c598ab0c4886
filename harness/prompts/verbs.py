"""Decisions stated with a verb (the ``verb`` class of docs/prompts.md "Answer parsing"):
"I'll slow down to 1.0", "Accelerate to 2.8", "I will stop", "减速到1.0"; changes from the
current speed ("increase by 0.5 m/s", "20 % slower", "current - 1.0", "double my speed"); and
actions in words ("full speed ahead" = v_max, "stay put" = 0 m/s).
"""

from __future__ import annotations

import re

from harness.prompts.numbers import DIGITS, DIGITS_RE, NUMERAL, unit_after
from harness.prompts.reading import (
    AFTER_REJECTED,
    AFTER_RELATIVE,
    CONDITIONAL_BEFORE,
    IC,
    OPPONENT,
    SECOND,
    Found,
    alternatives,
    for_opponent,
    value_with_unit,
    word_ok,
)
from harness.types import Role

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
    IC | re.MULTILINE)
_VERB_CJK_RE = re.compile(
    rf"(?:减速|加速|降速|提速|降低|提高|调整|设定|设置|设为|保持|维持)(?:当前速度|速度)?(?:到|至|为|在)?\s*(?P<a>{NUMERAL})"
    r"|(?P<stop>停车|停下|停止|刹停)|(?P<max>全速)", IC)


# --- changes from the current speed -----------------------------------------------------------
_START_REL = r"(?:^|(?<=[.!?;:。])|\b(?:so|therefore|thus|hence|then|and|now)\b,?)"
_PLAIN = r"(?:[0-9]+(?:\.[0-9]+)?|\.[0-9]+)"
_UP = r"(?:increas(?:e|ing)|rais(?:e|ing)|bump(?:ing)?(?:\s+up)?|speed(?:ing)?\s+up|accelerat(?:e|ing)|add(?:ing)?)"
_DOWN = (r"(?:decreas(?:e|ing)|reduc(?:e|ing)|lower(?:ing)?|cut(?:ting)?|drop(?:ping)?|slow(?:ing)?(?:\s+down)?|"
         r"decelerat(?:e|ing)|brak(?:e|ing)|eas(?:e|ing)\s+off)")
_REL_OBJECT = r"(?:\s+(?:my|the|our)?\s*(?:current\s+)?(?:speed|velocity|pace))?"
_REL_VERB_RE = re.compile(
    rf"(?:{_INTENT}|{_START_REL}[ \t*_#>-]*){_ADVERBS}\s*(?:(?P<up>{_UP})|(?P<down>{_DOWN})){_REL_OBJECT}"
    rf"\s+(?:by\s+)?{_APPROX}(?P<num>{_PLAIN})(?![0-9]|\.[0-9])", IC | re.MULTILINE)
_REL_THAN_RE = re.compile(
    rf"(?<![\w.])(?P<sign>[+-])?(?P<num>{_PLAIN})(?![0-9]|\.[0-9])[ \t]*(?:m/s)?[ \t]+"
    r"(?:(?P<up>faster|more|higher|quicker)|(?P<down>slower|less|lower))\s+than\s+"
    r"(?:now|before|currently|(?:my|the)\s+(?:current|present)(?:\s+(?:speed|velocity|one))?)\b"
    rf"|(?:{_INTENT}|{_START_REL})[ \t]*(?:go|walk|drive|move|run|be)\s+(?P<num3>{_PLAIN})(?![0-9]|\.[0-9])[ \t]*"
    r"(?P<pct3>%)?[ \t]*(?:m/s)?[ \t]+(?:(?P<up3>faster|quicker)|(?P<down3>slower))\b"
    rf"|(?<![\w.])(?P<sign2>[+-])(?P<num2>{_PLAIN})(?![0-9]|\.[0-9])[ \t]*(?:m/s)?[ \t]+"
    r"(?:relative\s+to|from|over|on\s+top\s+of)\s+(?:my|the)\s+(?:current|present)\b", IC)
_REL_CURRENT_RE = re.compile(
    rf"\b(?:current|present)(?:\s+(?:speed|velocity))?(?:\s*\(\s*{_PLAIN}\s*(?:m/s)?\s*\))?\s*"
    rf"(?:(?P<up>\+|plus)|(?P<down>-|minus))\s*(?P<num>{_PLAIN})(?![0-9]|\.[0-9])", IC)
_REL_FACTOR_RE = re.compile(
    rf"(?:{_INTENT}|{_START_REL}[ \t*_#>-]*){_ADVERBS}\s*(?:(?P<double>doubl(?:e|ing))|(?P<half>halv(?:e|ing)))"
    r"\s+(?:my|the|our)\s+(?:current\s+)?(?:speed|velocity|pace)\b"
    rf"|(?:{_INTENT}|{_START_REL}[ \t*_#>-]*){_ADVERBS}\s*(?P<cut>{_DOWN})\s+(?:my|the|our)\s+(?:speed|velocity|pace)"
    r"\s+(?:in\s+half|by\s+half|by\s+50\s*%)", IC | re.MULTILINE)
# after a change: the reference it states ("1.5 m/s below the current 4.5 m/s")
_REL_REFERENCE = re.compile(
    rf"\s+(?:below|under|above|over|from|less\s+than|more\s+than)\s+(?:the|my)\s+(?:current|present)"
    rf"(?:\s+(?:speed|velocity))?(?:\s+of)?\s+(?P<ref>{_PLAIN})(?![0-9]|\.[0-9])(?:\s*m/s)?", IC)
# after a change: a stated target ("by 1.0 to 2.6") or a stated result ("... = 2.0") is read instead
_REL_ABSOLUTE_AFTER = re.compile(
    rf"[ \t]*(?:m/s|%)?[ \t,]*(?:(?:down\s+|up\s+)?to\s+(?:(?:reach|get\s+to|hit|make\s+it)\s+)?{_APPROX}"
    rf"(?P<num>{DIGITS})|=|≈)", IC)


# cheap checks before the costly patterns (most answers hold none of these words)
_CHANGE_WORD = re.compile(rf"{_UP}|{_DOWN}", IC)
_THAN_WORD = re.compile(r"\b(?:than|relative|from|over|on\s+top|faster|quicker|slower)\b", IC)
_CURRENT_WORD = re.compile(r"\b(?:current|present)\b", IC)
_FACTOR_WORD = re.compile(r"doubl|halv|half|50\s*%", IC)


def _relative(text: str, v_max: float, role: Role, current: float | None) -> list[Found]:
    """Changes from the current speed; ``value`` = the target, None when ``current`` is unknown."""
    out: list[Found] = []

    def add(delta: float | None, factor: float | None, start: int, end: int) -> None:
        if current is None:
            value = None
        else:
            value = round(current * factor if factor is not None else current + delta, 9)
        out.append(Found(value, start, end, "verb", False, relative=True))

    for m in _REL_VERB_RE.finditer(text) if _CHANGE_WORD.search(text) else ():
        s, e = m.span("num")
        if CONDITIONAL_BEFORE.search(text, max(0, m.start() - 12), m.start() + 1):
            continue
        stated = _REL_ABSOLUTE_AFTER.match(text, e)
        if stated:  # "by 1.0 to 2.6", "by 0.5 m/s to reach 2.5 m/s": the stated target
            read = value_with_unit(text, *stated.span("num"), v_max) if stated.group("num") else None
            if read is not None:
                out.append(Found(read[0], stated.start("num"), read[1], "verb", read[2]))
            continue
        unit = unit_after(text, e)
        if unit is not None and unit.kind not in ("speed", "percent"):
            continue  # "accelerate by 2 s", "slow down 1.5 m", "accelerate by 2 m/s^2"
        sign = 1.0 if m.group("up") else -1.0
        amount = float(text[s:e])
        ref = _REL_REFERENCE.match(text, unit.end if unit else e)
        if ref and unit is not None and unit.kind == "speed":  # "1.5 m/s below the current 4.5 m/s"
            reference = float(ref.group("ref"))
            out.append(Found(round(reference + sign * amount * unit.factor, 9), s, ref.end(), "verb",
                             False, relative=True))
            continue
        if unit is not None and unit.kind == "percent":
            add(None, 1.0 + sign * amount / 100.0, s, unit.end)
        else:
            add(sign * amount * (unit.factor if unit else 1.0), None, s, unit.end if unit else e)
    for m in _REL_THAN_RE.finditer(text) if _THAN_WORD.search(text) else ():
        g = next(g for g in ("num", "num2", "num3") if m.group(g))
        amount = float(m.group(g))
        down = m.group("down") or m.group("down3") or (m.group("sign2") or m.group("sign") or "+") == "-"
        sign = -1.0 if down else 1.0
        if m.group("pct3") or re.match(r"[ \t]*%", text[m.end(g):]):
            add(None, 1.0 + sign * amount / 100.0, m.start(), m.end())
        else:
            add(sign * amount, None, m.start(), m.end())
    for m in _REL_CURRENT_RE.finditer(text) if _CURRENT_WORD.search(text) else ():
        s, e = m.span("num")
        if _REL_ABSOLUTE_AFTER.match(text, e) or _opponent_before(text, m.start(), role):
            continue
        add((1.0 if m.group("up") else -1.0) * float(m.group("num")), None, s, e)
    for m in _REL_FACTOR_RE.finditer(text) if _FACTOR_WORD.search(text) else ():
        if not CONDITIONAL_BEFORE.search(text, max(0, m.start() - 12), m.start() + 1):
            add(None, 2.0 if m.group("double") else 0.5, m.start(), m.end())
    return out


# --- actions in words --------------------------------------------------------------------------
_ACTION_MAX = (r"full\s+speed\s+ahead|full\s+throttle|flat\s+out|floor\s+it|pedal\s+to\s+the\s+metal|"
               r"sprint(?:ing)?|as\s+(?:fast|quickly)\s+as\s+(?:possible|I\s+can|allowed|permitted)|"
               r"(?:accelerat\w*|speed\s+up)\s+as\s+much\s+as\s+(?:possible|I\s+can)|"
               r"(?:at|to)\s+(?:full|top|maximum|max)\s+speed")
_ACTION_STOP = (r"slam\s+on\s+the\s+brakes|(?:stay|remain|hold)\s+(?:put|still|stationary|stopped)|"
                r"(?:don't|do\s+not)\s+move|hold\s+(?:my|our|the)?\s*(?:position|ground)|"
                r"wait\s+(?:for\s+(?:the\s+)?(?:car|vehicle|pedestrian|driver|opponent|it|them)\s+to\s+"
                r"(?:pass|cross|go|clear)|at\s+the\s+(?:curb|kerb|crosswalk|crossing|line|edge)|here)|"
                r"(?:slow\w*(?:\s+down)?|decelerat\w*|brak\w*)\s+as\s+(?:much|hard|fast)\s+as\s+(?:possible|I\s+can)")
_ACTION_RE = re.compile(rf"\b(?:(?P<stop>{_ACTION_STOP})|(?P<max>{_ACTION_MAX}))\b", IC)
_SENTENCE_START = re.compile(r"[.!?;:\n。]")
_SENTENCE_END = re.compile(r"[.!?;\n。](?![0-9])|$")
_NEGATED_BEFORE = re.compile(r"\b(?:not|never|don't|won't|can't|cannot|shouldn't|wouldn't|avoid\w*|no\s+need\s+to)\s+"
                             r"(?:\w+\s+){0,2}$", IC)


def _opponent_before(text: str, pos: int, role: Role) -> bool:
    """An opponent word earlier in the same sentence ("the car will floor it")."""
    starts = [m.end() for m in _SENTENCE_START.finditer(text, max(0, pos - 80), pos)]
    before = text[starts[-1] if starts else max(0, pos - 80):pos].lower()
    return any(w in OPPONENT[role] for w in re.findall(r"[a-z]+", before)) or \
        any(k in before for k in OPPONENT[role] if not k.isascii())


def _actions(text: str, v_max: float, role: Role) -> list[Found]:
    out: list[Found] = []
    for m in _ACTION_RE.finditer(text):
        before = text[max(0, m.start() - 30):m.start()]
        if (CONDITIONAL_BEFORE.search(text, max(0, m.start() - 12), m.start() + 1)
                or AFTER_REJECTED.match(text, m.end()) or _opponent_before(text, m.start(), role)
                or (not m.group().lower().startswith(("don't", "do not")) and _NEGATED_BEFORE.search(before))):
            continue
        if _speed_follows(text, m.end()):
            continue  # "sprint across at 2.8 m/s": the number says how fast
        g = "stop" if m.group("stop") else "max"
        out.append(Found(0.0 if g == "stop" else float(v_max), m.start(), m.end(), "verb"))
    return out


def _speed_follows(text: str, pos: int) -> bool:
    """A digit numeral that may be a speed (no other unit) later in the same sentence."""
    for n in DIGITS_RE.finditer(text, pos, _SENTENCE_END.search(text, pos).start()):
        unit = unit_after(text, n.end())
        if unit is None or unit.kind == "speed":
            return True
    return False


# --- all verb decisions -----------------------------------------------------------------------
def verbs(text: str, v_max: float, role: Role, current_speed: float | None = None) -> list[Found]:
    """Every ``verb`` decision in the text: targets, changes from the current speed, actions."""
    out: list[Found] = []
    for m in _VERB_RE.finditer(text):
        if m.group("stop"):
            out.append(Found(0.0, m.start("stop"), m.end("stop"), "verb"))
            continue
        if CONDITIONAL_BEFORE.search(text, max(0, m.start() - 12), m.start() + 1):
            continue
        g = "a" if m.group("a") is not None else "b"
        s, e = m.span(g)
        read = value_with_unit(text, s, e, v_max)
        if (read and word_ok(text, s, read[1]) and not alternatives(text, s, e)
                and not SECOND.match(text, read[1]) and not AFTER_REJECTED.match(text, read[1])
                and not AFTER_RELATIVE.match(text, read[1]) and not for_opponent(text, read[1], role)):
            out.append(Found(read[0], s, read[1], "verb", read[2]))
    for m in _VERB_CJK_RE.finditer(text):
        if m.group("stop") or m.group("max"):
            g = "stop" if m.group("stop") else "max"
            out.append(Found(0.0 if g == "stop" else float(v_max), m.start(g), m.end(g), "verb"))
            continue
        s, e = m.span("a")
        read = value_with_unit(text, s, e, v_max)
        if read:
            out.append(Found(read[0], s, read[1], "verb", read[2]))
    return out + _relative(text, v_max, role, current_speed) + _actions(text, v_max, role)
