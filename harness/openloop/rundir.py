"""The run directory of an open-loop run: one module owns the format, both ways.

Layout (format version 2)::

    RUN_DIR/manifest.json      what the run is: data, outcome model, keyframes, parser, and
                               every condition with the identity of what determines its answers
    RUN_DIR/results.jsonl      one KeyframeResult per line
    RUN_DIR/decisions.jsonl    one DecisionRecord per line
    RUN_DIR/events.jsonl       skips, failures, budget stops
    RUN_DIR/.lock              held (flock) by the process writing the directory

Writing: a played chunk of keyframes gets a fresh chunk id; its decisions are appended first,
then its results, each file's lines written whole, flushed and fsync'd. The results line is the
commit: on reading, decisions of a chunk without results are dropped (a kill between the two
writes), and for an (agent, keyframe) played twice (a chunk replayed because a decision had
failed) the last committed chunk wins. So no kill duplicates or loses a committed record, and a
resume replays only what is missing or failed.

Identity: a directory is resumed only by a run of the same data, outcome model, keyframe order,
entropy threshold, parser and game; each condition (``model/strategy``, or a reference agent)
carries a hash of what determines its answers (litellm model, endpoint, parameters, template
hash, ...). A condition whose identity changed is refused with a message naming what changed:
results never mix configurations.
"""

from __future__ import annotations

import hashlib
import json
import operator
import os
import time
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, TypeVar

from harness.locks import DirectoryLocked, DirLock
from harness.types import DecisionRecord, KeyframeResult

FORMAT = "harness-run"
FORMAT_VERSION = 2
MANIFEST, RESULTS, DECISIONS, EVENTS, LOCK = ("manifest.json", "results.jsonl",
                                              "decisions.jsonl", "events.jsonl", ".lock")
#: Run-level manifest keys that must match for a directory to be resumed.
RESUME_KEYS: tuple[str, ...] = ("data_hash", "outcome_model_hash", "keyframe_seed",
                                "keyframes_file", "entropy_threshold", "parser", "game_hash",
                                "shard", "cadence")
#: Keys absent from the paper's configuration: compared when either side has one (a run of
#: the paper's cadence never resumes into another cadence's, nor a shard into another).
_ABSENT_BY_DEFAULT = ("shard", "cadence")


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


class RunDirError(RuntimeError):
    """A run directory that this command cannot open (another configuration, a lock, damage)."""


def identity_hash(spec: Mapping[str, Any]) -> str:
    """A short hash of a condition's identity fields."""
    blob = json.dumps(spec, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# -- JSON Lines ------------------------------------------------------------------------------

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
    """Read a JSON Lines file.

    Trailing lines that do not parse (a kill mid-write) are dropped with a warning; with
    ``strict``, a bad line followed by good lines is an error naming file and line (else it is
    skipped with a warning).
    """
    if not path.exists():
        return []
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
    if bad:
        last_good = parsed[-1][0] if parsed else 0
        early = [b for b in bad if b[0] < last_good]
        if early and strict:
            ln, msg = early[0]
            raise ValueError(f"{path}:{ln}: invalid JSON ({msg})")
        what = "unreadable" if early else "truncated trailing"
        warnings.warn(f"{path}: skipped {len(bad)} {what} line(s) from line {bad[0][0]}",
                      stacklevel=2)
    out = []
    for ln, obj in parsed:
        if not isinstance(obj, dict):
            raise ValueError(f"{path}:{ln}: expected a JSON object, got {type(obj).__name__}")
        out.append(obj)
    return out


T = TypeVar("T", KeyframeResult, DecisionRecord)


def _records(rows: list[dict[str, Any]], cls: type[T], path: Path) -> list[T]:
    names = {f.name for f in fields(cls)}
    out: list[T] = []
    for n, obj in enumerate(rows, start=1):
        try:
            out.append(cls(**{k: v for k, v in obj.items() if k in names}))
        except TypeError as e:
            raise ValueError(f"{path}: record {n}: not a {cls.__name__}: {e}") from None
    return out


# -- reading ---------------------------------------------------------------------------------

@dataclass
class RunRecords:
    """A run directory as read: manifest, committed results and their decisions, events."""

    path: Path
    manifest: dict[str, Any]
    results: list[KeyframeResult]
    decisions: list[DecisionRecord]
    events: list[dict[str, Any]]

    @property
    def synthetic(self) -> bool:
        """Whether the run's data set is synthetic."""
        return bool((self.manifest.get("data") or {}).get("synthetic", False))


def committed(results: list[KeyframeResult], decisions: list[DecisionRecord]
              ) -> tuple[list[KeyframeResult], list[DecisionRecord]]:
    """The committed view: the last result per (agent, keyframe) and the decisions of the
    chunk that wrote it (decisions of uncommitted chunks are dropped)."""
    last: dict[tuple[str, str], KeyframeResult] = {}
    for r in results:
        last[(r.agent, r.keyframe_id)] = r
    keep = {(a, k): r.chunk for (a, k), r in last.items()}
    decs = [d for d in decisions if (d.agent, d.keyframe_id) in keep
            and keep[(d.agent, d.keyframe_id)] == d.chunk]
    seen: dict[tuple[str, str, int], DecisionRecord] = {}
    for d in decs:
        seen.setdefault((d.agent, d.keyframe_id, d.decision_index), d)
    return list(last.values()), list(seen.values())


def read_run(run_dir: str | Path) -> RunRecords:
    """Read a run directory (format 1 or 2).

    Raises:
        FileNotFoundError: missing manifest or results.
        ValueError: a malformed manifest or line (file and line named).
    """
    d = Path(run_dir)
    mpath = d / MANIFEST
    if not mpath.exists():
        raise FileNotFoundError(f"{mpath}: missing run manifest (is {d} a run directory?)")
    try:
        manifest = json.loads(mpath.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{mpath}: invalid JSON ({e})") from None
    if not isinstance(manifest, dict):
        raise ValueError(f"{mpath}: expected a JSON object")
    rpath = d / RESULTS
    if not rpath.exists():
        raise FileNotFoundError(f"{rpath}: missing (expected one JSON object per line)")
    results = _records(read_jsonl(rpath, strict=True), KeyframeResult, rpath)
    dpath = d / DECISIONS
    decisions = _records(read_jsonl(dpath, strict=True), DecisionRecord, dpath)
    results, decisions = committed(results, decisions)
    return RunRecords(d, manifest, results, decisions, read_jsonl(d / EVENTS))


# -- writing ---------------------------------------------------------------------------------

def _stamped(records: list[T], chunk: str, keep: bool, *, rows: bool = True
             ) -> tuple[list[dict[str, Any]], list[T]]:
    """The lines (as dicts; none without ``rows``) of a chunk's records under its chunk id,
    and (with ``keep``) the records as they read back (``chunk`` set)."""
    if not records or not (keep or rows):
        return [], []
    cls = type(records[0])
    names = field_names(cls)
    if any(type(r) is not cls for r in records) or names[-1] != "chunk":
        out = [{**row(r), "chunk": chunk} for r in records]
        return out, [type(r)(**d) for r, d in zip(records, out, strict=True)] if keep else []
    vals = [(*values(r)[:-1], chunk) for r in records]  # chunk: the last field
    out = [dict(zip(names, v, strict=True)) for v in vals] if rows else []
    return out, [cls(*v) for v in vals] if keep else []


def _differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    keys = sorted(set(old) | set(new))
    return [f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in keys if old.get(k) != new.get(k)]


class RunDir:
    """A run directory opened for writing (and resuming), locked against other processes.

    Args:
        path: the directory (created).
        manifest: this invocation's manifest: the run-level keys (:data:`RESUME_KEYS`) and
            ``conditions``: ``{agent: {"identity": hash, "spec": {...}, ...}}``.

    Raises:
        RunDirError: the directory is locked, holds another run, or a condition's identity
            differs (the message names the differences).
    """

    def __init__(self, path: Path, manifest: dict[str, Any]) -> None:
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise RunDirError(f"{self.path}: not a directory (--run-dir must name a directory)")
        self.path.mkdir(parents=True, exist_ok=True)
        try:
            self._lockfile = DirLock(self.path, "run directory")
        except DirectoryLocked as e:
            raise RunDirError(f"{e} (or use another --run-dir)") from None
        try:
            self._open(manifest)
        except BaseException:
            self._lockfile.release()
            raise

    def _open(self, manifest: dict[str, Any]) -> None:
        mpath = self.path / MANIFEST
        manifest = {"format": FORMAT, "format_version": FORMAT_VERSION, **manifest}
        conditions = dict(manifest.get("conditions") or {})
        if mpath.exists():
            try:
                old = json.loads(mpath.read_text(encoding="utf-8"))
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                raise RunDirError(f"{mpath}: damaged manifest ({exc}); use another "
                                  "--run-dir") from None
            for key in RESUME_KEYS:
                present = key in old or (key in _ABSENT_BY_DEFAULT and key in manifest)
                if present and old.get(key) != manifest.get(key):
                    raise RunDirError(
                        f"{self.path}: cannot resume: {key} differs (directory has "
                        f"{old.get(key)!r}, this command {manifest.get(key)!r}); use another "
                        "--run-dir")
            old_conds = old.get("conditions") or {}
            if isinstance(old_conds, list):  # format 1: no identities
                old_conds = {}
            for agent, cond in conditions.items():
                prev = old_conds.get(agent)
                if prev is not None and prev.get("identity") != cond.get("identity"):
                    diff = "; ".join(_differences(prev.get("spec") or {}, cond.get("spec") or {}))
                    raise RunDirError(
                        f"{self.path}: condition {agent!r} is not the one this directory "
                        f"holds ({diff or 'identity differs'}); its results would mix two "
                        "configurations: use another --run-dir (the default run directory "
                        "follows the configuration)")
            merged = {**old_conds, **conditions}
            history = old.get("invocations", [])
            manifest = {**old, **manifest, "conditions": merged, "invocations": history}
        manifest.setdefault("invocations", [])
        manifest["invocations"].append({"time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                        "command": manifest.get("command")})
        tmp = mpath.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True, default=str))
        os.replace(tmp, mpath)
        self.manifest = manifest
        rpath = self.path / RESULTS
        results = _records(read_jsonl(rpath), KeyframeResult, rpath)
        last: dict[tuple[str, str], KeyframeResult] = {}
        for r in results:
            last[(r.agent, r.keyframe_id)] = r
        #: agent -> keyframe ids committed without failed decisions (not replayed on resume)
        self.done: dict[str, set[str]] = {}
        for (agent, kf), r in last.items():
            if not r.failed_decisions:
                self.done.setdefault(agent, set()).add(kf)
        dpath = self.path / DECISIONS
        #: what this invocation committed, as :func:`read_run` reads it back; kept only when
        #: the directory held no records before (then it is the whole run: no re-reading)
        self._memory: tuple[list[KeyframeResult], list[DecisionRecord]] | None = None
        if not results and (not dpath.exists() or dpath.stat().st_size == 0):
            self._memory = ([], [])
        self._results = JsonlWriter(rpath)
        self._decisions = JsonlWriter(dpath)
        self._events = JsonlWriter(self.path / EVENTS)

    def write(self, results: list[KeyframeResult], decisions: list[DecisionRecord], *,
              prefixes: tuple[list[str], list[str]] | None = None) -> str:
        """Commit a played chunk: its decisions, then its results (the commit marker), under
        a chunk id of its own; returns the id.

        Args:
            results, decisions: the chunk's records.
            prefixes: the records' lines up to the chunk id (:func:`line_prefixes` of
                ``results`` and of ``decisions``, under :data:`LINE_FORMAT`): written as they
                are (no encoding: the same bytes).
        """
        # unique per invocation, agent and chunk, and the same when a run is repeated exactly
        first = results[0] if results else None
        chunk = identity_hash({"invocation": len(self.manifest.get("invocations", [])),
                               "agent": first.agent if first else None,
                               "keyframe": first.keyframe_id if first else None})[:12]
        keep = self._memory is not None
        if prefixes is not None and (len(prefixes[0]), len(prefixes[1])) == (
                len(results), len(decisions)):
            end = _encode(chunk) + "}\n"
            self._decisions.write_text("".join([x + end for x in prefixes[1]]))
            self._results.write_text("".join([x + end for x in prefixes[0]]))
            dmem = _stamped(decisions, chunk, keep, rows=False)[1]
            rmem = _stamped(results, chunk, keep, rows=False)[1]
        else:
            drows, dmem = _stamped(decisions, chunk, keep)
            rrows, rmem = _stamped(results, chunk, keep)
            self._decisions.write_many(drows)
            self._results.write_many(rrows)
        if self._memory is not None:
            self._memory[1].extend(dmem)
            self._memory[0].extend(rmem)
        for r in results:
            if r.failed_decisions:
                self.done.get(r.agent, set()).discard(r.keyframe_id)
            else:
                self.done.setdefault(r.agent, set()).add(r.keyframe_id)
        return chunk

    def records(self) -> RunRecords:
        """The directory as :func:`read_run` reads it (also once closed): from memory when
        this invocation wrote every record in it, else read back."""
        if self._memory is None:
            return read_run(self.path)
        results, decisions = committed(*self._memory)
        manifest = json.loads((self.path / MANIFEST).read_text(encoding="utf-8"))
        return RunRecords(self.path, manifest, results, decisions,
                          read_jsonl(self.path / EVENTS))

    def event(self, kind: str, **fields_: Any) -> None:
        """Log a run event (skip, failure, budget stop)."""
        self._events.write_many([{"time": time.time(), "event": kind, **fields_}])

    def close(self) -> None:
        """Close all files and release the lock."""
        for w in (self._results, self._decisions, self._events):
            w.close()
        self._lockfile.release()


# -- merging ---------------------------------------------------------------------------------

def merge_run_dirs(dirs: list[str | Path], out: str | Path, *, command: str | None = None
                   ) -> tuple[Path, list[str]]:
    """Combine run directories (the shards of one run, or runs of other conditions of the same
    data) into a new run directory ``out``: the committed results and decisions of all, one
    manifest. Returns ``(out, notes)``; the notes name shards that are missing.

    Raises:
        RunDirError: ``out`` is not empty, the runs differ in what :data:`RESUME_KEYS` guards
            (other data, outcome model, keyframes, parser, game), or a condition appears with
            two identities.
        FileNotFoundError, ValueError: a directory is not a readable run directory.
    """
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise RunDirError(f"{out}: not empty; --out must name a new directory")
    runs = [read_run(d) for d in dirs]
    if not runs:
        raise RunDirError("no run directory given")
    first = runs[0]
    conditions: dict[str, Any] = {}
    for r in runs:
        for key in RESUME_KEYS:
            if key != "shard" and r.manifest.get(key) != first.manifest.get(key):
                raise RunDirError(f"{r.path}: {key} differs from {first.path} "
                                  f"({r.manifest.get(key)!r} vs {first.manifest.get(key)!r}); "
                                  "only runs of the same data and keyframes combine")
        for agent, cond in (r.manifest.get("conditions") or {}).items():
            prev = conditions.setdefault(agent, cond)
            if isinstance(prev, dict) and prev.get("identity") != cond.get("identity"):
                raise RunDirError(f"{r.path}: condition {agent!r} has another identity than in "
                                  "an earlier directory (another configuration)")
    notes: list[str] = []
    shards = [r.manifest.get("shard") for r in runs if r.manifest.get("shard")]
    if shards:
        n = {int(s.split("/")[1]) for s in shards}
        have = {int(s.split("/")[0]) for s in shards}
        for total in sorted(n):
            missing = sorted(set(range(1, total + 1)) - have)
            if missing:
                notes.append(f"shards {', '.join(f'{k}/{total}' for k in missing)} missing: "
                             "their keyframes are not in the merged run")
    results: dict[tuple[str, str], KeyframeResult] = {}
    decisions: dict[tuple[str, str, int], DecisionRecord] = {}
    for r in runs:
        for x in r.results:
            results.setdefault((x.agent, x.keyframe_id), x)
        for d in r.decisions:
            decisions.setdefault((d.agent, d.keyframe_id, d.decision_index), d)
    manifest = {k: v for k, v in first.manifest.items() if k not in ("shard", "invocations")}
    manifest["conditions"] = conditions
    manifest["skipped"] = {k: v for r in runs for k, v in (r.manifest.get("skipped") or {}).items()
                           if k not in conditions}
    manifest["merged_from"] = [{"path": str(r.path), "shard": r.manifest.get("shard")}
                               for r in runs]
    manifest["command"] = command or "merge_run_dirs(" + ", ".join(map(str, dirs)) + ")"
    rd = RunDir(out, manifest)
    try:
        rs = sorted(results.values(), key=lambda x: (x.agent, x.keyframe_id))
        ds = sorted(decisions.values(), key=lambda d: (d.agent, d.keyframe_id, d.decision_index))
        rd._decisions.write_many(row(d) for d in ds)  # their chunk ids are kept
        rd._results.write_many(row(x) for x in rs)
        for r in runs:
            rd._events.write_many({**e, "from": str(r.path)} for e in r.events)
    finally:
        rd.close()
    return out, notes
