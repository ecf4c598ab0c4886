"""``harness run --shard K/N``: a deterministic partition of the work; shards combine (by
``harness leaderboard DIR...`` or ``harness merge``) into the results of one unsharded run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from harness.api import run
from harness.openloop import shards
from harness.openloop.config import ConfigError, make_config
from harness.openloop.merge import merge_run_dirs
from harness.openloop.rundir import RunDirError, read_run
from harness.openloop.shards import parse_shard, shard_keyframes

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "cassettes" / "demo"


def _kfs(n):
    return [{"keyframe_id": f"k{i}"} for i in range(n)]


@pytest.mark.parametrize("n", [1, 2, 3, 7])
def test_shards_partition_every_agents_keyframes(n):
    kfs = _kfs(1000)
    for agent in ("human", "hold", "gpt-5.4-mini/hsn", "mock-cautious/base"):
        parts = [shard_keyframes(agent, kfs, (k, n)) for k in range(1, n + 1)]
        ids = [k["keyframe_id"] for p in parts for k in p]
        assert sorted(ids) == sorted(k["keyframe_id"] for k in kfs)  # a partition
        sizes = [len(p) for p in parts]
        assert max(sizes) - min(sizes) <= shards.SHARD_CHUNK  # about 1/N each
        for p in parts:  # in the run's order, whole chunks
            pos = [int(k["keyframe_id"][1:]) for k in p]
            assert pos == sorted(pos)
    # the split depends on the agent's name and N only
    assert shard_keyframes("hold", kfs, (2, 3)) == shard_keyframes("hold", list(kfs), (2, 3))


def test_shard_option_is_checked():
    assert parse_shard(" 2/ 5") == (2, 5)
    for bad in ("0/3", "4/3", "3", "a/b", "1/0"):
        with pytest.raises(ValueError, match="--shard"):
            parse_shard(bad)
    with pytest.raises(ConfigError, match="--shard"):
        make_config({"shard": "5/4"})
    with pytest.raises(ConfigError, match="--backend ray"):
        make_config({"address": "auto"})
    assert make_config({"shard": "1/2"}).shard_spec() == (1, 2)


pytestmark_demo = pytest.mark.skipif(not (DEMO / "keyframes.csv").exists(), reason="no demo")


def _run(tmp_path, name, **kw):
    out = run(models="mock-assertive", strategies="hsn", references="human,hold", offline=True,
              data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv",
              run_dir=tmp_path / name, quiet=True, **kw)
    assert out.exit_code == 0, out.messages
    return out.run_dir


def _results(rec):
    return sorted((r.agent, r.keyframe_id, r.collision_probability,
                   r.first_passage_probability, r.outcome) for r in rec.results)


def _decisions(rec):
    return sorted((d.agent, d.keyframe_id, d.decision_index, d.target_speed, d.agent_class,
                   d.raw_answer) for d in rec.decisions)


def _board(dirs):
    res = CliRunner().invoke(__import__("harness.cli", fromlist=["app"]).app,
                             ["leaderboard", *map(str, dirs), "--format", "json",
                              "--n-resamples", "500"])
    assert res.exit_code == 0, res.output
    lb = json.loads(res.output)
    for k in ("run_info", "dataset"):  # name the directories
        lb.pop(k)
    return lb


@pytestmark_demo
def test_shards_combine_into_the_unsharded_run(tmp_path, monkeypatch):
    monkeypatch.setattr(shards, "SHARD_CHUNK", 16)  # 48 keyframes: three chunks per agent
    whole = _run(tmp_path, "whole", workers=1)
    parts = [_run(tmp_path, f"s{k}", shard=f"{k}/3", workers=1 + k % 2) for k in (1, 2, 3)]
    recs = [read_run(p) for p in parts]
    assert all(r.manifest.shard == f"{k}/3" for k, r in zip((1, 2, 3), recs, strict=True))
    sizes = [len(r.results) for r in recs]
    assert all(0 < s < len(read_run(whole).results) for s in sizes)  # each plays a part
    merged_results = sorted(x for r in recs for x in _results(r))
    assert merged_results == _results(read_run(whole))
    assert sorted(x for r in recs for x in _decisions(r)) == _decisions(read_run(whole))
    # harness leaderboard over the shards = over the unsharded run
    assert _board(parts) == _board([whole])
    # harness merge: one run directory with the unsharded run's records
    out, notes = merge_run_dirs(parts, tmp_path / "merged")
    assert notes == []
    assert _results(read_run(out)) == _results(read_run(whole))
    assert _board([out]) == _board([whole])
    # an incomplete shard set is refused unless asked for (issue 26), then noted
    with pytest.raises(RunDirError, match=r"shards 3/3 missing.*--allow-incomplete"):
        merge_run_dirs(parts[:2], tmp_path / "partial")
    assert not (tmp_path / "partial").exists()
    _, notes = merge_run_dirs(parts[:2], tmp_path / "partial", allow_incomplete=True)
    assert notes and "3/3" in notes[0]
    with pytest.raises(RunDirError, match="not empty"):
        merge_run_dirs(parts, tmp_path / "merged")
    with pytest.raises(RunDirError, match="given twice"):  # never with --allow-incomplete
        merge_run_dirs([parts[0], parts[0], parts[1]], tmp_path / "twice",
                       allow_incomplete=True)
    # a shard's directory never resumes as another shard or as the whole run
    with pytest.raises(RunDirError, match="shard differs"):
        run(models="mock-assertive", strategies="hsn", references="human,hold",
            offline=True, data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv",
            run_dir=parts[0], quiet=True, shard="2/3")


def _cli(*args):
    from harness.cli import app

    res = CliRunner().invoke(app, [str(a) for a in args])
    return res.exit_code, res.output


@pytestmark_demo
def test_cli_shards_merge_into_the_unsharded_leaderboard(tmp_path, monkeypatch):
    """The command-line path: ``harness run --shard 1/2`` and ``2/2``, ``harness merge``,
    ``harness leaderboard`` of the merged directory = that of one unsharded run."""
    monkeypatch.setattr(shards, "SHARD_CHUNK", 16)  # 48 keyframes: three chunks per agent
    common = ["run", "--models", "mock-assertive", "--strategies", "hsn", "--references",
              "human,hold", "--offline", "--data", DEMO / "data", "--keyframes-file",
              DEMO / "keyframes.csv", "--quiet", "--workers", "1"]
    code, out = _cli(*common, "--run-dir", tmp_path / "whole")
    assert code == 0, out
    for k in (1, 2):
        code, out = _cli(*common, "--shard", f"{k}/2", "--run-dir", tmp_path / f"s{k}")
        assert code == 0, out
    halves = [read_run(tmp_path / f"s{k}") for k in (1, 2)]
    assert all(0 < len(h.results) < len(read_run(tmp_path / "whole").results) for h in halves)
    code, out = _cli("merge", tmp_path / "s1", tmp_path / "s2", "--out", tmp_path / "merged")
    assert code == 0, out
    assert "merged 2 run directories" in out and "note:" not in out
    assert _results(read_run(tmp_path / "merged")) == _results(read_run(tmp_path / "whole"))
    assert _board([tmp_path / "merged"]) == _board([tmp_path / "whole"])
    # a missing shard is refused in one line naming it, merged with --allow-incomplete;
    # an existing output directory is refused in one line
    code, out = _cli("merge", tmp_path / "s1", "--out", tmp_path / "half")
    assert code == 2 and "2/2 missing" in out and "--allow-incomplete" in out
    code, out = _cli("merge", tmp_path / "s1", "--out", tmp_path / "half", "--allow-incomplete")
    assert code == 0 and "note:" in out and "2/2" in out
    code, out = _cli("merge", tmp_path / "s1", tmp_path / "s2", "--out", tmp_path / "merged")
    assert code == 2 and "not empty" in out and "Traceback" not in out


def test_shard_sets_of_different_splits_or_keyframes_are_refused():
    """Issue 26: shards 1/2 + 2/3 are no partition of one run; nor are shards of other
    keyframes (the manifests' identities differ)."""
    from pathlib import Path

    from harness.openloop.manifest import RunManifest
    from harness.openloop.merge import _conditions, shard_problems
    from harness.openloop.rundir import RunRecords

    def rec(shard, kf="k1"):
        m = RunManifest(data_hash="d", keyframes_file=kf, shard=shard)
        return RunRecords(Path(f"/runs/{shard}-{kf}"), m, [], [], [])

    (why,) = shard_problems([rec("1/2"), rec("2/3")])
    assert "different splits" in why
    assert shard_problems([rec("1/2"), rec("2/2")]) == []
    assert "missing" in shard_problems([rec("1/3"), rec("3/3")])[0]
    with pytest.raises(RunDirError, match="keyframes_file differs"):
        _conditions([rec("1/2", "k1"), rec("2/2", "k2")])
