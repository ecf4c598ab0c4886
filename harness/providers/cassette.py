"""Cassettes: recorded exchanges with a model, gzip-compressed JSON Lines, one per model.

Layout: ``<dir>/<model-name>.jsonl.gz`` (:mod:`.gzlog`: append-only, kill -9 safe, readable by
``gzip -dc``). A plain ``<dir>/<model-name>.jsonl`` of older releases is read too (before the
compressed file) and never written again; :func:`compress_cassettes` folds it into the
compressed file. Each line is one exchange (see :data:`CASSETTE_FIELDS`); lines written before
``finish_reason`` / ``tool_call`` existed load with ``None`` / ``False``. The files are read once
into an in-memory index (request key -> record); replay is a dict lookup. The first record of a
key wins.
"""

from __future__ import annotations

import json
import logging
import os
import threading
from collections import Counter
from pathlib import Path
from typing import Any, Literal

from harness.paths import repo_root
from harness.providers.errors import CassetteDamagedError
from harness.providers.gzlog import GzipLogDamaged, GzipLogWriter, read_lines, write_lines

log = logging.getLogger(__name__)

RecordMode = Literal["none", "once", "new_episodes", "new", "all"]
RECORD_MODES: tuple[str, ...] = ("none", "once", "new_episodes", "new", "all")
#: Environment variable overriding the cassette directory.
CASSETTE_ENV = "HARNESS_CASSETTE_DIR"
#: The cassettes shipped with the repository (the demo's): read-only inputs, never written.
SHIPPED_CASSETTE_DIR = repo_root() / "cassettes"
#: Format version written into every line (2: finish_reason, tool_call, tool_calls).
CASSETTE_VERSION = 2
#: The fields of a record a replay reads (a slim index keeps only these).
ANSWER_FIELDS: tuple[str, ...] = (
    "key", "template_hash", "response", "reasoning", "finish_reason", "tool_call", "usage", "cost_usd",
    "latency_s", "retries", "failed_cost_usd",
)
#: The fields of one cassette line.
CASSETTE_FIELDS: tuple[str, ...] = (
    "v", "key", "model", "litellm_model", "api_base", "template_id", "template_version",
    "template_hash", "messages", "params", "response", "reasoning", "finish_reason", "tool_call",
    "tool_calls", "usage", "cost_usd", "latency_s", "timestamp", "meta",
)
PLAIN_SUFFIX = ".jsonl"
GZ_SUFFIX = ".jsonl.gz"


def normalize_mode(mode: str) -> str:
    """``new`` -> ``new_episodes``; raises ValueError on an unknown mode."""
    if mode not in RECORD_MODES:
        raise ValueError(f"unknown record mode {mode!r}; one of {', '.join(RECORD_MODES)}")
    return "new_episodes" if mode == "new" else mode


def default_cassette_dir() -> Path:
    """Where new recordings go: ``$HARNESS_CASSETTE_DIR``, else the user's data directory
    (:func:`harness.paths.cassettes_dir`), never the installed package."""
    from harness.paths import cassettes_dir

    return cassettes_dir()


def seed_cassettes(path: str | os.PathLike[str]) -> list[Path]:
    """The read-only cassettes read before the cassette ``path``: for a cassette of the default
    directory, the shipped one of the same model (:data:`SHIPPED_CASSETTE_DIR`); none for a
    directory chosen explicitly (``--cassettes``, ``HARNESS_CASSETTE_DIR``)."""
    p = Path(path)
    if os.environ.get(CASSETTE_ENV) or not SHIPPED_CASSETTE_DIR.is_dir():
        return []
    try:
        same = p.parent.resolve() == SHIPPED_CASSETTE_DIR.resolve()
        default = p.parent.resolve() == default_cassette_dir().resolve()
    except OSError:
        return []
    if same or not default:
        return []
    shipped = SHIPPED_CASSETTE_DIR / p.name
    return [shipped] if any(f.exists() for f in cassette_files(shipped)) else []


def cassette_path(directory: str | os.PathLike[str], model_name: str) -> Path:
    """``<directory>/<model_name>.jsonl.gz``: the file new exchanges are appended to."""
    return Path(directory) / f"{model_name}{GZ_SUFFIX}"


def cassette_files(path: str | os.PathLike[str]) -> tuple[Path, Path]:
    """``(plain, compressed)`` files of the cassette ``path`` names (either suffix, or none)."""
    p = Path(path)
    name = p.name
    for suffix in (GZ_SUFFIX, PLAIN_SUFFIX):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            break
    return p.with_name(name + PLAIN_SUFFIX), p.with_name(name + GZ_SUFFIX)


def _plain_lines(path: Path) -> list[bytes]:
    """Lines of a plain JSONL file; a truncated last line (no newline) is dropped with a warning."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return []
    lines = data.split(b"\n")
    last = lines.pop()
    if last.strip():
        log.warning("%s:%d: ignoring truncated last line (interrupted write)", path, len(lines) + 1)
    return lines


def is_record(line: bytes) -> bool:
    """Whether a line (without checksum) is a cassette record: a JSON object with a ``key``."""
    try:
        rec = json.loads(line)
    except ValueError:
        return False
    return isinstance(rec, dict) and "key" in rec


def _parse(lines: list[bytes], where: Path) -> list[dict[str, Any]]:
    """The records of sound lines (a plain file's unreadable line in the middle refuses it)."""
    records: list[dict[str, Any]] = []
    for i, raw in enumerate(lines):
        if not raw.strip():
            continue
        try:
            rec = json.loads(raw)
            if not isinstance(rec, dict) or "key" not in rec:
                raise ValueError("not a cassette record")
        except ValueError:
            raise CassetteDamagedError(
                f"{where}:{i + 1}: damaged cassette: line {i + 1} is not a cassette record; "
                f"refused before any call (it would be paid again): run 'harness cassettes "
                f"repair {where}'", path=where) from None
        rec.setdefault("finish_reason", None)
        rec.setdefault("tool_call", False)
        records.append(rec)
    return records


def gz_lines(path: Path) -> list[bytes]:
    """The sound records' lines of a compressed cassette (checksums verified).

    Raises:
        CassetteDamagedError: records in the middle are damaged, or the file is no cassette.
    """
    try:
        return read_lines(path, check=is_record)
    except GzipLogDamaged as exc:
        raise damaged_error(path, exc) from None


def damaged_error(path: Path, exc: GzipLogDamaged) -> CassetteDamagedError:
    """The one-line refusal of a damaged or foreign cassette."""
    found = exc.scan
    first = found.corrupt[0]
    if not found.lines and first.offset == 0:
        return CassetteDamagedError(
            f"{path}: not a cassette (no readable gzip JSON Lines record: {first.reason}); "
            f"refused before any call (answers recorded into it would be lost): move it away "
            f"or run 'harness cassettes repair {path}'", path=path, damage=found.corrupt)
    else:
        lost = sum(d.lost for d in found.corrupt)
        what = (f"damaged cassette: record {first.record} at offset {first.offset} "
                f"({first.reason})" + (f" and {len(found.corrupt) - 1} more place(s)"
                                       if len(found.corrupt) > 1 else "")
                + f"; {lost} record(s) unreadable, {len(found.lines)} sound")
    return CassetteDamagedError(
        f"{path}: {what}; refused before any call (going on would pay again for what it "
        f"lost): run 'harness cassettes repair {path}'", path=path, damage=found.corrupt)


def read_cassette(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """All records of a cassette (its plain file, then its compressed file), in order.

    ``path`` may name either file (``m.jsonl`` or ``m.jsonl.gz``): both are read. A torn tail
    (an interrupted write) is skipped with a warning.

    Raises:
        CassetteDamagedError: a record in the middle is damaged, or the file is no cassette.
    """
    plain, gz = cassette_files(path)
    return _parse(_plain_lines(plain), plain) + _parse(gz_lines(gz), gz)


class Cassette:
    """One model's cassette: an in-memory index over its files (and, in the default
    directory, the shipped recordings of the model: :func:`seed_cassettes`); appends go to
    its own gzip file.

    Args:
        path: the cassette (either suffix); created on the first append.
        fsync: fsync after every record (durability across power loss, not just crashes).
        slim: index only the fields a replay reads (:data:`ANSWER_FIELDS`): the prompts,
            most of a record's bytes, stay on disk.
    """

    def __init__(self, path: str | os.PathLike[str], *, fsync: bool = True,
                 slim: bool = False) -> None:
        self.plain_path, self.path = cassette_files(path)
        self.fsync = fsync
        self.slim = slim
        seeds = seed_cassettes(self.path)  # the shipped recordings: read, never written
        self.existed = self.path.exists() or self.plain_path.exists() or bool(seeds)
        self.index: dict[str, dict[str, Any]] = {}
        for rec in [r for seed in seeds for r in read_cassette(seed)] + read_cassette(self.path):
            if rec["key"] not in self.index:  # first recording of a key wins
                self.index[rec["key"]] = _slim(rec) if slim else rec
        self._writer = GzipLogWriter(self.path)
        self._lock = threading.Lock()

    def get(self, key: str) -> dict[str, Any] | None:
        """The record of ``key`` or ``None``."""
        return self.index.get(key)

    def __contains__(self, key: str) -> bool:
        return key in self.index

    def __len__(self) -> int:
        return len(self.index)

    def coverage(self) -> dict[str, int]:
        """Recorded exchanges per template hash (distinct keys), as
        :func:`cassette_coverage` counts them."""
        return dict(Counter(str(r.get("template_hash")) for r in self.index.values()))

    def append(self, record: dict[str, Any], *, sync: bool | None = None) -> int | None:
        """Write one record (in the OS on return: a kill cannot lose it) and index it.

        Args:
            record: the exchange (already scrubbed of secrets by the caller).
            sync: fsync now; default ``self.fsync``. Pass ``False`` to fsync later yourself
                (the client does it off the event loop) with the returned file descriptor.

        Returns:
            The file descriptor to fsync, when ``self.fsync`` and ``sync is False``.
        """
        line = json.dumps(record, ensure_ascii=False, separators=(",", ":"), default=str)
        with self._lock:
            fd = self._writer.append(line.encode("utf-8"))
            if record["key"] not in self.index:
                self.index[record["key"]] = _slim(record) if self.slim else record
        if self.fsync and sync is not False:
            os.fsync(fd)
            return None
        return fd if self.fsync else None

    def sync(self) -> None:
        """fsync the file (no-op if never written)."""
        self._writer.sync()

    def close(self) -> None:
        self._writer.close()


def _slim(rec: dict[str, Any]) -> dict[str, Any]:
    return {k: rec[k] for k in ANSWER_FIELDS if k in rec}


def cassette_coverage(directory: str | os.PathLike[str], model_name: str) -> dict[str, int]:
    """Recorded exchanges per template hash (distinct request keys) of one model's cassette.

    Used by the open loop's preflight table: a strategy whose template hash is missing or
    under-covered will miss in replay-only mode.
    """
    seen: set[str] = set()
    counts: Counter[str] = Counter()
    path = cassette_path(directory, model_name)
    for rec in [r for seed in seed_cassettes(path) for r in read_cassette(seed)] + \
            read_cassette(path):
        if rec["key"] in seen:
            continue
        seen.add(rec["key"])
        counts[str(rec.get("template_hash"))] += 1
    return dict(counts)


def compress_cassettes(directory: str | os.PathLike[str]) -> list[tuple[str, int, int]]:
    """Fold every plain ``*.jsonl`` cassette of ``directory`` into its ``*.jsonl.gz``.

    The compressed file receives the plain file's lines (byte for byte, in order), then its own
    earlier lines; it is written to a temporary file, fsync'd and renamed, and only then is the
    plain file removed, so an interruption loses nothing (at worst both files remain, holding
    the same records). ``harness models cassettes compress [DIR]`` runs this.

    Returns:
        ``(name, bytes before, bytes after)`` per converted cassette (before = both files).
    """
    out: list[tuple[str, int, int]] = []
    for plain in sorted(Path(directory).glob(f"*{PLAIN_SUFFIX}")):
        _, gz = cassette_files(plain)
        before = plain.stat().st_size + (gz.stat().st_size if gz.exists() else 0)
        lines = [ln for ln in _plain_lines(plain) if ln.strip()] + gz_lines(gz)
        after = write_lines(gz, lines)
        if gz_lines(gz) != lines:  # pragma: no cover - a broken zlib
            raise OSError(f"{gz}: verification after compression failed; {plain} kept")
        plain.unlink()
        out.append((plain.name[: -len(PLAIN_SUFFIX)], before, after))
    return out
