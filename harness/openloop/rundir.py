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

import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from harness.locks import LOCK_NAME, DirectoryLocked, DirLock
from harness.openloop.identity import identity_hash
from harness.openloop.jsonl import (  # noqa: F401 - the line format's names, used here too
    LINE_FORMAT,
    JsonlWriter,
    _encode,
    _lines,
    drop_lines,
    field_names,
    line_prefixes,
    read_jsonl,
    read_numbered,
    records,
    row,
    values,
)
from harness.openloop.manifest import (
    MANIFEST,
    ManifestError,
    RunManifest,
    parse_manifest,
    read_manifest,
    write_manifest,
)
from harness.types import DecisionRecord, KeyframeResult

RESULTS, DECISIONS, EVENTS, LOCK = ("results.jsonl", "decisions.jsonl", "events.jsonl",
                                    LOCK_NAME)


class RunDirError(RuntimeError):
    """A run directory that this command cannot open (another configuration, a lock, damage)."""


T = TypeVar("T", KeyframeResult, DecisionRecord)


# -- reading ---------------------------------------------------------------------------------

@dataclass
class RunRecords:
    """A run directory as read: manifest, committed results and their decisions, events."""

    path: Path
    manifest: RunManifest
    results: list[KeyframeResult]
    decisions: list[DecisionRecord]
    events: list[dict[str, Any]]

    @property
    def synthetic(self) -> bool:
        """Whether the run's data set is synthetic."""
        return self.manifest.synthetic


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
    manifest = read_manifest(d)
    rpath = d / RESULTS
    if not rpath.exists():
        raise FileNotFoundError(f"{rpath}: missing (expected one JSON object per line)")
    try:
        results = records(read_numbered(rpath, strict=True)[0], KeyframeResult, rpath)
        dpath = d / DECISIONS
        decisions = records(read_numbered(dpath, strict=True)[0], DecisionRecord, dpath)
    except ValueError as exc:
        raise ValueError(f"{exc}: `harness run` with the run's options repairs the directory "
                         "(the damaged line's chunk is dropped, the original kept as "
                         "*.damaged, and its keyframes are played again)") from None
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


class RunDir:
    """A run directory opened for writing (and resuming), locked against other processes.

    Args:
        path: the directory (created).
        manifest: this invocation's :class:`~harness.openloop.manifest.RunManifest` (or its
            JSON object): the run-level identity (``RESUME_KEYS``) and every condition with
            its identity.

    Raises:
        RunDirError: the directory is locked, holds another run, or a condition's identity
            differs (the message names the differences).
    """

    def __init__(self, path: Path, manifest: RunManifest | dict[str, Any]) -> None:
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

    def _open(self, manifest: RunManifest | dict[str, Any]) -> None:
        self._repairs: list[str] = []
        if not isinstance(manifest, RunManifest):
            manifest = parse_manifest(manifest, f"{self.path}: the manifest given")
        if (self.path / MANIFEST).exists():
            try:
                old = read_manifest(self.path)
            except ManifestError as exc:
                raise RunDirError(f"{exc}; damaged manifest: use another --run-dir") from None
            why = old.resume_conflict(manifest)
            if why:
                raise RunDirError(f"{self.path}: cannot resume: {why}: use another --run-dir "
                                  "(the default run directory follows the configuration)")
            manifest = old.resumed_by(manifest)
        manifest = manifest.with_invocation()
        write_manifest(self.path, manifest)
        self.manifest = manifest
        rpath = self.path / RESULTS
        results = self._read_repaired(rpath, self.path / DECISIONS)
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
        for msg in self._repairs:
            self.event("repaired", message=msg)

    def _read_repaired(self, rpath: Path, dpath: Path) -> list[KeyframeResult]:
        """The committed results, after repairing unreadable lines in the middle of either
        file: a damaged results line is dropped (its keyframe replays); a damaged decisions
        line drops the chunks around it from both files (their keyframes replay; their answers
        are in the cassette). Each repair is an event and a warning naming file and line; the
        originals are kept as ``*.damaged``.

        Raises:
            RunDirError: a line that parses but whose fields are wrong (file:line named).
        """
        from harness.openloop.jsonl import invalid_lines, uncovered_results

        rrows, rbad = read_numbered(rpath)
        drows, dbad = read_numbered(dpath)
        # lines that parse but hold a wrong value are damage too, and so are committed
        # results whose decisions are gone (issue 31): repaired, never resumed over
        dbad = sorted({*dbad, *invalid_lines(drows, DecisionRecord)})
        rbad = sorted({*rbad, *invalid_lines(rrows, KeyframeResult)})
        cad = self.manifest.cadence or {}
        n_decisions = -(-int(cad.get("horizon", 40)) // int(cad.get("decision_interval", 10)))
        lost = uncovered_results(rrows, drows, n_decisions)
        if lost and not dbad:
            self._repair(dpath, [], lost)
            self._repair(rpath, rbad, lost)
            rrows, _ = read_numbered(rpath)
        elif dbad:  # a chunk's decisions are one block: the damaged line is a neighbour's
            import bisect

            numbered = [ln for ln, _ in drows]
            chunks = set()
            for b in dbad:
                i = bisect.bisect(numbered, b)
                for j in (i - 1, i):
                    if 0 <= j < len(drows) and isinstance(c := drows[j][1].get("chunk"), str):
                        chunks.add(c)
            chunks |= lost
            for b in dbad:  # a line that parses names its own chunk
                row = next((o for ln, o in drows if ln == b), None)
                if row is not None and isinstance(c := row.get("chunk"), str):
                    chunks.add(c)
            self._repair(dpath, dbad, chunks)
            self._repair(rpath, rbad, chunks)
            rrows, _ = read_numbered(rpath)
        elif rbad:
            self._repair(rpath, rbad, set())
            rrows, _ = read_numbered(rpath)
        try:
            return records(rrows, KeyframeResult, rpath)
        except ValueError as exc:
            raise RunDirError(f"{exc}: fix or remove that line (or use another --run-dir)"
                              ) from None

    def _repair(self, path: Path, bad: list[int], chunks: set[str]) -> None:
        if not bad and not chunks:
            return
        backup = drop_lines(path, bad, chunks)
        what = (f"dropped unreadable line(s) {', '.join(map(str, bad))}" if bad else "")
        if chunks:
            what += (", and " if what else "dropped ") + f"the lines of chunk(s) " \
                    f"{', '.join(sorted(chunks))} around them"
        msg = f"{path}: {what}; their keyframes are played again (original: {backup})"
        warnings.warn(msg, stacklevel=3)
        self._repairs.append(msg)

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
        chunk = identity_hash({"invocation": len(self.manifest.invocations),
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
        return RunRecords(self.path, read_manifest(self.path), results, decisions,
                          read_jsonl(self.path / EVENTS))

    def append_rows(self, decisions: list[dict[str, Any]], results: list[dict[str, Any]]
                    ) -> None:
        """Append records as they are, chunk ids included (a merge of committed records)."""
        self._memory = None
        self._decisions.write_many(decisions)
        self._results.write_many(results)

    def append_events(self, events: list[dict[str, Any]]) -> None:
        """Append events as they are (a merge)."""
        self._events.write_many(events)

    def event(self, kind: str, **fields_: Any) -> None:
        """Log a run event (skip, failure, budget stop)."""
        self._events.write_many([{"time": time.time(), "event": kind, **fields_}])

    def close(self) -> None:
        """Close all files and release the lock."""
        for w in (self._results, self._decisions, self._events):
            w.close()
        self._lockfile.release()
