"""``harness distill train --out``: one writer (issue 26); a rerun that finds the same student
says so and trains nothing, another student or another command's output is refused."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from harness.cli import app
from harness.data import random_policy_dataset
from harness.distill import dataset_from_data


def _train(ds, out, *extra):
    return CliRunner().invoke(app, ["distill", "train", str(ds), "--out", str(out),
                                    "--epochs", "1", "--threads", "1", *extra])


def test_distill_train_out_complete_or_foreign(tmp_path):
    ds = dataset_from_data(random_policy_dataset(12, seed=5), "all").save(tmp_path / "ds")
    out = tmp_path / "student"
    first = _train(ds, out)
    assert first.exit_code == 0, first.output
    meta = json.loads((out / "metadata.json").read_text())
    weights = (out / "weights.npz").read_bytes()
    again = _train(ds, out)
    assert again.exit_code == 0, again.output
    said = "".join(again.output.split())  # rich wraps long lines (a long path mid-word too)
    assert "".join(f"{out}: complete: holds this student already (model "
                   f"{meta['hashes']['model'][:12]})".split()) in said
    assert (out / "weights.npz").read_bytes() == weights
    other = _train(ds, out, "--seed", "7")
    assert other.exit_code == 2
    assert "holds another student (seed 42 (asked 7))" in other.stderr
    assert (out / "weights.npz").read_bytes() == weights  # nothing overwritten
    tdir = tmp_path / "t"
    r = CliRunner().invoke(app, ["tournament", "hold", "--games", "2", "--out", str(tdir),
                                 "--quiet"])
    assert r.exit_code == 0, r.output
    foreign = _train(ds, tdir)
    assert foreign.exit_code == 2 and "another command's output" in foreign.stderr
    assert not (tdir / "weights.npz").exists()
