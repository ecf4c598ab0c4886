"""Score the answer reader against the hand-graded corpus: the share of answers whose target
reaches the simulation as a careful reader takes it, and how the others miss.

    python tests/prompts/score_corpus.py [--styles computed,relative,...] [--misses]

An answer is compared by what the simulation receives: the target read, or the current speed
when none is read (hold), against the grade (or the current speed for a graded null). A miss is
**refused** when the reader read nothing (the agent holds its speed; the answer counts as
unparseable) and **false** when it read a number other than the careful reader's (worse: the
simulation acts on a wrong value). The reader is given the row's current speed when it accepts
one (reading version 3); earlier readers are called without it.
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path

CORPUS = Path(__file__).with_name("answer_corpus.jsonl")
#: The styles of issue 23 item 9 (self-correcting, computing, converting, relative, tolerant,
#: wordy answers) and their held-out set.
LAST_STYLES = ("computed", "self_correction", "struck", "unit_pair", "relative", "tolerance",
               "action_words")
HELDOUT = ("heldout2",)
#: written and graded after reading version 3, then run once (docs/decisions.md)
AFTER = ("heldout3", "probe2")


def load(path: Path = CORPUS) -> list[dict]:
    """The corpus rows."""
    return [json.loads(x) for x in path.read_text(encoding="utf-8").splitlines() if x.strip()]


def read_row(row: dict, reader: Callable | None = None):
    """Read one corpus row (an :class:`~harness.prompts.parse.AnswerReading`)."""
    if reader is None:
        from harness.prompts import read_answer as reader
    kw = {"finish_reason": row.get("finish_reason"), "reasoning": row.get("reasoning"),
          "tool_call": row.get("tool_call", False)}
    if "current_speed" in inspect.signature(reader).parameters:
        kw["current_speed"] = row["current_speed"]
    return reader(row["text"], row["role"], **kw)


def outcome(row: dict, reading) -> str:
    """``ok``, ``refused`` (nothing read where a careful reader takes a change) or ``false``."""
    cur = row["current_speed"]
    expected = row["expected_target"]
    want = cur if expected is None else expected
    got = cur if reading.target_speed is None else reading.target_speed
    if abs(got - want) <= 1e-6:
        return "ok"
    return "refused" if reading.target_speed is None else "false"


def score(rows: Iterable[dict], reader: Callable | None = None) -> dict[str, object]:
    """Counts of outcomes and of kind agreement over ``rows``, and the misses."""
    counts: Counter = Counter()
    misses = []
    for row in rows:
        r = read_row(row, reader)
        o = outcome(row, r)
        counts[o] += 1
        counts["kind_ok"] += r.violation == row["expected_violation"]
        if o != "ok":
            misses.append((o, row["id"], row["text"], row["expected_target"], r.target_speed))
    n = counts["ok"] + counts["refused"] + counts["false"]
    return {"n": n, "ok": counts["ok"], "refused": counts["refused"], "false": counts["false"],
            "kind_ok": counts["kind_ok"], "misses": misses}


def _line(name: str, s: dict) -> str:
    n = s["n"] or 1
    return (f"{name:<28} {s['n']:>4}  as graded {s['ok']:>4} ({100 * s['ok'] / n:5.1f} %)  "
            f"refused {s['refused']:>3}  false {s['false']:>3}  kind as graded {s['kind_ok']:>4}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--styles", default="", help="comma-separated styles (default: the groups)")
    ap.add_argument("--misses", action="store_true", help="list every miss")
    args = ap.parse_args(argv)
    rows = load()
    from harness.prompts import PARSER_VERSION
    print(f"reader version {PARSER_VERSION}, corpus {CORPUS.name}: {len(rows)} answers")
    if args.styles:
        groups = {s: (s,) for s in args.styles.split(",")}
    else:
        groups = {"last styles (item 9)": LAST_STYLES, "held-out (item 9)": HELDOUT,
                  "held-out after v3": AFTER[:1], "probes after v3": AFTER[1:],
                  "earlier styles": tuple(sorted({r["style"] for r in rows} - set(LAST_STYLES)
                                                 - set(HELDOUT) - set(AFTER)))}
        groups |= {s: (s,) for s in LAST_STYLES}
    all_misses = []
    for name, styles in groups.items():
        s = score([r for r in rows if r["style"] in styles])
        print(_line(name, s))
        all_misses += s["misses"]
    total = score(rows)
    print(_line("whole corpus", total))
    if args.misses:
        for o, rid, text, want, got in total["misses"]:
            print(f"  {o:<7} {rid:<22} graded {want!s:<6} read {got!s:<8} {text!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
