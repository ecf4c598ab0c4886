"""``harness parse``: re-read recorded model answers with the answer parser (Fig. S8).

Input: JSON lines ``{"id", "text", "role", "current_speed", "finish_reason"?, "reasoning"?,
"tool_call"?}``. Output: each line as given plus ``target_speed`` (the decision read, m/s, before
clamping; null when none), ``sim_target`` (what the simulation receives: the decision clamped to
the role's range, or ``current_speed`` when there is none) and ``violation`` (the Fig. S8 kind).
Rules in docs/prompts.md ("Answer parsing"). Imports of the prompts stage happen inside.

A run's ``decisions.jsonl`` (its lines carry ``agent``, ``keyframe_id``, ``decision_index``,
``raw_answer``) is read too: every LLM decision's raw answer is re-read with today's reader
(the run's ``strict_protocol`` from its manifest, unless ``--strict-protocol``) and the
decisions whose value or violation kind differ from the recorded ones are listed (issue 31).
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from pathlib import Path

import typer

from harness import exitcodes
from harness.commands.common import fail

_OPTIONAL_STR = ("finish_reason", "reasoning")
_MAX_LISTED = 20


def _check(obj: object) -> str | None:
    """Why an input line is unusable, or None."""
    if not isinstance(obj, dict):
        return "expected a JSON object"
    missing = [k for k in ("id", "text", "role", "current_speed") if k not in obj]
    if missing:
        return "missing field " + ", ".join(repr(k) for k in missing)
    if isinstance(obj["id"], bool) or not isinstance(obj["id"], str | int):
        return "'id' must be a string or an integer"
    if obj["text"] is not None and not isinstance(obj["text"], str):
        return "'text' must be a string or null"
    if obj["role"] not in ("ped", "veh"):
        return f"'role' must be \"ped\" or \"veh\", not {json.dumps(obj['role'])}"
    v = obj["current_speed"]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
        return f"'current_speed' must be a finite number >= 0 (m/s), not {json.dumps(v)}"
    for k in _OPTIONAL_STR:
        if obj.get(k) is not None and not isinstance(obj[k], str):
            return f"'{k}' must be a string or null"
    if "tool_call" in obj and not isinstance(obj["tool_call"], bool):
        return "'tool_call' must be true or false"
    return None


def parse(
    file: Path = typer.Argument(..., help="Answers, one JSON object a line: id, text, role (ped|veh), "
                                "current_speed (m/s), and optionally finish_reason, reasoning, tool_call."),
    out: Path | None = typer.Option(None, "--out", help="Output JSON lines: each input line plus "
                                    "target_speed, sim_target and violation (required for an "
                                    "answers file; for a run's decisions.jsonl: the "
                                    "disagreements)."),
    strict_protocol: bool = typer.Option(False, "--strict-protocol", help="Read only bare numbers "
                                         "(Fig. S8 as the paper enforces it); the kinds are the same."),
) -> None:
    """Read recorded answers again: the decision, what the simulation receives, the violation kind.

    Bad input lines are reported as FILE:LINE with the reason and skipped; the good ones are
    still written, and the exit status is 1.
    """
    from harness.prompts import PARSER_VERSION, read_answer

    if out is not None and out.resolve() == file.resolve():
        fail(f"--out {out} is the input file; choose another path")
    try:
        data = file.read_bytes()
    except OSError as exc:
        fail(f"{file}: cannot read: {exc.strerror or exc}")
    if _is_decisions(data):
        raise typer.Exit(_reread_decisions(file, data, out, strict_protocol))
    if out is None:
        fail("--out is required for an answers file (not a run's decisions.jsonl)")
    results, errors, kinds = [], [], Counter()
    for lineno, line in enumerate(data.splitlines(), 1):
        try:
            text = line.decode("utf-8")
        except UnicodeDecodeError:
            errors.append(f"{file}:{lineno}: not UTF-8 text")
            continue
        if not text.strip():
            continue
        try:
            obj = json.loads(text)
        except ValueError as exc:
            errors.append(f"{file}:{lineno}: not valid JSON ({exc.msg}, column {exc.colno})")
            continue
        why = _check(obj)
        if why:
            errors.append(f"{file}:{lineno}: {why}")
            continue
        r = read_answer(obj["text"], obj["role"], finish_reason=obj.get("finish_reason"),
                        reasoning=obj.get("reasoning"), tool_call=obj.get("tool_call", False),
                        strict_protocol=strict_protocol,
                        current_speed=float(obj["current_speed"]))  # a change reads from it
        obj["target_speed"] = r.value
        obj["sim_target"] = r.target_speed if r.target_speed is not None else float(obj["current_speed"])
        obj["violation"] = r.violation
        kinds[r.violation or "compliant"] += 1
        results.append(json.dumps(obj, ensure_ascii=False))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text("".join(x + "\n" for x in results), encoding="utf-8")
        os.replace(tmp, out)
    except OSError as exc:
        fail(f"{out}: cannot write: {exc.strerror or exc}")
    mode = "strict protocol" if strict_protocol else "default reading"
    summary = ", ".join(f"{k} {n}" for k, n in kinds.most_common())
    typer.echo(f"{len(results)} answers -> {out} (parser {PARSER_VERSION}, {mode})" + (f": {summary}" if summary else ""))
    for e in errors[:_MAX_LISTED]:
        typer.echo(f"error: {e}", err=True)
    if len(errors) > _MAX_LISTED:
        typer.echo(f"error: ... and {len(errors) - _MAX_LISTED} more bad lines", err=True)
    if errors:
        typer.echo(f"{len(errors)} bad line(s) skipped; {out} holds the {len(results)} good ones", err=True)
        raise typer.Exit(exitcodes.FAILED)


_DECISION_KEYS = ("agent", "keyframe_id", "decision_index", "raw_answer")


def _is_decisions(data: bytes) -> bool:
    """Whether the file's first line is a run's decision record (decisions.jsonl)."""
    first = data.split(b"\n", 1)[0]
    try:
        obj = json.loads(first)
    except ValueError:
        return False
    return isinstance(obj, dict) and all(k in obj for k in _DECISION_KEYS)


def _run_strict(file: Path) -> bool:
    """The run's ``strict_protocol`` (its manifest beside the file), else False."""
    try:
        m = json.loads((file.parent / "manifest.json").read_text(encoding="utf-8"))
        return bool((m.get("parser") or {}).get("strict_protocol", False))
    except (OSError, ValueError, AttributeError):
        return False


def _reread_decisions(file: Path, data: bytes, out: Path | None, strict: bool) -> int:
    """Re-read the raw answers of a run's decisions.jsonl; list the disagreements (stdout,
    and ``out`` as JSON lines). Exit 0 when every answer reads as recorded, 1 otherwise."""
    from harness.prompts import PARSER_VERSION, read_answer

    strict = strict or _run_strict(file)
    n, differ, errors = 0, [], []
    for lineno, line in enumerate(data.splitlines(), 1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
        except ValueError as exc:
            errors.append(f"{file}:{lineno}: not valid JSON ({exc})")
            continue
        if not isinstance(d, dict) or d.get("raw_answer") is None or d.get("role") not in (
                "ped", "veh") or d.get("violation") == "provider_error":
            continue  # a reference agent's, or a failed call's: no answer to read
        n += 1
        r = read_answer(d["raw_answer"], d["role"], strict_protocol=strict,
                        current_speed=float(d.get("current_speed") or 0.0))
        if r.target_speed != d.get("target_speed") or r.violation != d.get("violation"):
            differ.append({"line": lineno, "agent": d.get("agent"),
                           "keyframe_id": d.get("keyframe_id"),
                           "decision_index": d.get("decision_index"),
                           "raw_answer": d["raw_answer"],
                           "recorded": {"target_speed": d.get("target_speed"),
                                        "violation": d.get("violation")},
                           "today": {"target_speed": r.target_speed, "violation": r.violation}})
    for x in differ[:_MAX_LISTED]:
        typer.echo(f"{file}:{x['line']}: {x['agent']} {x['keyframe_id']} decision "
                   f"{x['decision_index']}: recorded {x['recorded']['target_speed']} "
                   f"({x['recorded']['violation'] or 'compliant'}), today "
                   f"{x['today']['target_speed']} ({x['today']['violation'] or 'compliant'})")
    if len(differ) > _MAX_LISTED:
        typer.echo(f"... and {len(differ) - _MAX_LISTED} more")
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text("".join(json.dumps(x, ensure_ascii=False) + "\n" for x in differ),
                       encoding="utf-8")
    mode = "strict protocol" if strict else "default reading"
    typer.echo(f"{n} answers re-read (parser {PARSER_VERSION}, {mode}): {len(differ)} read "
               "differently today" + (f" (listed in {out})" if out is not None else ""))
    for e in errors[:_MAX_LISTED]:
        typer.echo(f"error: {e}", err=True)
    return exitcodes.FAILED if differ or errors else exitcodes.OK
