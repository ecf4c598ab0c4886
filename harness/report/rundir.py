"""Read an open-loop run directory into results, decisions and run info.

Layout (written by the open loop)::

    RUN_DIR/manifest.json     {"run_id": ..., "data": {"name": ..., "synthetic": ..., "hash": ...}, ...}
    RUN_DIR/results.jsonl     one JSON object per KeyframeResult (field names = dataclass fields)
    RUN_DIR/decisions.jsonl   one JSON object per DecisionRecord

A run killed mid-write leaves a truncated last line: lines that fail to parse at the end of a
file are skipped with a warning. A bad line followed by good lines is an error naming the file
and line.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import fields
from pathlib import Path
from typing import Any, TypeVar

from harness.report.leaderboard import RunInfo
from harness.types import DecisionRecord, KeyframeResult

T = TypeVar("T", KeyframeResult, DecisionRecord)


def _read_jsonl(path: Path, cls: type[T]) -> list[T]:
    if not path.exists():
        raise FileNotFoundError(f"{path}: missing (expected one JSON object per line)")
    names = {f.name for f in fields(cls)}
    lines = path.read_text(encoding="utf-8").splitlines()
    # trailing lines that do not parse (a kill mid-write) are dropped with a warning
    parsed: list[tuple[int, Any]] = []
    bad: list[tuple[int, str]] = []
    for i, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            parsed.append((i, json.loads(line)))
        except json.JSONDecodeError as e:
            bad.append((i, str(e)))
    if bad:
        last_good = parsed[-1][0] if parsed else 0
        early = [b for b in bad if b[0] < last_good]
        if early:
            ln, msg = early[0]
            raise ValueError(f"{path}:{ln}: invalid JSON ({msg})")
        warnings.warn(
            f"{path}: skipped {len(bad)} truncated trailing line(s) from line {bad[0][0]}",
            stacklevel=3,
        )
    out: list[T] = []
    for ln, obj in parsed:
        if not isinstance(obj, dict):
            raise ValueError(f"{path}:{ln}: expected a JSON object, got {type(obj).__name__}")
        kwargs = {k: v for k, v in obj.items() if k in names}
        try:
            out.append(cls(**kwargs))
        except TypeError as e:
            raise ValueError(f"{path}:{ln}: not a {cls.__name__}: {e}") from None
    return out


def load_run(run_dir: str | Path) -> tuple[list[KeyframeResult], list[DecisionRecord], RunInfo]:
    """Read one run directory.

    Args:
        run_dir: directory with manifest.json, results.jsonl and (optionally) decisions.jsonl.

    Returns:
        ``(results, decisions, run_info)``; unknown JSON keys are ignored.

    Raises:
        FileNotFoundError: missing manifest or results.
        ValueError: a malformed line (file and line named).
    """
    d = Path(run_dir)
    mpath = d / "manifest.json"
    if not mpath.exists():
        raise FileNotFoundError(f"{mpath}: missing run manifest")
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ValueError(f"{mpath}: invalid JSON ({e})") from None
    data = manifest.get("data") or {}
    results = _read_jsonl(d / "results.jsonl", KeyframeResult)
    dpath = d / "decisions.jsonl"
    decisions = _read_jsonl(dpath, DecisionRecord) if dpath.exists() else []
    info: RunInfo = {
        "data_name": str(data.get("name", "unknown")),
        "synthetic": bool(data.get("synthetic", False)),
        "data_hash": str(data.get("hash", "")),
        "run_id": str(manifest.get("run_id", d.name)),
        "n_keyframes": len({r.keyframe_id for r in results}),
    }
    return results, decisions, info


def merge_runs(
    runs: Iterable[tuple[Sequence[KeyframeResult], Sequence[DecisionRecord], RunInfo]],
) -> tuple[list[KeyframeResult], list[DecisionRecord], RunInfo]:
    """Concatenate runs; the first occurrence of (agent, keyframe_id) and of
    (agent, keyframe_id, decision_index) wins. Run info: names / hashes / run ids joined,
    ``synthetic`` if any run is synthetic.
    """
    results: dict[tuple[str, str], KeyframeResult] = {}
    decisions: dict[tuple[str, str, int], DecisionRecord] = {}
    infos: list[RunInfo] = []
    for res, decs, info in runs:
        for r in res:
            results.setdefault((r.agent, r.keyframe_id), r)
        for x in decs:
            decisions.setdefault((x.agent, x.keyframe_id, x.decision_index), x)
        infos.append(info)

    def join(key: str) -> str:
        seen: list[str] = []
        for i in infos:
            v = str(i.get(key, ""))
            if v and v not in seen:
                seen.append(v)
        return ", ".join(seen)

    rs = list(results.values())
    merged: RunInfo = {
        "data_name": join("data_name") or "unknown",
        "synthetic": any(bool(i.get("synthetic")) for i in infos),
        "data_hash": join("data_hash"),
        "run_id": join("run_id"),
        "n_keyframes": len({r.keyframe_id for r in rs}),
    }
    return rs, list(decisions.values()), merged


def load_runs(
    run_dirs: Sequence[str | Path],
) -> tuple[list[KeyframeResult], list[DecisionRecord], RunInfo]:
    """:func:`load_run` each directory and :func:`merge_runs` them."""
    if not run_dirs:
        raise ValueError("no run directory given")
    return merge_runs(load_run(d) for d in run_dirs)
