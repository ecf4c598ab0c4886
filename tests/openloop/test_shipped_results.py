"""The first run's shipped artefacts (issue 33): the default population's recorded-frame
outputs and reference results, checked against a fresh computation of a random sample.

These tests guard :data:`harness.openloop.rollout.SCORING_VERSION`: a change to the scoring
code (rollout, episode loop, reference policies, the outcome model's inference) that alters a
result without bumping it fails here, and so does a new population generator, outcome model or
version without rebuilt artefacts (``python benchmarks/build_shipped.py``)."""

from __future__ import annotations

import csv
import gzip
import json
import os
import shutil

import numpy as np
import pytest

from harness.norms import recorded_store
from harness.openloop import refcache

REBUILD = "rebuild them with `PYTHONPATH=. python benchmarks/build_shipped.py`"
SIMULATED = ("hold", "robot-aggressive", "robot-neutral", "robot-yielding")


@pytest.fixture(scope="module")
def default():
    """The default population (generated once for the module), the shipped model and the
    run plan's identity and reference entries."""
    import harness
    from harness.data.io import load_dataset
    from harness.norms.outcome_model import load_outcome_model
    from harness.openloop import session
    from harness.openloop.identity import reference_key

    ds = load_dataset(session.ensure_default_data())
    model = load_outcome_model()
    p = harness.plan(harness.RunConfig(models="none", references="all", keyframes=8))
    try:
        return {"dataset": ds, "model": model, "key": reference_key(p.identity),
                "names": {r: f"{r}-{p.entries[r]['identity']}" for r in p.references},
                "plan_probs": p.data.probs}
    finally:
        p.close()


def _seed() -> int:
    return int.from_bytes(os.urandom(4), "little")


def test_the_default_population_is_shipped(default):
    key = recorded_store.outcomes_key(default["dataset"].content_hash(), default["model"].hash)
    assert recorded_store.is_shipped(key), f"no shipped recorded-frame outputs for {key}; {REBUILD}"
    for r in SIMULATED:
        assert refcache.shipped_sha256(refcache.SHIPPED_DIR, default["key"],
                                       default["names"][r]), \
            f"no shipped results of {r} for key {default['key']}; {REBUILD}"


def test_shipped_recorded_outputs_agree_with_a_fresh_computation(default):
    ds, model = default["dataset"], default["model"]
    key = recorded_store.outcomes_key(ds.content_hash(), model.hash)
    probs = recorded_store.read_shipped(key, int(ds.offsets[-1]))
    assert probs is not None, REBUILD
    assert probs.dtype == np.float32  # exact storage, no float16
    np.testing.assert_array_equal(default["plan_probs"], probs)  # what a run uses
    seed = _seed()
    rng = np.random.default_rng(seed)
    rows = np.sort(rng.choice(probs.shape[0], 300, replace=False))
    fresh = model.predict_states(ds.states(), ds.offsets, rows=rows, workers=1)
    err = np.abs(fresh - probs[rows]).max()
    assert err <= recorded_store.SAMPLE_ATOL, f"seed {seed}: max difference {err}; {REBUILD}"


def test_a_damaged_or_disagreeing_shipped_array_is_not_used(tmp_path, default):
    from harness.data.dataset import Dataset  # noqa: F401 - the subset below is a Dataset
    from harness.norms.metrics import RecordedOutcomes

    ds = default["dataset"].subset(np.arange(3))
    model = default["model"]
    truth = RecordedOutcomes(ds, model, None, shipped=None).probs
    key = recorded_store.outcomes_key(ds.content_hash(), model.hash)
    root = tmp_path / "shipped"
    recorded_store.write_shipped(truth, key, root)
    got = RecordedOutcomes(ds, model, tmp_path / "c1", shipped=root)
    np.testing.assert_array_equal(got.probs, truth)
    assert (tmp_path / "c1" / f"{key}.npz").is_file()  # taken into the user cache
    wrong = truth.copy()
    wrong[5] = [0.2, 0.3, 0.5]  # a disagreeing row: the recomputed sample must catch it
    recorded_store.write_shipped(wrong, key, root)
    assert recorded_store.read_shipped(key, len(truth), root) is not None
    assert recorded_store.verify_sample(model, ds.states(), ds.offsets, wrong,
                                        rows=len(truth)) > recorded_store.SAMPLE_ATOL
    blob = bytearray((root / f"{key}.f32.z").read_bytes())
    recorded_store.write_shipped(truth, key, root)
    blob = bytearray((root / f"{key}.f32.z").read_bytes())
    blob[-8] ^= 0xFF  # damaged bytes: refused by the sha256 (or the decompressor)
    (root / f"{key}.f32.z").write_bytes(bytes(blob))
    assert recorded_store.read_shipped(key, len(truth), root) is None
    np.testing.assert_array_equal(RecordedOutcomes(ds, model, tmp_path / "c2",
                                                   shipped=root).probs, truth)


def _sample(default, name: str, n: int, seed: int):
    lines = refcache.read_shipped(refcache.SHIPPED_DIR, default["key"], default["names"][name])
    cached = refcache.parse_lines(lines)
    assert len(cached) >= 6924, f"{name}: {len(cached)} shipped keyframes; {REBUILD}"
    ids = sorted(cached)
    rng = np.random.default_rng(seed)
    return {k: cached[k] for k in rng.choice(ids, n, replace=False)}


def test_shipped_reference_results_agree_with_a_fresh_play(tmp_path, monkeypatch, default):
    """A random sample of every simulated reference agent's shipped keyframes, played from
    scratch by ``harness.run`` with no shipped results and an empty cache."""
    import harness
    from harness.openloop.rundir import read_jsonl

    seed = _seed()
    samples = {r: _sample(default, r, 6, seed + i) for i, r in enumerate(SIMULATED)}
    kf = tmp_path / "keyframes.csv"
    with kf.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["game_id", "frame", "role", "kind", "keyframe_id"])
        for s in samples.values():
            for c in s.values():
                r = c.result
                w.writerow([r.game_id, r.frame, r.role, r.kind, r.keyframe_id])
    monkeypatch.setattr(refcache, "SHIPPED_DIR", None)
    shutil.rmtree(tmp_path / "cache", ignore_errors=True)
    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "cache"))
    out = harness.run(harness.RunConfig(models="none", references=",".join(SIMULATED),
                                        keyframes_file=kf, run_dir=tmp_path / "run"))
    results = {(d["agent"], d["keyframe_id"]): d for d in read_jsonl(out.run_dir / "results.jsonl")}
    decisions: dict = {}
    for d in read_jsonl(out.run_dir / "decisions.jsonl"):
        decisions.setdefault((d["agent"], d["keyframe_id"]), []).append(d)
    for name, sample in samples.items():
        for k, c in sample.items():
            got = results[(name, k)]
            want = c.result
            msg = f"seed {seed}: {name} at {k}; bump SCORING_VERSION and {REBUILD}"
            for f in ("collision_probability", "first_passage_probability"):
                assert got[f] == pytest.approx(getattr(want, f), abs=1e-6), msg
            assert got["outcome"] == want.outcome, msg
            mine = sorted(decisions.get((name, k), []), key=lambda d: d["decision_index"])
            assert [(d["decision_index"], d["agent_class"], d["human_class"])
                    for d in mine] == [(d.decision_index, d.agent_class, d.human_class)
                                       for d in sorted(c.decisions,
                                                       key=lambda d: d.decision_index)], msg
            assert [d["current_speed"] for d in mine] == pytest.approx(
                [d.current_speed for d in sorted(c.decisions, key=lambda d: d.decision_index)],
                abs=1e-9), msg


def test_a_damaged_shipped_results_file_is_not_read(tmp_path, default):
    name = default["names"]["hold"]
    src = refcache.SHIPPED_DIR / default["key"] / f"{refcache.safe_name(name)}.jsonl.gz"
    root = tmp_path / "shipped"
    (root / default["key"]).mkdir(parents=True)
    shutil.copy(refcache.SHIPPED_DIR / refcache.MANIFEST, root / refcache.MANIFEST)
    text = gzip.decompress(src.read_bytes()).decode()
    (root / default["key"] / src.name).write_bytes(
        gzip.compress(text.replace('"hold"', '"HOLD"', 1).encode(), mtime=0))
    assert refcache.read_shipped(root, default["key"], name) == []
    shutil.copy(src, root / default["key"] / src.name)
    assert len(refcache.read_shipped(root, default["key"], name)) > 0
    cache = refcache.ReferenceCache(tmp_path / "user", default["key"], shipped=root)
    first = cache.load(name)
    assert len(first) >= 6924 and all(c.result_line for c in first.values())
    # taken into the user cache once: a second load reads only the user's file
    assert json.loads((tmp_path / "user" / default["key"] /
                       f"{refcache.safe_name(name)}.jsonl").read_text().splitlines()[0])
    assert cache.load(name).keys() == first.keys()
