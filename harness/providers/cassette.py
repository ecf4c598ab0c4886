"""Cassettes: recorded exchanges with a model, JSON Lines, one file per model.

Layout: ``<dir>/<model-name>.jsonl``. Each line is one exchange (see :data:`CASSETTE_FIELDS`).
Lines are appended, flushed and fsync'd one at a time, so a crash loses nothing already
answered; a truncated last line (process killed mid-write) is ignored with a warning on load.
The file is read once into an in-memory index (request key -> record); replay is a dict lookup.
"""

from __future__ import annotations

import json
import logging
import os
import threading
from collections import Counter
from pathlib import Path
from typing import Any, Literal

log = logging.getLogger(__name__)

RecordMode = Literal["none", "once", "new_episodes", "new", "all"]
RECORD_MODES: tuple[str, ...] = ("none", "once", "new_episodes", "new", "all")
#: Environment variable overriding the cassette directory.
CASSETTE_ENV = "HARNESS_CASSETTE_DIR"
DEFAULT_CASSETTE_DIR = Path(__file__).resolve().parents[2] / "cassettes"
#: Format version written into every line.
CASSETTE_VERSION = 1
#: The fields of one cassette line.
CASSETTE_FIELDS: tuple[str, ...] = (
    "v", "key", "model", "litellm_model", "api_base", "template_id", "template_version",
    "template_hash", "messages", "params", "response", "reasoning", "usage", "cost_usd",
    "latency_s", "timestamp", "meta",
)


def normalize_mode(mode: str) -> str:
    """``new`` -> ``new_episodes``; raises ValueError on an unknown mode."""
    if mode not in RECORD_MODES:
        raise ValueError(f"unknown record mode {mode!r}; one of {', '.join(RECORD_MODES)}")
    return "new_episodes" if mode == "new" else mode


def default_cassette_dir() -> Path:
    """``$HARNESS_CASSETTE_DIR``, else the repository's ``cassettes/``."""
    env = os.environ.get(CASSETTE_ENV)
    return Path(env) if env else DEFAULT_CASSETTE_DIR


def cassette_path(directory: str | os.PathLike[str], model_name: str) -> Path:
    """``<directory>/<model_name>.jsonl``."""
    return Path(directory) / f"{model_name}.jsonl"


def read_cassette(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """All valid records of a cassette file, in order; bad lines are skipped with a warning."""
    p = Path(path)
    if not p.exists():
        return []
    data = p.read_bytes()
    lines = data.split(b"\n")
    records: list[dict[str, Any]] = []
    last = len(lines) - 1
    for i, raw in enumerate(lines):
        if not raw.strip():
            continue
        try:
            rec = json.loads(raw)
            if not isinstance(rec, dict) or "key" not in rec:
                raise ValueError("not a cassette record")
        except ValueError:
            if i == last:  # no trailing newline: killed mid-write
                log.warning("%s:%d: ignoring truncated last line (interrupted write)", p, i + 1)
            else:
                log.warning("%s:%d: ignoring unreadable line", p, i + 1)
            continue
        records.append(rec)
    return records


class Cassette:
    """One model's cassette: an in-memory index over an append-only JSONL file.

    Args:
        path: the file; created on the first append.
        fsync: fsync after every line (durability across power loss, not just crashes).
    """

    def __init__(self, path: str | os.PathLike[str], *, fsync: bool = True) -> None:
        self.path = Path(path)
        self.fsync = fsync
        self.existed = self.path.exists()
        self.index: dict[str, dict[str, Any]] = {}
        for rec in read_cassette(self.path):
            self.index.setdefault(rec["key"], rec)  # first recording of a key wins
        self._fh: Any = None
        self._lock = threading.Lock()

    def get(self, key: str) -> dict[str, Any] | None:
        """The record of ``key`` or ``None``."""
        return self.index.get(key)

    def __contains__(self, key: str) -> bool:
        return key in self.index

    def __len__(self) -> int:
        return len(self.index)

    def _open(self) -> Any:
        if self._fh is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            needs_nl = False
            if self.path.exists() and self.path.stat().st_size:
                with open(self.path, "rb") as f:
                    f.seek(-1, os.SEEK_END)
                    needs_nl = f.read(1) != b"\n"
            self._fh = open(self.path, "ab", buffering=0)  # noqa: SIM115 - kept open
            if needs_nl:  # a truncated last line: start the next record on its own line
                self._fh.write(b"\n")
        return self._fh

    def append(self, record: dict[str, Any], *, sync: bool | None = None) -> int | None:
        """Write one record as one line (unbuffered: in the OS on return) and index it.

        Args:
            record: the exchange.
            sync: fsync now; default ``self.fsync``. Pass ``False`` to fsync later yourself
                (the client does it off the event loop) with the returned file descriptor.

        Returns:
            The file descriptor to fsync, when ``self.fsync`` and ``sync is False``.
        """
        line = json.dumps(record, ensure_ascii=False, separators=(",", ":"), default=str) + "\n"
        with self._lock:
            fh = self._open()
            fh.write(line.encode("utf-8"))
            self.index.setdefault(record["key"], record)
            if self.fsync and sync is not False:
                os.fsync(fh.fileno())
                return None
            return fh.fileno() if self.fsync else None

    def sync(self) -> None:
        """fsync the file (no-op if never opened)."""
        with self._lock:
            if self._fh is not None:
                os.fsync(self._fh.fileno())

    def close(self) -> None:
        with self._lock:
            if self._fh is not None:
                self._fh.close()
                self._fh = None


def cassette_coverage(directory: str | os.PathLike[str], model_name: str) -> dict[str, int]:
    """Recorded exchanges per template hash (distinct request keys) of one model's cassette.

    Used by the open loop's preflight table: a strategy whose template hash is missing or
    under-covered will miss in replay-only mode.
    """
    seen: set[str] = set()
    counts: Counter[str] = Counter()
    for rec in read_cassette(cassette_path(directory, model_name)):
        if rec["key"] in seen:
            continue
        seen.add(rec["key"])
        counts[str(rec.get("template_hash"))] += 1
    return dict(counts)
