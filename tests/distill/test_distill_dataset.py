"""The one data-set format of from-run and from-data: round trip, mixing, clear errors."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from harness.data import random_policy_dataset
from harness.distill import (
    DistillDataError,
    DistillDataset,
    dataset_from_data,
    load_distill_dataset,
    load_distill_datasets,
)


@pytest.fixture(scope="module")
def dd():
    return dataset_from_data(random_policy_dataset(30, seed=4), "all")


def test_round_trip_is_exact_and_the_csv_is_readable(dd, tmp_path):
    dd.save(tmp_path / "d")
    back = load_distill_dataset(tmp_path / "d")
    assert back.content_hash() == dd.content_hash()
    for name in ("windows", "frames", "role_is_veh", "current_speed", "target_speed",
                 "decision_index"):
        assert np.array_equal(getattr(back, name), getattr(dd, name)), name
    assert back.meta["n_decisions"] == len(dd) and back.meta["source"] == "data"
    rows = list(csv.DictReader((tmp_path / "d" / "decisions.csv").open()))
    label, r = dd.targets()
    assert [x["label"] for x in rows] == [("con", "acc", "dec")[i] for i in label]
    assert [x["keyframe_id"] for x in rows] == dd.keyframe_id.tolist()
    np.testing.assert_allclose([float(x["residual"]) for x in rows], r, rtol=1e-5, atol=1e-9)


def test_mixing_concatenates_and_keeps_the_sources(dd, tmp_path):
    other = dataset_from_data(random_policy_dataset(12, seed=9), "all")
    dd.save(tmp_path / "a")
    other.save(tmp_path / "b")
    mix = load_distill_datasets([tmp_path / "a", tmp_path / "b"])
    assert len(mix) == len(dd) + len(other)
    assert mix.meta["source"] == "mixed" and len(mix.meta["sources"]) == 2
    assert mix.synthetic
    assert np.array_equal(mix.windows[len(dd):], other.windows)
    assert DistillDataset.concat([dd]) is dd


def test_an_edited_csv_is_what_loads(dd, tmp_path):
    dd.save(tmp_path / "d")
    p = tmp_path / "d" / "decisions.csv"
    lines = p.read_text().splitlines()
    head = lines[0].split(",")
    row = lines[1].split(",")
    row[head.index("target_speed")] = "0.0"
    lines[1] = ",".join(row)
    p.write_text("\n".join(lines) + "\n")
    back = load_distill_dataset(tmp_path / "d")
    assert back.target_speed[0] == 0.0 and back.target_speed[1] == dd.target_speed[1]


def test_bad_files_are_named_with_their_line(dd, tmp_path):
    with pytest.raises(DistillDataError, match=r"decisions\.csv: missing"):
        load_distill_dataset(tmp_path)
    dd.save(tmp_path / "d")
    p = tmp_path / "d" / "decisions.csv"
    lines = p.read_text().splitlines()
    row = lines[3].split(",")
    row[lines[0].split(",").index("current_speed")] = "fast"
    lines[3] = ",".join(row)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DistillDataError, match=r"decisions\.csv:4: current_speed: not a number"):
        load_distill_dataset(tmp_path / "d")
    dd.save(tmp_path / "e")
    p = tmp_path / "e" / "decisions.csv"
    p.write_text("\n".join(p.read_text().splitlines()[:-1]) + "\n")
    with pytest.raises(DistillDataError, match=r"windows\.npz: \d+ windows for \d+ rows"):
        load_distill_dataset(tmp_path / "e")
