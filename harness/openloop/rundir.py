"""The run directory: a manifest and append-only JSON Lines logs.

Layout (read back by :func:`harness.report.rundir.load_run`)::

    RUN_DIR/manifest.json      command, config, data / model / template hashes, seed, ...
    RUN_DIR/results.jsonl      one KeyframeResult per line
    RUN_DIR/decisions.jsonl    one DecisionRecord per line
    RUN_DIR/events.jsonl       skips, failures, budget stops

Every line is written whole, flushed and fsync'd; a line truncated by a kill is ignored on
reading, so a killed run loses at most the chunks in flight (their paid calls are in the
cassette and the cache and are not repeated on resume).
"""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Iterable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from harness.types import DecisionRecord, KeyframeResult

#: Manifest keys that must match for a run directory to be resumed.
RESUME_KEYS: tuple[str, ...] = ("data_hash", "outcome_model_hash", "keyframe_seed")


class RunDirError(RuntimeError):
    """A run directory that cannot be resumed by this command."""


class JsonlWriter:
    """Append-only JSON Lines file; each record is flushed and fsync'd."""

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        _repair_tail(path)
        self._f = open(path, "a", encoding="utf-8")  # noqa: SIM115

    def write_many(self, records: Iterable[dict[str, Any]]) -> None:
        """Append records as whole lines, then flush and fsync once."""
        text = "".join(json.dumps(r, separators=(",", ":"), allow_nan=True) + "\n"
                       for r in records)
        if text:
            self._f.write(text)
            self._f.flush()
            os.fsync(self._f.fileno())

    def close(self) -> None:
        """Close the file."""
        self._f.close()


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


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """Read a JSON Lines file, skipping (with a warning) lines that do not parse."""
    if not path.exists():
        return []
    out = []
    with open(path, encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                warnings.warn(f"{path}:{n}: skipped an unreadable line", stacklevel=2)
    return out


class RunDir:
    """A run directory opened for writing (and resuming)."""

    def __init__(self, path: Path, manifest: dict[str, Any]) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        mpath = self.path / "manifest.json"
        if mpath.exists():
            old = json.loads(mpath.read_text())
            for key in RESUME_KEYS:
                if old.get(key) != manifest.get(key):
                    raise RunDirError(
                        f"{self.path}: cannot resume: {key} differs "
                        f"(directory has {old.get(key)!r}, this command {manifest.get(key)!r}); "
                        "use another --run-dir"
                    )
            # keep the history of invocations; the newest config wins for the rest
            history = old.get("invocations", [])
            manifest = {**old, **manifest}
            manifest["invocations"] = history
        manifest.setdefault("invocations", [])
        manifest["invocations"].append({"time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                        "command": manifest.get("command")})
        tmp = mpath.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(manifest, indent=2, sort_keys=True))
        os.replace(tmp, mpath)
        self.manifest = manifest
        self.done: dict[str, set[str]] = {}
        for r in read_jsonl(self.path / "results.jsonl"):
            self.done.setdefault(r["agent"], set()).add(r["keyframe_id"])
        self._results = JsonlWriter(self.path / "results.jsonl")
        self._decisions = JsonlWriter(self.path / "decisions.jsonl")
        self._events = JsonlWriter(self.path / "events.jsonl")

    def write(self, results: list[KeyframeResult], decisions: list[DecisionRecord]) -> None:
        """Append a finished chunk: decisions first, then its results (the resume marker)."""
        self._decisions.write_many(asdict(d) for d in decisions)
        self._results.write_many(asdict(r) for r in results)
        for r in results:
            self.done.setdefault(r.agent, set()).add(r.keyframe_id)

    def event(self, kind: str, **fields: Any) -> None:
        """Log a run event (skip, failure, budget stop)."""
        self._events.write_many([{"time": time.time(), "event": kind, **fields}])

    def close(self) -> None:
        """Close all files."""
        for w in (self._results, self._decisions, self._events):
            w.close()
