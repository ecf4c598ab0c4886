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

from harness.providers.cassette import Cassette, compress_cassettes, read_cassette
from harness.providers.gzlog import GzipLogWriter, read_lines

REPO = Path(__file__).resolve().parents[2]


def _recs(n, start=0):
    return [json.dumps({"key": f"k{i}", "text": "frame " * (5 + i % 17)}).encode()
            for i in range(start, start + n)]


def _gunzip_lines(p):
    return gzip.decompress(p.read_bytes()).split(b"\n")[:-1]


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


def test_corrupt_bytes_keep_the_records_before_and_the_next_session(tmp_path):
    p = tmp_path / "m.jsonl.gz"
    recs = _recs(40)
    mid = _two_sessions(p, recs, 20) // 2
    data = bytearray(p.read_bytes())
    data[mid:mid + 8] = b"\xde\xad\xbe\xef" * 2
    p.write_bytes(bytes(data))
    got = read_lines(p)
    assert recs[20:] == got[-20:]  # the second session's member is intact
    first = got[:-20]
    assert first == recs[: len(first)] and len(first) >= 3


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
