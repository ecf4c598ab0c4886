"""Compressed cassettes: gzip JSON Lines, appendable, readable by gzip, kill -9 safe (issue 15)."""

from __future__ import annotations

import gzip
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harness.providers.cassette import Cassette, compress_cassettes, read_cassette
from harness.providers.gzlog import GzipLogWriter, read_lines
from harness.providers.gzscan import unframe

REPO = Path(__file__).resolve().parents[2]


def _recs(n, start=0):
    return [json.dumps({"key": f"k{i}", "text": "frame " * (5 + i % 17)}).encode()
            for i in range(start, start + n)]


def _gunzip_lines(p):
    """The lines as gzip itself reads them, checksums verified and removed."""
    out = []
    for ln in gzip.decompress(p.read_bytes()).split(b"\n")[:-1]:
        body, ok = unframe(ln)
        assert ok, ln  # every record carries its checksum, and it matches
        json.loads(ln)  # and is still one JSON object with the checksum in it
        out.append(body)
    return out


def _two_sessions(p, recs, split):
    """Write ``recs`` in two writer sessions (two gzip members); returns the size after the first."""
    w = GzipLogWriter(p)
    for r in recs[:split]:
        w.append(r)
    w.close()
    first = p.stat().st_size
    w = GzipLogWriter(p)
    for r in recs[split:]:
        w.append(r)
    w.close()
    return first


def test_sessions_append_to_one_valid_gzip_file(tmp_path):
    p = tmp_path / "m.jsonl.gz"
    recs = _recs(30)
    for a, b in ((0, 10), (10, 25), (25, 30)):
        w = GzipLogWriter(p)
        for r in recs[a:b]:
            w.append(r)
            assert read_lines(p)[-1] == r  # readable the moment it is written
        w.close()
    assert read_lines(p) == recs == _gunzip_lines(p)


def test_torn_write_at_any_offset_loses_only_the_torn_record(tmp_path, caplog):
    p = tmp_path / "m.jsonl.gz"
    recs = _recs(12)
    _two_sessions(p, recs, 6)
    full = p.read_bytes()
    extra = _recs(1, 100)[0]
    for cut in range(0, len(full) + 1):
        p.write_bytes(full[:cut])
        got = read_lines(p)
        assert got == recs[: len(got)], cut  # a prefix of what was written
        w = GzipLogWriter(p)
        w.append(extra)  # repairs the tail, then appends
        w.close()
        after = read_lines(p)
        assert after == got[: len(after) - 1] + [extra] and len(after) >= len(got), cut
        assert _gunzip_lines(p) == after, cut  # a standard gzip file again
    assert len(read_lines(p)) == 13


def test_corrupt_bytes_are_refused_and_named_and_cost_at_most_a_restart_group(tmp_path):
    from harness.providers.gzlog import GzipLogDamaged, scan_file
    from harness.providers.gzscan import RESTART_EVERY

    p = tmp_path / "m.jsonl.gz"
    recs = _recs(80)
    mid = _two_sessions(p, recs, 40) // 2
    data = bytearray(p.read_bytes())
    data[mid:mid + 8] = b"\xde\xad\xbe\xef" * 2
    p.write_bytes(bytes(data))
    with pytest.raises(GzipLogDamaged) as e:
        read_lines(p)
    msg = str(e.value)
    assert str(p) in msg and "record" in msg and "offset" in msg and "\n" not in msg
    found = scan_file(p)
    (d,) = found.corrupt
    assert d.offset <= mid and 1 <= d.lost <= RESTART_EVERY and not d.tail
    got = found.lines
    assert set(got) <= set(recs) and got == [r for r in recs if r in got]  # in order, no garbage
    assert recs[40:] == got[-40:]  # the second session's member is intact
    assert len(got) >= 80 - RESTART_EVERY
    lost = [i + 1 for i, r in enumerate(recs) if r not in got]
    assert lost == list(range(d.record, d.record + len(lost)))  # named: its number and on
    with pytest.raises(OSError):  # a writer does not append past damage either
        GzipLogWriter(p).append(b'{"key": "x"}')


def test_two_writers_interleave(tmp_path):
    p = tmp_path / "m.jsonl.gz"
    a, b = GzipLogWriter(p), GzipLogWriter(p)  # two open file descriptions, like two processes
    recs = _recs(10)
    for i, r in enumerate(recs):
        (a if i % 3 else b).append(r)
    a.close()
    b.close()
    assert read_lines(p) == recs == _gunzip_lines(p)


_KILLED_WRITER = """
import sys, json
sys.path.insert(0, {repo!r})
from harness.providers.cassette import Cassette
c = Cassette({path!r}, fsync=False)
i = 0
while True:
    c.append({{"key": f"k{{i}}", "response": "x" * (200 + i % 50), "n": i}})
    i += 1
    if i == 50:
        print("ready", flush=True)
"""


def test_kill_9_while_appending(tmp_path):
    path = str(tmp_path / "killed.jsonl.gz")
    for round_ in range(2):
        proc = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER.format(repo=str(REPO), path=path)],
                                stdout=subprocess.PIPE)
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(0.05 * (round_ + 1))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        proc.stdout.close()
        recs = read_cassette(path)
        n = [r["n"] for r in recs]
        assert len(n) >= 50 * (round_ + 1)
    # two sessions, each a run of 0, 1, 2, ... with nothing lost before the kill
    first_end = n.index(0, 1)
    assert n[:first_end] == list(range(first_end)) and n[first_end:] == list(range(len(n) - first_end))
    c = Cassette(path)
    c.append({"key": "after", "response": "y"})
    c.close()
    assert read_cassette(path)[-1]["key"] == "after"
    assert len(_gunzip_lines(Path(path))) == len(n) + 1


def test_compress_plain_cassettes(tmp_path):
    plain = tmp_path / "m.jsonl"
    lines = [json.dumps({"key": f"k{i}", "response": str(i), "messages": ["long prompt " * 50]})
             for i in range(30)]
    plain.write_text("\n".join(lines) + "\n")
    before = read_cassette(plain)
    c = Cassette(tmp_path / "m.jsonl.gz")  # a record already in the gzip file stays after them
    c.append({"key": "g0", "response": "g"})
    c.close()
    [(name, size_before, size_after)] = compress_cassettes(tmp_path)
    assert name == "m" and not plain.exists() and size_after < size_before / 5
    after = read_cassette(tmp_path / "m.jsonl.gz")
    assert after[:-1] == before and after[-1]["key"] == "g0"
    assert _gunzip_lines(tmp_path / "m.jsonl.gz")[:30] == [ln.encode() for ln in lines]
    assert compress_cassettes(tmp_path) == []


def test_an_append_torn_at_any_byte_over_the_old_termination_is_a_torn_tail(tmp_path):
    """A kill inside an append's pwrite leaves a prefix of the new bytes over the old 13-byte
    termination, and what is left of that termination after them: never refused as damage,
    every earlier record kept, and the next writer repairs and appends (at every byte, at and
    around a restart point)."""
    from harness.providers.gzlog import TERMINATION_LEN

    p = tmp_path / "m.jsonl.gz"
    recs = _recs(20)
    for before in (1, 15, 16, 17):
        p.unlink(missing_ok=True)
        w = GzipLogWriter(p)
        for r in recs[:before]:
            w.append(r)
        old = p.read_bytes()
        w.append(recs[before])
        new = p.read_bytes()
        w.close()
        at = len(old) - TERMINATION_LEN
        for k in range(len(new) - at):
            p.write_bytes(old[:at] + new[at:at + k] + (old[at + k:] if k < TERMINATION_LEN else b""))
            got = read_lines(p)  # warned about, never GzipLogDamaged
            assert got == recs[:len(got)] and len(got) >= before, (before, k)
            w = GzipLogWriter(p)
            w.append(b'{"key": "after"}')
            w.close()
            after = read_lines(p)
            assert after[-1] == b'{"key": "after"}' and after[:-1] == recs[:len(after) - 1]
