"""Damaged and foreign cassettes (issue 26 item 2): a corrupted record is found by its checksum,
named (file, record, offset) and costs at most its restart group; a damaged or foreign cassette
is refused before any live call, offline too; `harness cassettes repair` says what it kept and
what it dropped, and a resumed run then pays only for those."""

from __future__ import annotations

import asyncio
import gzip
import json
import random
from pathlib import Path

import pytest
from provider_helpers import cassette_file, make_prompt, make_registry
from typer.testing import CliRunner

from harness.cli import app
from harness.providers.cassette import read_cassette
from harness.providers.cassette_repair import check_cassette, repair_cassette
from harness.providers.errors import CassetteDamagedError, ProviderFatalError
from harness.providers.gzscan import RESTART_EVERY, is_framed, scan, unframe

M = "mock-assertive"
REPO = Path(__file__).resolve().parents[2]
N = 60


def run(coro):
    return asyncio.run(coro)


def _record(server, make_client, n=N):
    c = make_client(make_registry(server.base_url))

    async def go():
        return await asyncio.gather(*(c.complete(M, make_prompt(i), meta={"decision_index": i})
                                      for i in range(n)))

    out = run(go())
    c.close()
    assert all(o.source == "live" for o in out) and server.stats.requests == n
    return [o.text for o in out]


def _flip(path: Path, at: float) -> int:
    b = bytearray(path.read_bytes())
    i = int(len(b) * at)
    b[i] ^= 0x20
    path.write_bytes(bytes(b))
    return i


def test_a_flipped_byte_is_refused_before_any_call_named_and_repaired(server, make_client,
                                                                     tmp_path):
    texts = _record(server, make_client)
    path = cassette_file(tmp_path)
    at = _flip(path, 0.3)
    for offline in (False, True):
        c = make_client(make_registry(server.base_url), offline=offline)
        with pytest.raises(CassetteDamagedError) as e:
            run(c.complete(M, make_prompt(0), meta={}))
        assert isinstance(e.value, ProviderFatalError)  # stops the model, never a skip
        msg = str(e.value)
        assert str(path) in msg and "record" in msg and "offset" in msg and "\n" not in msg
        assert "harness cassettes repair" in msg
        (d,) = e.value.damage
        assert d.offset <= at and 1 <= d.lost <= RESTART_EVERY + 1
    assert server.stats.requests == N  # nothing was paid again

    report = repair_cassette(path)
    assert report.backup is not None and report.backup.exists()  # the original is kept
    assert report.kept == N - report.lost and 1 <= report.lost <= RESTART_EVERY + 1
    assert "dropped: record" in "\n".join(report.lines())
    c = make_client(make_registry(server.base_url), use_cache=False)  # the cassette alone
    again = [run(c.complete(M, make_prompt(i), meta={})) for i in range(N)]
    assert [o.text for o in again] == texts  # the fake server is deterministic
    assert sum(o.source == "live" for o in again) == report.lost  # only the dropped are paid
    assert server.stats.requests == N + report.lost


def test_a_foreign_cassette_lets_no_call_out(server, make_client, tmp_path):
    path = cassette_file(tmp_path)
    path.parent.mkdir(parents=True)
    path.write_bytes(random.Random(0).randbytes(100_000))
    c = make_client(make_registry(server.base_url), use_cache=False)

    async def go():  # 64 calls at once: every one refused, none sent
        return await asyncio.gather(*(c.complete(M, make_prompt(i), meta={}) for i in range(64)),
                                    return_exceptions=True)

    out = run(go())
    assert all(isinstance(o, CassetteDamagedError) for o in out)
    assert "not a cassette" in str(out[0]) and server.stats.requests == 0


def test_a_gzip_file_of_something_else_is_refused(server, make_client, tmp_path):
    path = cassette_file(tmp_path)
    path.parent.mkdir(parents=True)
    path.write_bytes(gzip.compress(b"hello\nworld\n"))
    with pytest.raises(CassetteDamagedError):
        run(make_client(make_registry(server.base_url)).complete(M, make_prompt(), meta={}))
    assert server.stats.requests == 0


def test_a_torn_tail_is_an_interrupted_write_not_damage(server, make_client, tmp_path):
    _record(server, make_client, 10)
    path = cassette_file(tmp_path)
    raw = path.read_bytes()
    path.write_bytes(raw[:-30])  # the last record torn by a kill
    recs = read_cassette(path)  # warned about, not refused
    assert len(recs) == 9
    assert not check_cassette(path).dropped or all(d.tail for d in check_cassette(path).dropped)


def test_every_flipped_bit_costs_at_most_a_restart_group_and_never_passes_garbage(tmp_path):
    """Exhaustive over the bytes of a two-session log: whatever byte is flipped, the records
    read are a subsequence of those written (a checksum never lets a garbled one through) and
    at most RESTART_EVERY + 1 are lost (a restart point's own marker damaged: its group and
    the record before)."""
    from harness.providers.gzlog import GzipLogWriter

    p = tmp_path / "m.jsonl.gz"
    recs = [json.dumps({"key": f"k{i}", "text": "frame " * (5 + i % 17)}).encode()
            for i in range(50)]
    for a, b in ((0, 35), (35, 50)):
        w = GzipLogWriter(p)
        for r in recs[a:b]:
            w.append(r)
        w.close()
    raw = p.read_bytes()
    assert scan(raw).lines == recs and not scan(raw).damage
    worst = 0
    for i in range(len(raw)):
        for bit in (0x01, 0x10, 0x80):
            b = bytearray(raw)
            b[i] ^= bit
            got = scan(bytes(b)).lines
            assert got == [r for r in recs if r in set(got)] and set(got) <= set(recs), (i, bit)
            worst = max(worst, len(recs) - len(got))
    assert 1 <= worst <= RESTART_EVERY + 1


def test_shipped_cassettes_are_framed_and_sound():
    """The shipped cassettes were converted to the checksummed format (same records: the demo
    replay test checks their answers)."""
    for m in ("mock-assertive", "mock-cautious"):
        p = REPO / "cassettes" / f"{m}.jsonl.gz"
        raw = p.read_bytes()
        found = scan(raw)
        assert is_framed(raw, 0) and not found.damage
        assert all(mm.framed == len(mm.lines) for mm in found.members) and found.lines
        first = gzip.decompress(raw).split(b"\n", 1)[0]  # gzip itself still reads it
        assert unframe(first)[1] is True and json.loads(first)["key"]


def test_cassettes_check_and_repair_commands(server, make_client, tmp_path):
    _record(server, make_client, 40)
    path = cassette_file(tmp_path)
    cli = CliRunner()
    ok = cli.invoke(app, ["cassettes", "check", str(path.parent)])
    assert ok.exit_code == 0 and "40 record(s) sound" in ok.output, ok.output
    _flip(path, 0.5)
    bad = cli.invoke(app, ["cassettes", "check", str(path)])
    assert bad.exit_code == 1 and "dropped: record" in bad.output
    fixed = cli.invoke(app, ["cassettes", "repair", str(path)])
    assert fixed.exit_code == 0 and "kept" in fixed.output and "dropped: record" in fixed.output
    assert ".damaged" in fixed.output
    again = cli.invoke(app, ["cassettes", "repair", str(path)])
    assert again.exit_code == 0 and "nothing to repair" in again.output
    missing = cli.invoke(app, ["cassettes", "check", str(tmp_path / "nope.jsonl.gz")])
    assert missing.exit_code == 2 and "no such cassette" in missing.output


def test_a_plain_cassette_with_a_bad_line_in_the_middle_is_refused_and_repaired(tmp_path):
    plain = tmp_path / "m.jsonl"
    recs = [json.dumps({"key": f"k{i}", "response": str(i)}) for i in range(5)]
    plain.write_text("\n".join(recs[:2] + ["{not json"] + recs[2:]) + "\n")
    with pytest.raises(CassetteDamagedError) as e:
        read_cassette(plain)
    assert f"{plain}:3" in str(e.value)
    report = repair_cassette(plain)
    assert report.plain_dropped == [3] and report.kept == 5
    assert [r["key"] for r in read_cassette(tmp_path / "m.jsonl.gz")] == [f"k{i}" for i in range(5)]
    assert not plain.exists() and (tmp_path / "m.jsonl.damaged").exists()  # nothing deleted


def test_damage_in_the_last_restart_group_is_no_torn_tail(tmp_path):
    """A flipped byte a few records before the end is a corruption (refused), not the torn
    write of the last record (which a writer cuts silently)."""
    from harness.providers.gzlog import GzipLogDamaged, GzipLogWriter, read_lines

    p = tmp_path / "m.jsonl.gz"
    recs = [json.dumps({"key": f"k{i}", "text": "frame " * (5 + i % 7)}).encode() for i in range(40)]
    w = GzipLogWriter(p)
    for r in recs:
        w.append(r)
    w.close()
    b = bytearray(p.read_bytes())
    b[int(len(b) * 0.93)] ^= 0x04  # within the last restart group, records after it
    p.write_bytes(bytes(b))
    with pytest.raises(GzipLogDamaged):
        read_lines(p)
    with pytest.raises(OSError):
        GzipLogWriter(p).append(b'{"key": "x"}')  # nor is it cut away by the next writer
