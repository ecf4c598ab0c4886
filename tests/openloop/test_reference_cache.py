"""The reference-results cache and the run directory's fast paths (issue 16): a warm run
writes the same bytes as a fresh play, and its in-memory records are what a re-read gives."""

from __future__ import annotations

import json

import pytest
from openloop_helpers import heuristic_predict, make_data, synthetic_keyframes, toy_manifest

from harness.openloop.executors import InProcessExecutor, execute
from harness.openloop.ledger import Ledger
from harness.openloop.refcache import ReferenceCache
from harness.openloop.rundir import RunDir, _lines, read_run, row
from harness.openloop.work import PlayerSpec


def _play(data, kfs, path, cache):
    """Play human and hold into a fresh run directory; (units played, records())."""
    rd = RunDir(path, toy_manifest(data))
    refs = ["human", "hold"]
    ledger = Ledger(rd, kfs, references=refs,
                    reference_cache=None if cache is None else ReferenceCache(cache, "k"))
    units = ledger.units()
    execute(InProcessExecutor(), PlayerSpec(data, None, refs, predictor=heuristic_predict),
            ledger, chunks_in_flight=1)
    rd.close()
    return units, rd.records()


def _files(path):
    return [(path / f).read_bytes() for f in ("results.jsonl", "decisions.jsonl")]


def test_lines_are_json_dumps_per_record():
    tricky = [{"agent": 'a},{"agent":x', "v": 1.5, "n": None, "f": float("nan")},
              {"agent": "b", "v": float("inf"), "n": "\u00e9\"\n", "f": 2}]
    nested = [{"agent": "a", "x": [{"agent": 1}, {"agent": 2}]}, {"agent": "b"}]
    for rows in (tricky, nested, [{}], []):
        assert _lines(rows) == "".join(json.dumps(r, separators=(",", ":"), allow_nan=True)
                                       + "\n" for r in rows)


def test_warm_run_writes_the_bytes_of_a_fresh_play(tmp_path):
    data = make_data()
    kfs = synthetic_keyframes(data, 14)
    cache = tmp_path / "cache"
    cold_units, cold = _play(data, kfs, tmp_path / "cold", cache)
    warm_units, warm = _play(data, kfs, tmp_path / "warm", cache)
    _, plain = _play(data, kfs, tmp_path / "plain", None)
    assert cold_units and not warm_units  # the warm run played nothing: all from the cache
    (key,) = [p.name for p in cache.iterdir()]
    loaded = ReferenceCache(cache, key).load("human")
    assert all(c.result_line is not None and None not in c.decision_lines
               for c in loaded.values())  # committed from the stored lines, not re-encoded
    assert _files(tmp_path / "warm") == _files(tmp_path / "cold") == _files(tmp_path / "plain")
    for rec in (cold, warm):  # in memory = read back
        again = read_run(rec.path)
        assert rec.results == again.results and rec.decisions == again.decisions
        assert rec.manifest == again.manifest
    assert len(warm.results) == 2 * len(kfs) and warm.decisions


def test_older_cache_layout_is_read(tmp_path):
    data = make_data()
    kfs = synthetic_keyframes(data, 14)
    cache = tmp_path / "cache"
    _, cold = _play(data, kfs, tmp_path / "cold", cache)
    (key,) = [p.name for p in cache.iterdir()]
    # rewrite human's cache in the older layout (one keyframe per line)
    path = ReferenceCache(cache, key)._path("human")
    decs = [d for d in cold.decisions if d.agent == "human"]
    with open(path, "w") as f:
        for r in (r for r in cold.results if r.agent == "human"):
            line = {"result": {**row(r), "chunk": None},
                    "decisions": [{**row(d), "chunk": None} for d in decs
                                  if d.keyframe_id == r.keyframe_id]}
            f.write(json.dumps(line) + "\n")
    loaded = ReferenceCache(cache, key).load("human")
    assert len(loaded) == len(kfs)
    assert all(c.result_line is None for c in loaded.values())
    warm_units, _ = _play(data, kfs, tmp_path / "warm", cache)
    assert not warm_units
    assert _files(tmp_path / "warm") == _files(tmp_path / "cold")


def test_truncated_cache_line_is_dropped(tmp_path):
    data = make_data()
    kfs = synthetic_keyframes(data, 14)
    cache = tmp_path / "cache"
    _play(data, kfs, cache=cache, path=tmp_path / "cold")
    (key,) = [p.name for p in cache.iterdir()]
    path = ReferenceCache(cache, key)._path("hold")
    path.write_text(path.read_text()[:-40])  # a kill mid-write
    with pytest.warns(UserWarning, match="truncated"):
        assert ReferenceCache(cache, key).load("hold") == {}
    with pytest.warns(UserWarning, match="truncated"):  # skipped on reading, cut on appending
        units, _ = _play(data, kfs, tmp_path / "warm", cache)
    assert [u.agent for u in units] == ["hold"]  # replayed, then the same bytes
    assert _files(tmp_path / "warm") == _files(tmp_path / "cold")


def test_resumed_directory_records_are_read_back(tmp_path):
    data = make_data()
    kfs = synthetic_keyframes(data, 14)
    _play(data, kfs[:8], tmp_path / "run", None)
    rd = RunDir(tmp_path / "run", toy_manifest(data))  # resumed: the first part is on disk
    ledger = Ledger(rd, kfs, references=["hold"])
    execute(InProcessExecutor(), PlayerSpec(data, None, ["hold"], predictor=heuristic_predict),
            ledger, chunks_in_flight=1)
    rd.close()
    rec, again = rd.records(), read_run(tmp_path / "run")
    assert rec.results == again.results and rec.decisions == again.decisions
    assert {x.agent for x in rec.results} == {"human", "hold"}
    assert sum(x.agent == "hold" for x in rec.results) == len(kfs)
