"""Reading a gzip log record by record, with every damage found, named and bounded.

The log (:mod:`.gzlog`) is a sequence of gzip members; in a member every record is one
``Z_SYNC_FLUSH``-ed deflate segment, every :data:`RESTART_EVERY`-th one a ``Z_FULL_FLUSH``
(a *restart point*: no back-reference crosses it), and every JSON record line carries its own
CRC-32 (:func:`frame`: a last field ``"crc32"`` over the bytes before it, so the line is still
JSON and ``gzip -dc`` still reads the file).

:func:`scan` decodes a file in one call when it is sound (gzip's own CRC checks the member)
and segment by segment otherwise: a record whose checksum fails, or deflate data that does not
decode, is a :class:`Damage` naming the record's number and the file offset of its compressed
bytes; decoding resumes at the next segment a fresh decoder can read and whose records verify
(at the latest the next restart point). So a flipped byte costs the records from the damaged
one to the next restart point (at most :data:`RESTART_EVERY`), never the rest of the file, and
never passes a garbled record. Damage with nothing readable after it is a *torn tail* (a write
interrupted by a kill): expected, and cut by the next writer.
"""

from __future__ import annotations

import re
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field

MAGIC = b"\x1f\x8b\x08"
#: The extra field that marks a member whose every line carries its checksum: subfield "HL"
#: (harness log), version 1. Readers that do not know it skip it (RFC 1952, 2.3.1.1).
FRAMED_EXTRA = b"HL" + b"\x02\x00" + b"\x01\x00"
#: The header of a framed member: deflate, FEXTRA, mtime 0, no extra flags, OS unknown.
FRAMED_HEADER = (MAGIC + b"\x04" + b"\x00\x00\x00\x00" + b"\x00\xff"
                 + len(FRAMED_EXTRA).to_bytes(2, "little") + FRAMED_EXTRA)
#: What a Z_SYNC_FLUSH / Z_FULL_FLUSH ends with.
SYNC_MARKER = b"\x00\x00\xff\xff"
#: A Z_FULL_FLUSH after every this many records of a member: the most records one damaged
#: byte can cost (docs/decisions.md, "Cassette damage is bounded by restart points").
RESTART_EVERY = 16

_CRC_HEAD = b',"crc32":"'
_CRC_LEN = len(_CRC_HEAD) + 8 + 2  # ,"crc32":"xxxxxxxx"}
_HEX8 = re.compile(rb"[0-9a-f]{8}")

#: A line that is not framed is accepted when this says so (the cassette: a JSON record).
Check = Callable[[bytes], bool]


def frame(line: bytes) -> bytes:
    """A JSON object line with its checksum appended as a last field.

    Raises:
        ValueError: the line is not a (non-empty) JSON object's text.
    """
    if not (line.startswith(b"{") and line.endswith(b"}")) or line.strip(b"{} ") == b"":
        raise ValueError("a gzip log line must be a non-empty JSON object")
    body = line[:-1]
    return body + _CRC_HEAD + b"%08x" % zlib.crc32(body) + b'"}'


def unframe(line: bytes) -> tuple[bytes, bool | None]:
    """``(line without its checksum, verified)``: ``True`` the checksum matches, ``False`` it
    does not, ``None`` the line has none (written before checksums, or not a JSON object)."""
    if len(line) < _CRC_LEN or not line.endswith(b'"}') or line[-_CRC_LEN:-10] != _CRC_HEAD:
        return line, None
    hexd = line[-10:-2]
    body = line[:-_CRC_LEN]
    if not _HEX8.fullmatch(hexd):
        return line, False
    return body + b"}", zlib.crc32(body) == int(hexd, 16)


@dataclass
class Damage:
    """Damage found in a log.

    Attributes:
        offset: file offset of the first damaged byte's segment (or of unreadable bytes).
        record: number (1-based, in file order) of the first record lost.
        lost: records lost (compressed segments skipped; at least 1 when records were lost).
        reason: what was found.
        tail: nothing readable follows (an interrupted write, not a corruption).
    """

    offset: int
    record: int
    lost: int
    reason: str
    tail: bool = False


@dataclass
class Member:
    """One gzip member: where it starts and ends, its sound lines (unframed), its damage."""

    start: int
    end: int  # offset after the member (complete) or after its last byte read (torn)
    lines: list[bytes]
    complete: bool
    damage: list[Damage] = field(default_factory=list)
    framed: int = 0  # lines that carried a verified checksum

    @property
    def data(self) -> bytes:
        """The member's sound lines, newline-terminated."""
        return b"".join(ln + b"\n" for ln in self.lines)


@dataclass
class Scan:
    """What :func:`scan` found in a file."""

    members: list[Member]
    damage: list[Damage]  # in file order; the last may be a torn tail

    @property
    def lines(self) -> list[bytes]:
        return [ln for m in self.members for ln in m.lines]

    @property
    def corrupt(self) -> list[Damage]:
        """Damage that is not a torn tail (records lost in the middle of the file)."""
        return [d for d in self.damage if not d.tail]


def header_len(buf: bytes | memoryview, pos: int) -> int | None:
    """Length of the gzip member header at ``pos`` (optional fields included), or ``None``."""
    if bytes(buf[pos:pos + 3]) != MAGIC or len(buf) < pos + 10:
        return None
    flags, at = buf[pos + 3], pos + 10
    if flags & 0xE0:
        return None
    if flags & 4:  # FEXTRA
        if len(buf) < at + 2:
            return None
        at += 2 + int.from_bytes(bytes(buf[at:at + 2]), "little")
    for bit in (8, 16):  # FNAME, FCOMMENT: zero-terminated
        if flags & bit:
            end = bytes(buf[at:at + 65536]).find(b"\x00")
            if end < 0:
                return None
            at += end + 1
    if flags & 2:  # FHCRC
        at += 2
    return at - pos if at <= len(buf) else None


def is_framed(buf: bytes | memoryview, pos: int) -> bool:
    """Whether the member at ``pos`` says every line of it carries a checksum."""
    return bytes(buf[pos:pos + len(FRAMED_HEADER)]) == FRAMED_HEADER


def _sound(line: bytes, check: Check | None, framed: bool) -> tuple[bytes, bool] | None:
    """``(unframed line, framed)`` of a line that verifies, else ``None``: in a framed member
    only a matching checksum; in an older member a line ``check`` accepts."""
    body, ok = unframe(line)
    if ok:
        return body, True
    if ok is None and not framed and (check is None or check(body)):
        return body, False
    return None


def _fast(buf: memoryview, start: int, first_record: int, check: Check | None) -> Member | None:
    """The member decoded in one call when gzip's own CRC passes (``None``: it does not).
    Its bytes are then as written: a line that does not verify is no record (a foreign file),
    not a torn or corrupted one."""
    d = zlib.decompressobj(31)
    try:
        data = d.decompress(buf[start:])
    except zlib.error:
        return None
    if not d.eof:
        return None
    m = Member(start, len(buf) - len(d.unused_data), [], True)
    strict = is_framed(buf, start)
    raws = data.split(b"\n")
    if raws[-1] == b"":
        raws.pop()
    for raw in raws:
        got = _sound(raw, check, strict)
        if got is None:
            n = first_record + len(m.lines) + sum(x.lost for x in m.damage)
            m.damage.append(Damage(start, n, 1, "a line that is not a record"))
            continue
        m.lines.append(got[0])
        m.framed += got[1]
    return m


class _Segments:
    """The member's deflate data cut after every sync marker (records' ends)."""

    def __init__(self, buf: memoryview, begin: int) -> None:
        raw = bytes(buf[begin:])
        self.starts = [begin]
        at = raw.find(SYNC_MARKER)
        while at >= 0:
            self.starts.append(begin + at + len(SYNC_MARKER))
            at = raw.find(SYNC_MARKER, at + len(SYNC_MARKER))
        self.n = len(buf)

    def span(self, i: int) -> tuple[int, int]:
        a = self.starts[i]
        return a, self.starts[i + 1] if i + 1 < len(self.starts) else self.n


def _next_header(buf: memoryview, raw_find: Callable[[bytes, int], int], after: int) -> int:
    """Offset of the first valid gzip member header after ``after`` (``len(buf)``: none)."""
    at = raw_find(MAGIC, after + 1)
    while at >= 0 and header_len(buf, at) is None:
        at = raw_find(MAGIC, at + 1)
    return at if at >= 0 else len(buf)


def _careful(buf: memoryview, raw: bytes, start: int, first_record: int,
             check: Check | None, *, damaged_header: bool = False) -> Member:
    """The member decoded segment by segment: damage found, named and skipped.
    ``damaged_header``: the header does not parse; read it as a framed member's."""
    if damaged_header:
        hl, strict = len(FRAMED_HEADER), True
    else:
        hl, strict = header_len(buf, start) or 10, is_framed(buf, start)
    segs = _Segments(buf, start + hl)
    m = Member(start, len(buf), [], False)
    d, pending = zlib.decompressobj(-15), b""
    i = rec = 0  # the segment being read; the segment where the pending record began
    while i < len(segs.starts):
        a, b = segs.span(i)
        bad = None
        try:
            pending += d.decompress(buf[a:b])
        except zlib.error as exc:
            bad = f"undecodable deflate data ({exc})"
        while bad is None and b"\n" in pending:
            line, pending = pending.split(b"\n", 1)
            got = _sound(line, check, strict)
            if got is None:
                bad = "checksum mismatch" if unframe(line)[1] is False else "not a readable record"
                break
            m.lines.append(got[0])
            m.framed += got[1]
        retry = rec + 1  # a garbled record may have swallowed later segments: try them all
        if bad is None and d.eof:
            end = b - len(d.unused_data) + 8  # after the CRC / size trailer
            if end >= len(buf) or bytes(buf[end:end + 3]) == MAGIC:
                if end <= len(buf):
                    m.end, m.complete = end, True
                return m  # (a torn trailer: incomplete, every record of it sound)
            bad = "a final deflate block before the member's end"  # (a flipped BFINAL bit)
            rec = retry = i + 1
        if bad is None:
            if not pending:
                rec = i + 1
            i += 1
            continue
        at = segs.starts[min(rec, len(segs.starts) - 1)]
        limit = _next_header(buf, raw.find, at)  # a later member is read on its own
        nxt = _resync(buf, segs, retry, check, limit, strict)
        stop = nxt if nxt is not None else sum(1 for s in segs.starts if s < limit)
        # a torn write damages the last record only (its block, and what is left of the
        # termination it was overwriting): damage followed by more records is a corruption
        torn = nxt is None and limit == len(buf) and stop - rec <= 2
        m.damage.append(Damage(at, first_record + len(m.lines), max(stop - rec, 1), bad,
                               tail=torn))
        if nxt is None:
            m.end = limit
            return m
        i = rec = nxt
        d, pending = zlib.decompressobj(-15), b""
    return m


def _resync(buf: memoryview, segs: _Segments, i: int, check: Check | None,
            limit: int, strict: bool) -> int | None:
    """The first segment from ``i`` on (before ``limit``) that a fresh decoder reads into
    sound records."""
    for j in range(i, len(segs.starts)):
        a, b = segs.span(j)
        if a >= limit:
            return None
        d = zlib.decompressobj(-15)
        try:
            out = d.decompress(buf[a:b])
        except zlib.error:
            continue
        if d.eof and not out:
            return j
        if not out.endswith(b"\n"):
            continue
        if all(_sound(line, check, strict) is not None for line in out.split(b"\n")[:-1]):
            return j
    return None


def _header_damaged(buf: memoryview, raw: bytes, pos: int, first_record: int,
                    check: Check | None) -> Member | None:
    """The member at ``pos`` read past a damaged header (most of its bytes equal a framed
    header's), or ``None`` when nothing sound comes of it."""
    head = bytes(buf[pos:pos + len(FRAMED_HEADER)])
    if len(head) < len(FRAMED_HEADER) or sum(a != b for a, b in zip(head, FRAMED_HEADER, strict=True)) > 2:
        return None
    m = _careful(buf, raw, pos, first_record, check, damaged_header=True)
    if not m.lines:
        return None
    m.damage.insert(0, Damage(pos, first_record, 0, "damaged gzip header (its records read)"))
    return m



def _took(m, members: list, damage: list) -> int:
    """Add a scanned member and its damage; the records it accounts for (read or lost)."""
    members.append(m)
    damage.extend(m.damage)
    return len(m.lines) + sum(d.lost for d in m.damage)

def scan(raw: bytes, *, check: Check | None = None) -> Scan:
    """Every member of a gzip log, its sound lines and every damage found.

    Args:
        raw: the file's bytes.
        check: accepts a line that has no checksum (a record written before checksums).
    """
    buf = memoryview(raw)
    members: list[Member] = []
    damage: list[Damage] = []
    pos, records = 0, 0
    while pos < len(raw):
        if header_len(buf, pos) is None:
            m = _header_damaged(buf, raw, pos, records + 1, check)
            if m is not None:  # one of our members with a damaged header: read it anyway
                records += _took(m, members, damage)
                if m.end <= pos or m.end >= len(raw):
                    break
                pos = m.end
                continue
            nxt = raw.find(MAGIC, pos + 1)
            while nxt >= 0 and header_len(buf, nxt) is None:
                nxt = raw.find(MAGIC, nxt + 1)
            tail = nxt < 0 and (MAGIC.startswith(raw[pos:pos + 3]) or len(raw) - pos < 10)
            damage.append(Damage(pos, records + 1, 0, f"{(nxt if nxt >= 0 else len(raw)) - pos} "
                                 "unreadable bytes (not a gzip member)", tail=tail))
            if nxt < 0:
                break
            pos = nxt
            continue
        m = _fast(buf, pos, records + 1, check) or _careful(buf, raw, pos, records + 1, check)
        records += _took(m, members, damage)
        if m.end <= pos or m.end >= len(raw):
            break
        pos = m.end
    if damage:  # only the last damage, with nothing sound after it, is a torn tail
        last = damage[-1]
        after = any(mm.start > last.offset and mm.lines for mm in members)
        for dd in damage[:-1]:
            dd.tail = False
        last.tail = last.tail and not after
    return Scan(members, damage)
