"""An append-only gzip JSON Lines file that a kill -9 cannot corrupt and whose damage is found,
named and bounded (the cassettes' storage).

Layout: a sequence of gzip members (RFC 1952; ``gzip -dc`` and :mod:`gzip` read it). Each
writer session appends to its own member; every record is one ``Z_SYNC_FLUSH``-ed deflate
block, so it can be decoded as soon as it is written and consecutive records share the
compressor's 32 KB window (the demo cassettes shrink 13x, against 3.5x for independent
records); every :data:`~harness.providers.gzscan.RESTART_EVERY`-th record is
``Z_FULL_FLUSH``-ed instead (a restart point), and every JSON line carries its CRC-32 as a last
field (:func:`~harness.providers.gzscan.frame`). After every append the member ends with a
13-byte *termination*: an empty final stored block and the CRC-32 / size trailer, so the file
is a valid gzip file between appends. The next append of the same writer overwrites that
termination with its block and a new one.

Reading (:mod:`.gzscan`): a record whose checksum fails or whose bytes do not decode is named
(file, record, offset); decoding resumes at the next readable restart point, so one bad byte
costs at most :data:`~harness.providers.gzscan.RESTART_EVERY` records. :func:`read_lines`
refuses a file with damage in the middle (:class:`GzipLogDamaged`); damage at the very end is
a torn tail.

Crash safety: bytes before the termination are never rewritten, so a write torn by a kill
leaves every earlier record readable. The next writer repairs a torn last member under the
lock: it finds the member's last sync point whose prefix, once terminated, passes gzip's CRC
check, cuts the torn bytes there and terminates it. Writers of several processes take an
exclusive ``flock`` around each append and start a new member whenever the file's end is not
where their own member ended.
"""

from __future__ import annotations

import logging
import os
import struct
import threading
import zlib
from pathlib import Path
from typing import Any

from harness.providers.gzscan import (
    FRAMED_HEADER,
    MAGIC,
    RESTART_EVERY,
    SYNC_MARKER,
    Check,
    Member,
    Scan,
    frame,
    scan,
    unframe,
)

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows: single writer only
    fcntl = None  # type: ignore[assignment]

log = logging.getLogger(__name__)

#: gzip header: deflate, no flags, mtime 0, no extra flags, OS unknown (reproducible bytes).
#: gzip header: deflate, FEXTRA with the subfield "HL" (every line of the member carries its
#: checksum), mtime 0, no extra flags, OS unknown (reproducible bytes).
HEADER = FRAMED_HEADER
#: An empty final stored block (after a sync flush the stream is byte aligned).
FINAL_EMPTY_BLOCK = b"\x01\x00\x00\xff\xff"
TERMINATION_LEN = len(FINAL_EMPTY_BLOCK) + 8


class GzipLogError(OSError):
    """The file is not a gzip log this module can append to."""


def termination(crc: int, size: int) -> bytes:
    """The final empty block and the gzip trailer of a member holding ``size`` bytes."""
    return FINAL_EMPTY_BLOCK + struct.pack("<II", crc & 0xFFFFFFFF, size & 0xFFFFFFFF)


class GzipLogDamaged(GzipLogError):
    """Records in the middle of the log cannot be read (a corruption, not a torn tail).

    Attributes:
        path: the file.
        scan: what was found (:class:`~harness.providers.gzscan.Scan`): the sound records and
            every damage with its record number and offset.
    """

    def __init__(self, path: Path, found: Scan) -> None:
        self.path, self.scan = path, found
        bad = found.corrupt
        first = bad[0]
        lost = sum(d.lost for d in bad)
        super().__init__(
            f"{path}: damaged: record {first.record} at offset {first.offset}: {first.reason}"
            + (f" (and {len(bad) - 1} more place(s))" if len(bad) > 1 else "")
            + f"; {lost} record(s) unreadable, {len(found.lines)} sound")


def read_members(raw: bytes, name: str = "<gzip>", *, check: Check | None = None) -> list[Member]:
    """Every member of a gzip log, torn ones included, with their sound lines."""
    return scan(raw, check=check).members


def scan_file(path: str | os.PathLike[str], *, check: Check | None = None) -> Scan:
    """:func:`~harness.providers.gzscan.scan` of a file (empty when it does not exist)."""
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raw = b""
    return scan(raw, check=check)


def read_lines(path: str | os.PathLike[str], *, check: Check | None = None) -> list[bytes]:
    """The sound lines (checksums verified and removed) of a gzip log; a torn tail is warned
    about and skipped.

    Raises:
        GzipLogDamaged: records in the middle of the file cannot be read.
    """
    p = Path(path)
    found = scan_file(p, check=check)
    if found.corrupt:
        raise GzipLogDamaged(p, found)
    for d in found.damage:
        log.warning("%s: torn tail at offset %d (an interrupted write): %s; keeping the %d "
                    "records before it", p, d.offset, d.reason, len(found.lines))
    for m in found.members:
        if not m.complete and not m.damage:
            log.warning("%s: member at offset %d is torn (interrupted write); keeping its %d "
                        "complete records", p, m.start, len(m.lines))
    return found.lines


def _repair_point(raw: bytes, m: Member) -> tuple[int, bytes]:
    """``(offset, bytes)`` that end the torn member ``m`` at its last verifiable record."""
    seg = raw[m.start:m.end]
    at = len(seg)
    while True:
        at = seg.rfind(SYNC_MARKER, 0, at)
        if at < 0:
            return m.start, b""  # no complete record: drop the member
        cut = at + len(SYNC_MARKER)
        d = zlib.decompressobj(31)
        try:
            out = d.decompress(seg[:cut])
        except zlib.error:
            continue
        if out and not out.endswith(b"\n"):
            continue
        if any(unframe(ln)[1] is False for ln in out.split(b"\n")[:-1]):
            continue
        tail = termination(zlib.crc32(out), len(out))
        try:
            if zlib.decompress(seg[:cut] + tail, 31) == out:
                return m.start + cut, tail
        except zlib.error:
            continue


class GzipLogWriter:
    """Appends lines to a gzip log; one per file per process (thread-safe).

    Args:
        path: the file (created on the first append).
        level: zlib compression level.
    """

    def __init__(self, path: str | os.PathLike[str], *, level: int = 6) -> None:
        self.path = Path(path)
        self.level = level
        self._fd: int | None = None
        self._lock = threading.Lock()
        self._comp: Any = None
        self._crc = 0
        self._size = 0
        self._records = 0  # records in our member (a restart point every RESTART_EVERY)
        self._end = -1  # file offset where our member (with its termination) ends

    def _open(self) -> int:
        if self._fd is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            self._lock_file()
            try:
                self._repair()
            finally:
                self._unlock_file()
        return self._fd

    def _lock_file(self) -> None:
        if fcntl is not None and self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_EX)

    def _unlock_file(self) -> None:
        if fcntl is not None and self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)

    def _repair(self) -> None:
        """End a torn last member at its last complete record (under the file lock).

        Raises:
            GzipLogError: the file is not a gzip log, or records in its middle are damaged
                (appending would hide them: ``harness cassettes repair`` first).
        """
        assert self._fd is not None
        size = os.fstat(self._fd).st_size
        if size == 0:
            return
        raw = os.pread(self._fd, size, 0)
        if not MAGIC.startswith(raw[:3]):  # (a torn first header is a prefix of the magic)
            raise GzipLogError(f"{self.path}: not a gzip log (refusing to append)")
        found = scan(raw)
        if found.corrupt:
            raise GzipLogDamaged(self.path, found)
        target = next((m for m in reversed(found.members) if m.complete or m.lines), None)
        if target is None:
            cut, tail = 0, b""
        elif target.complete:
            cut, tail = target.end, b""
        else:
            cut, tail = _repair_point(raw, target)
        if cut == size and not tail:
            return
        log.warning("%s: repairing an interrupted write: %d bytes after offset %d dropped "
                    "(no complete record in them)", self.path, size - cut, cut)
        os.ftruncate(self._fd, cut)
        if tail:
            os.pwrite(self._fd, tail, cut)
        os.fsync(self._fd)

    def _looks_terminated(self, end: int) -> bool:
        assert self._fd is not None
        if end < len(HEADER) + TERMINATION_LEN:
            return False
        tail = os.pread(self._fd, TERMINATION_LEN, end - TERMINATION_LEN)
        return tail.startswith(FINAL_EMPTY_BLOCK)

    def append(self, line: bytes) -> int:
        """Append one line (a trailing newline is added; a JSON object gets its checksum);
        returns the file descriptor, for a later :func:`os.fsync`. The bytes are in the OS (a
        kill cannot lose them) on return."""
        data = frame(line.rstrip(b"\n")) + b"\n"
        with self._lock:
            fd = self._open()
            self._lock_file()
            try:
                end = os.fstat(fd).st_size
                if end != self._end and end > 0 and not self._looks_terminated(end):
                    self._repair()  # another writer was interrupted mid-append
                    end = os.fstat(fd).st_size
                if self._comp is None or end != self._end:  # new member at the end of the file
                    self._comp = zlib.compressobj(self.level, zlib.DEFLATED, -15)
                    self._crc, self._size, self._records = 0, 0, 0
                    head, at = HEADER, end
                else:  # continue our member over its termination
                    head, at = b"", end - TERMINATION_LEN
                self._records += 1
                block = self._comp.compress(data) + self._comp.flush(_flush_mode(self._records))
                self._crc = zlib.crc32(data, self._crc)
                self._size += len(data)
                buf = head + block + termination(self._crc, self._size)
                os.pwrite(fd, buf, at)
                self._end = at + len(buf)
            finally:
                self._unlock_file()
        return fd

    def sync(self) -> None:
        """fsync the file (no-op if never opened)."""
        with self._lock:
            if self._fd is not None:
                os.fsync(self._fd)

    def close(self) -> None:
        with self._lock:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None
                self._comp = None
                self._end = -1


def _flush_mode(n: int) -> int:
    """The flush after the ``n``-th record of a member: a restart point every RESTART_EVERY."""
    return zlib.Z_FULL_FLUSH if n % RESTART_EVERY == 0 else zlib.Z_SYNC_FLUSH


def write_lines(path: str | os.PathLike[str], lines: list[bytes], *, level: int = 9) -> int:
    """Write ``lines`` as a new gzip log (one member, framed as :class:`GzipLogWriter` frames
    them) atomically (temp file, fsync, rename).

    Returns the file size in bytes.
    """
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    comp = zlib.compressobj(level, zlib.DEFLATED, -15)
    crc, size = 0, 0
    with open(tmp, "wb") as f:
        f.write(HEADER)
        for n, ln in enumerate(lines, 1):
            data = frame(ln) + b"\n"
            f.write(comp.compress(data) + comp.flush(_flush_mode(n)))
            crc = zlib.crc32(data, crc)
            size += len(data)
        f.write(termination(crc, size))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, p)
    return p.stat().st_size


__all__ = ["GzipLogDamaged", "GzipLogError", "GzipLogWriter", "Member", "Scan", "read_lines",
           "read_members", "scan_file", "termination", "unframe", "write_lines"]
