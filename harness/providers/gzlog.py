"""An append-only gzip JSON Lines file that a kill -9 cannot corrupt (the cassettes' storage).

Layout: a sequence of gzip members (RFC 1952; ``gzip -dc`` and :mod:`gzip` read it). Each
writer session appends to its own member; every record is one ``Z_SYNC_FLUSH``-ed deflate
block, so it can be decoded as soon as it is written and consecutive records share the
compressor's 32 KB window (the demo cassettes shrink 13x, against 3.4x for one member per
record). After every append the member ends with a 13-byte *termination*: an empty final
stored block and the CRC-32 / size trailer, so the file is a valid gzip file between appends.
The next append of the same writer overwrites that termination with its block and a new one.

Crash safety: bytes before the termination are never rewritten, so a write torn by a kill
leaves every earlier record readable (a reader decodes up to the last complete line). The next
writer repairs a torn last member under the lock: it finds the member's last sync point whose
prefix, once terminated, passes gzip's CRC check, cuts the torn bytes there and terminates it.
Writers of several processes take an exclusive ``flock`` around each append and start a new
member whenever the file's end is not where their own member ended.
"""

from __future__ import annotations

import logging
import os
import struct
import threading
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows: single writer only
    fcntl = None  # type: ignore[assignment]

log = logging.getLogger(__name__)

MAGIC = b"\x1f\x8b\x08"
#: gzip header: deflate, no flags, mtime 0, no extra flags, OS unknown (reproducible bytes).
HEADER = MAGIC + b"\x00" + b"\x00\x00\x00\x00" + b"\x00\xff"
#: What a Z_SYNC_FLUSH ends with.
SYNC_MARKER = b"\x00\x00\xff\xff"
#: An empty final stored block (after a sync flush the stream is byte aligned).
FINAL_EMPTY_BLOCK = b"\x01\x00\x00\xff\xff"
TERMINATION_LEN = len(FINAL_EMPTY_BLOCK) + 8
_CHUNK = 1 << 16


class GzipLogError(OSError):
    """The file is not a gzip log this module can append to."""


def termination(crc: int, size: int) -> bytes:
    """The final empty block and the gzip trailer of a member holding ``size`` bytes."""
    return FINAL_EMPTY_BLOCK + struct.pack("<II", crc & 0xFFFFFFFF, size & 0xFFFFFFFF)


@dataclass
class Member:
    """One decoded gzip member: where it starts and ends, its complete lines' bytes."""

    start: int
    end: int  # offset after the member (complete) or after its last byte (torn)
    data: bytes  # decoded bytes up to and including the last newline
    complete: bool


def _decode_member(buf: memoryview, start: int) -> Member:
    """Decode the member at ``start``; a torn or corrupt member yields its readable prefix."""
    d = zlib.decompressobj(31)
    out: list[bytes] = []
    pos, n = start, len(buf)
    while pos < n:
        chunk = buf[pos:pos + _CHUNK]
        snap = d.copy()
        try:
            out.append(d.decompress(chunk))
        except zlib.error:  # corrupt: salvage what decodes before the bad bytes, 64 B at a time
            d = snap
            for i in range(0, len(chunk), 64):
                try:
                    out.append(d.decompress(chunk[i:i + 64]))
                except zlib.error:
                    break
            data = b"".join(out)
            return Member(start, pos + len(chunk), data[:data.rfind(b"\n") + 1], False)
        if d.eof:
            end = pos + len(chunk) - len(d.unused_data)
            data = b"".join(out)
            return Member(start, end, data[:data.rfind(b"\n") + 1], True)
        pos += len(chunk)
    data = b"".join(out)
    return Member(start, n, data[:data.rfind(b"\n") + 1], False)


def read_members(raw: bytes, name: str = "<gzip>") -> list[Member]:
    """Every member of a gzip log, torn ones included; garbage between members is skipped."""
    buf = memoryview(raw)
    members: list[Member] = []
    pos = 0
    while pos < len(raw):
        if raw[pos:pos + 3] != MAGIC:
            nxt = raw.find(MAGIC, pos + 1)
            log.warning("%s: skipping %d unreadable bytes at offset %d", name,
                        (nxt if nxt >= 0 else len(raw)) - pos, pos)
            if nxt < 0:
                break
            pos = nxt
            continue
        m = _decode_member(buf, pos)
        members.append(m)
        if m.complete:
            pos = m.end
        else:
            nxt = raw.find(MAGIC, pos + 1)
            if nxt < 0:
                break
            pos = nxt
    return members


def read_lines(path: str | os.PathLike[str]) -> list[bytes]:
    """The complete lines (without newline) of a gzip log; a torn tail is warned about."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        return []
    lines: list[bytes] = []
    members = read_members(raw, str(p))
    for m in members:
        if not m.complete:
            log.warning("%s: member at offset %d is torn (interrupted write); keeping its %d "
                        "complete records", p, m.start, m.data.count(b"\n"))
        lines.extend(m.data.split(b"\n")[:-1])
    return lines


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
        """End a torn last member at its last complete record (under the file lock)."""
        assert self._fd is not None
        size = os.fstat(self._fd).st_size
        if size == 0:
            return
        raw = os.pread(self._fd, size, 0)
        if not MAGIC.startswith(raw[:3]):  # (a torn first header is a prefix of the magic)
            raise GzipLogError(f"{self.path}: not a gzip log (refusing to append)")
        members = read_members(raw, str(self.path))
        target = next((m for m in reversed(members) if m.complete or m.data), None)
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
        """Append one line (a trailing newline is added); returns the file descriptor, for a
        later :func:`os.fsync`. The bytes are in the OS (a kill cannot lose them) on return."""
        data = line if line.endswith(b"\n") else line + b"\n"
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
                    self._crc, self._size = 0, 0
                    head, at = HEADER, end
                else:  # continue our member over its termination
                    head, at = b"", end - TERMINATION_LEN
                block = self._comp.compress(data) + self._comp.flush(zlib.Z_SYNC_FLUSH)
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


def write_lines(path: str | os.PathLike[str], lines: list[bytes], *, level: int = 9) -> int:
    """Write ``lines`` as a new gzip log (one member) atomically (temp file, fsync, rename).

    Returns the file size in bytes.
    """
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    comp = zlib.compressobj(level, zlib.DEFLATED, -15)
    crc, size = 0, 0
    with open(tmp, "wb") as f:
        f.write(HEADER)
        for ln in lines:
            data = ln + b"\n"
            f.write(comp.compress(data))
            crc = zlib.crc32(data, crc)
            size += len(data)
        f.write(comp.flush(zlib.Z_SYNC_FLUSH))
        f.write(termination(crc, size))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, p)
    return p.stat().st_size
