"""Build the first run's shipped artefacts (issue 33; docs/benchmarks.md, "First run").

    PYTHONPATH=. python benchmarks/build_shipped.py [--out harness/resources/openloop]

For the default synthetic population (generated if needed), the shipped outcome model and the
paper's 6,924 keyframes (seed 0) it computes, from scratch and with no cache:

* the outcome model's outputs on every recorded frame -> ``OUT/recorded/`` (float32, byte
  planes, zlib; :mod:`harness.norms.recorded_store`), and those of the demo's data set
  (``cassettes/demo/data``);
* the reference agents' results (``harness run --models none --references all`` in temporary
  user directories, shipped results not read) -> ``OUT/reference-results/<key>/*.jsonl.gz``
  and its ``manifest.json`` (sha256 per file; :mod:`harness.openloop.refcache`).

Run it when the population's generator, the outcome model or
:data:`harness.openloop.rollout.SCORING_VERSION` changes
(``tests/openloop/test_shipped_results.py`` says so); it prints the files and their sizes.
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def build_recorded(out: Path, dataset, model) -> Path:
    from harness.norms.metrics import RecordedOutcomes
    from harness.norms.recorded_store import write_shipped

    rec = RecordedOutcomes(dataset, model, cache_dir=None, shipped=None)  # every row computed
    return write_shipped(rec.probs, rec.key, out / "recorded")


def build_references(out: Path, probs_file: Path, key: str) -> list[Path]:
    import harness
    from harness.norms.recorded_store import _manifest, _unpack
    from harness.openloop import refcache

    dest = out / "reference-results"
    with tempfile.TemporaryDirectory(prefix="build-shipped-") as tmp:
        cache = Path(tmp) / "cache"
        os.environ["HARNESS_CACHE_DIR"] = str(cache)
        os.environ["HARNESS_RUNS_DIR"] = str(Path(tmp) / "runs")
        entry = _manifest(probs_file.parent)[key]
        probs = _unpack(probs_file.read_bytes(), tuple(entry["shape"]))
        (cache / "outcomes").mkdir(parents=True)
        import numpy as np

        np.savez(cache / "outcomes" / f"{key}.npz", probs=probs)  # the rows just computed
        saved, refcache.SHIPPED_DIR = refcache.SHIPPED_DIR, None
        try:
            harness.run(harness.RunConfig(models="none", references="all"))
        finally:
            refcache.SHIPPED_DIR = saved
        written = []
        if dest.exists():
            shutil.rmtree(dest)
        files = {}
        for src in sorted((cache / "reference-results").rglob("*.jsonl")):
            if src.name.startswith("human-"):
                continue  # scored from the recorded frames' outputs: no simulation to save
            rel = f"{src.parent.name}/{src.name}.gz"
            target = dest / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            lines = [json.loads(x) for x in src.read_text().splitlines() if x.strip()]
            for line in lines:  # the run directory's lines are encoded again on first use
                line.pop("result_lines", None)
                line.pop("decision_lines", None)
                line.pop("line_format", None)
            text = "".join(json.dumps(x, separators=(",", ":")) + "\n" for x in lines)
            blob = gzip.compress(text.encode(), compresslevel=9, mtime=0)
            target.write_bytes(blob)
            files[rel] = hashlib.sha256(blob).hexdigest()
            written.append(target)
        (dest / refcache.MANIFEST).write_text(json.dumps({"files": files}, indent=1,
                                                         sort_keys=True) + "\n")
    return written


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=REPO / "harness" / "resources" / "openloop")
    a = ap.parse_args()
    from harness.data.io import load_dataset
    from harness.norms.outcome_model import load_outcome_model
    from harness.openloop import session
    from harness.openloop.runtime import set_torch_threads

    set_torch_threads(1)  # one thread per process; the rows are spread over processes
    t0 = time.monotonic()
    dataset = load_dataset(session.ensure_default_data())
    model = load_outcome_model()
    model.workers = os.cpu_count() or 1
    probs_file = build_recorded(a.out, dataset, model)
    key = probs_file.name.split(".")[0]
    refs = build_references(a.out, probs_file, key)
    # the shipped demo's data set (cassettes/demo: the README's replay, many tests)
    demo = build_recorded(a.out, load_dataset(REPO / "cassettes" / "demo" / "data"), model)
    for f in [probs_file, demo, *refs]:
        print(f"{f.relative_to(a.out)}: {f.stat().st_size / 1e6:.2f} MB")
    total = sum(f.stat().st_size for f in [probs_file, demo, *refs])
    print(f"{total / 1e6:.2f} MB in all, built in {time.monotonic() - t0:.0f} s")


if __name__ == "__main__":
    main()
