"""JSON Lines, the run directory's line format: encoding records, appending whole lines,
reading them back with line numbers, checking every field, and repairing a damaged file.

Lines are ``json.dumps(record, separators=(",", ":"), allow_nan=True)``; a batch of lines
is appended, flushed and fsync'd at once (:class:`JsonlWriter`). Reading names every problem
by file and line.
"""

from __future__ import annotations

import json
import math
import operator
import os
import warnings
from collections.abc import Iterable
from dataclasses import fields
from pathlib import Path
from typing import Any, TypeVar

from harness.types import DecisionRecord, KeyframeResult

_FIELDS: dict[type, tuple[str, ...]] = {}
_GETTERS: dict[type, operator.attrgetter] = {}
#: ``json.dumps(obj, separators=(",", ":"), allow_nan=True)`` without building an encoder
#: per call (the same output: json.dumps builds exactly this encoder for these arguments)
_encode = json.JSONEncoder(separators=(",", ":"), allow_nan=True).encode
#: The version of the lines' text (encoder settings, field order): line prefixes kept
#: elsewhere (:func:`line_prefixes`, the reference-results cache) are reused only under it.
LINE_FORMAT = 1


def row(record: KeyframeResult | DecisionRecord) -> dict[str, Any]:
    """A record's fields as a dict (shallow: every field is a plain value; much cheaper
    than :func:`dataclasses.asdict`, which deep-copies)."""
    names = _FIELDS.get(type(record))
    if names is None:
        names = _FIELDS[type(record)] = tuple(f.name for f in fields(record))
    return {n: getattr(record, n) for n in names}


def values(record: KeyframeResult | DecisionRecord) -> tuple[Any, ...]:
    """A record's field values in field order (``cls(*values(r)) == r``)."""
    get = _GETTERS.get(type(record))
    if get is None:
        names = _FIELDS.get(type(record)) or tuple(f.name for f in fields(record))
        _FIELDS[type(record)] = names
        get = _GETTERS[type(record)] = operator.attrgetter(*names)
    return get(record)


def field_names(cls: type) -> tuple[str, ...]:
    """A record class's field names, in order."""
    names = _FIELDS.get(cls)
    if names is None:
        names = _FIELDS[cls] = tuple(f.name for f in fields(cls))
    return names


class JsonlWriter:
    """Append-only JSON Lines file; each batch of records is flushed and fsync'd."""

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        _repair_tail(path)
        self._f = open(path, "a", encoding="utf-8")  # noqa: SIM115

    def write_many(self, records: Iterable[dict[str, Any]]) -> None:
        """Append records as whole lines, then flush and fsync once."""
        self.write_text(_lines(list(records)))

    def write_text(self, text: str) -> None:
        """Append whole lines already encoded, then flush and fsync once."""
        if text:
            self._f.write(text)
            self._f.flush()
            os.fsync(self._f.fileno())

    def close(self) -> None:
        """Close the file."""
        self._f.close()


def _lines(records: list[dict[str, Any]]) -> str:
    """``"".join(json.dumps(r, separators=(",", ":"), allow_nan=True) + "\\n" ...)``, in one
    call of the encoder: the list is encoded whole and split at the records' boundaries,
    ``},{"<first key>":``, which no encoded string holds (its quotes are escaped); the split
    is used only when it finds exactly one boundary per record (else record by record)."""
    if not records:
        return ""
    first = next(iter(records[0]), None)
    if first is not None:
        sep = "},{" + _encode(first) + ":"
        text = _encode(records)
        if text.count(sep) == len(records) - 1:
            return text[1:-1].replace(sep, "}\n{" + _encode(first) + ":") + "\n"
    return "".join([_encode(r) + "\n" for r in records])


def line_prefixes(records: list[KeyframeResult] | list[DecisionRecord]) -> list[str] | None:
    """Each record's line in a run directory up to its chunk id (``{...,"chunk":``), to
    commit it again under another chunk without encoding it (:meth:`RunDir.write`); ``None``
    if a line does not end in the chunk field."""
    tail = '"chunk":null}'
    lines = _lines([{**row(r), "chunk": None} for r in records]).split("\n")[:-1]
    if len(lines) != len(records) or not all(x.endswith(tail) for x in lines):
        return None
    return [x[:-len("null}")] for x in lines]


def _repair_tail(path: Path) -> None:
    """Cut a partial last line (a kill mid-write) so appends start on a fresh line."""
    if not path.exists() or path.stat().st_size == 0:
        return
    with open(path, "rb+") as f:
        f.seek(-1, os.SEEK_END)
        if f.read(1) == b"\n":
            return
        data = path.read_bytes()
        cut = data.rfind(b"\n") + 1
        f.seek(cut)
        f.truncate()
    warnings.warn(f"{path}: dropped a truncated last line", stacklevel=2)


def read_jsonl(path: Path, *, strict: bool = False) -> list[dict[str, Any]]:
    """Read a JSON Lines file (its objects; :func:`read_numbered` keeps the line numbers).

    Trailing lines that do not parse (a kill mid-write) are dropped with a warning; with
    ``strict``, a bad line followed by good lines is an error naming file and line (else it is
    skipped with a warning).
    """
    return [obj for _, obj in read_numbered(path, strict=strict)[0]]


def read_numbered(path: Path, *, strict: bool = False
                  ) -> tuple[list[tuple[int, dict[str, Any]]], list[int]]:
    """``([(line number, object)], [line numbers of unreadable lines before the last good
    one])`` of a JSON Lines file (see :func:`read_jsonl`)."""
    if not path.exists():
        return [], []
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    parsed: list[tuple[int, Any]] = []
    bad: list[tuple[int, str]] = []
    for i, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            parsed.append((i, json.loads(line)))
        except json.JSONDecodeError as e:
            bad.append((i, str(e)))
    early: list[tuple[int, str]] = []
    if bad:
        last_good = parsed[-1][0] if parsed else 0
        early = [b for b in bad if b[0] < last_good]
        if early and strict:
            ln, msg = early[0]
            raise ValueError(f"{path}:{ln}: invalid JSON ({msg})")
        what = "unreadable" if early else "truncated trailing"
        warnings.warn(f"{path}: skipped {len(bad)} {what} line(s) from line {bad[0][0]}",
                      stacklevel=3)
    for ln, obj in parsed:
        if not isinstance(obj, dict):
            raise ValueError(f"{path}:{ln}: expected a JSON object, got {type(obj).__name__}")
    return parsed, [ln for ln, _ in early]


T = TypeVar("T", KeyframeResult, DecisionRecord)



def _finite(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _probability(v: Any) -> bool:  # a mean of probabilities, up to float rounding
    return _finite(v) and -1e-9 <= v <= 1 + 1e-9


#: Fields checked when records are read: name -> (what it must be, the check).
_CHECKS: dict[type, dict[str, tuple[str, Any]]] = {
    KeyframeResult: {
        "collision_probability": ("a number in [0, 1]", lambda v: _probability(v)),
        "first_passage_probability": ("a number in [0, 1]", lambda v: _probability(v)),
        "frame": ("a whole number >= 0", lambda v: type(v) is int and v >= 0),
        "failed_decisions": ("a whole number >= 0", lambda v: type(v) is int and v >= 0),
        "agent": ("a name", lambda v: isinstance(v, str) and v != ""),
        "keyframe_id": ("an id", lambda v: isinstance(v, str) and v != ""),
    },
    DecisionRecord: {
        "decision_index": ("a whole number >= 0", lambda v: type(v) is int and v >= 0),
        "current_speed": ("a finite number", _finite),
        "target_speed": ("a finite number or null", lambda v: v is None or _finite(v)),
        "agent": ("a name", lambda v: isinstance(v, str) and v != ""),
        "keyframe_id": ("an id", lambda v: isinstance(v, str) and v != ""),
    },
}


def records(rows: list[tuple[int, dict[str, Any]]], cls: type[T], path: Path) -> list[T]:
    """``cls`` records from numbered rows, each field checked.

    Raises:
        ValueError: ``FILE:LINE: field NAME: expected ..., got ...`` (or not a record).
    """
    names = set(field_names(cls))
    checks = _CHECKS.get(cls, {})
    out: list[T] = []
    for ln, obj in rows:
        for name, (what, ok) in checks.items():
            if name in obj and not ok(obj[name]):
                raise ValueError(f"{path}:{ln}: field {name}: expected {what}, got "
                                 f"{obj[name]!r}")
        try:
            out.append(cls(**{k: v for k, v in obj.items() if k in names}))
        except TypeError as e:
            raise ValueError(f"{path}:{ln}: not a {cls.__name__}: {e}") from None
    return out


def invalid_lines(rows: list[tuple[int, dict[str, Any]]], cls: type) -> list[int]:
    """The line numbers of ``rows`` that parse but are not a valid ``cls`` record (a field of
    the wrong type or out of range: :func:`records` would refuse them): damage to repair like
    an unreadable line, never to resume over."""
    bad = []
    for ln, obj in rows:
        try:
            records([(ln, obj)], cls, Path("-"))
        except ValueError:
            bad.append(ln)
    return bad


def uncovered_results(rrows: list[tuple[int, dict[str, Any]]],
                      drows: list[tuple[int, dict[str, Any]]], n_decisions: int) -> set[str]:
    """The chunks holding a committed LLM result (``model/strategy``) whose decisions are not
    all there: none at all (the first decision is always asked), or fewer than the cadence's
    ``n_decisions`` for a keyframe whose game did not end inside its window (``outcome``
    null: every decision point was reached). Decisions lost under committed results (a
    truncated or damaged decisions.jsonl) show here; the chunk is replayed, never resumed
    over."""
    have: dict[tuple[Any, Any, Any], int] = {}
    for _, d in drows:
        k = (d.get("agent"), d.get("keyframe_id"), d.get("chunk"))
        have[k] = have.get(k, 0) + 1
    out: set[str] = set()
    for _, r in rrows:
        agent, chunk = r.get("agent"), r.get("chunk")
        if not (isinstance(agent, str) and "/" in agent and isinstance(chunk, str)):
            continue
        n = have.get((agent, r.get("keyframe_id"), chunk), 0)
        if n == 0 or (r.get("outcome") is None and n < n_decisions):
            out.add(chunk)
    return out


def drop_lines(path: Path, lines: list[int], chunks: set[str] | None = None) -> Path:
    """Rewrite ``path`` without the given line numbers (and, with ``chunks``, without the
    lines of those chunk ids), atomically; the original is kept as ``PATH.damaged``."""
    keep = []
    skip = set(lines)
    for i, line in enumerate(path.read_text(encoding="utf-8", errors="replace")
                             .splitlines(keepends=True), start=1):
        if i in skip:
            continue
        if chunks and any(f'"chunk":{_encode(c)}' in line for c in chunks):
            continue
        keep.append(line if line.endswith("\n") else line + "\n")
    backup = path.with_name(path.name + ".damaged")
    os.replace(path, backup)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("".join(keep), encoding="utf-8")
    os.replace(tmp, path)
    return backup
