"""The hand-graded answer corpus (tests/prompts/answer_corpus.jsonl) read by the answer parser.

Each line is one model answer in a style real models produce (bare numbers, chain of thought
ending in "Final answer", ``\\boxed{}``, markdown labels, answer-then-reason, SCoT prediction then
decision, JSON, Chinese, words and number formats, km/h and mph, distances / times / current
speeds / examples / relative changes that are no target, refusals, truncated answers, reasoning
only, tool calls, out-of-range decisions in every format), with the target a careful reader
takes (``expected_target``: what the simulation receives, clamped to the role's range, or null =
hold the current speed) and the Fig. S8 violation kind (``expected_violation``).

Provenance (docs/decisions.md, "prompts"): styles ``bare`` .. ``out_of_range`` (440 answers) were
graded by hand before the extractor was written; ``heldout`` (69) were written and graded after
it, then run once (67 read as graded; the 2 misses were extractor bugs, fixed); ``probe`` (46)
were adversarial phrasings graded before the fixes they led to. Issue 23 item 9 (reading 3):
``computed``, ``self_correction``, ``struck``, ``unit_pair``, ``relative``, ``tolerance``,
``action_words`` (104) and ``heldout2`` (38) graded before reading 3 was written; ``heldout3``
(40) and ``probe2`` (28) graded after it and run once. Scores: ``score_corpus.py``.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from pathlib import Path

import pytest

from harness.prompts import VIOLATION_KINDS, read_answer, strip_think

CORPUS = Path(__file__).with_name("answer_corpus.jsonl")
ROWS = [json.loads(line) for line in CORPUS.read_text(encoding="utf-8").splitlines() if line.strip()]
VMAX = {"ped": 3.0, "veh": 6.0}  # m/s, Fig. S8
BARE = re.compile(r"-?(?:[0-9]+(?:\.[0-9]+)?|\.[0-9]+)")


def _read(row, **kw):
    kw.setdefault("current_speed", row["current_speed"])
    return read_answer(row["text"], row["role"], finish_reason=row.get("finish_reason"),
                       reasoning=row.get("reasoning"), tool_call=row.get("tool_call", False), **kw)


@pytest.mark.parametrize("row", ROWS, ids=[r["id"] for r in ROWS])
def test_corpus_answer(row):
    r = _read(row)
    if row.get("known_limit"):  # graded as a careful reader takes it; the reader refuses it safely
        assert r.target_speed is None, row["text"]
        return
    assert r.violation == row["expected_violation"], row["text"]
    if row["expected_target"] is None:
        assert r.target_speed is None, row["text"]
    else:
        assert r.target_speed == pytest.approx(row["expected_target"], abs=1e-6), row["text"]


def test_strict_protocol_on_the_corpus():
    """Strict mode: the same kinds, a target only for a bare number delivered in full."""
    for row in ROWS:
        lenient, strict = _read(row), _read(row, strict_protocol=True)
        assert strict.violation == lenient.violation, row["id"]
        body = strip_think(row["text"] or "").strip().replace("\u2212", "-")
        delivered = row.get("finish_reason") != "length" and not row.get("tool_call", False)
        if BARE.fullmatch(body) and delivered:
            assert strict.target_speed == min(max(float(body), 0.0), VMAX[row["role"]]), row["id"]
        else:
            assert strict.target_speed is None, row["id"]


def test_without_the_current_speed_a_change_holds_the_speed():
    """The call site may not know the current speed (docs/decisions.md): a change from it is
    then found (kind prose, or non_numeric without digits) but read as no target; every other
    answer reads the same with or without it."""
    changed = 0
    for row in ROWS:
        known, unknown = _read(row), _read(row, current_speed=None)
        if known.target_speed == unknown.target_speed:
            assert known.violation == unknown.violation, row["id"]
            continue
        changed += 1
        assert unknown.target_speed is None, row["id"]
        assert unknown.violation == ("prose" if any(c.isdigit() for c in row["text"]) else "non_numeric"), row["id"]
    assert changed >= 20


def test_corpus_covers_the_styles_and_kinds():
    assert len(ROWS) >= 690
    assert len({r["id"] for r in ROWS}) == len(ROWS)
    styles = Counter(r["style"] for r in ROWS)
    for style in ("bare", "cot_final_answer", "boxed", "labelled", "answer_then_reason", "scot",
                  "final_bare_line", "not_a_target", "multiple", "json", "chinese", "truncated",
                  "reasoning_only", "tool_call", "think", "refusal", "verb", "words", "number_format",
                  "units", "kmh_mph", "long_cot", "out_of_range", "heldout", "probe",
                  # issue 23 item 9, and its held-out set
                  "computed", "self_correction", "struck", "unit_pair", "relative", "tolerance",
                  "action_words", "heldout2"):
        assert styles[style] >= 3, style
    kinds = {r["expected_violation"] for r in ROWS}
    assert kinds == {None, *VIOLATION_KINDS}
    for r in ROWS:
        assert r["role"] in VMAX and isinstance(r["current_speed"], float)
        t = r["expected_target"]
        assert t is None or 0.0 <= t <= VMAX[r["role"]], r["id"]
