import csv

import numpy as np

from harness.norms.analysis import analyze, resample_games, write_analysis
from harness.norms.entropy import game_entropy
from harness.norms.metrics import FRAME_COLUMNS, RecordedOutcomes, frames_table, write_frames_csv


def test_recorded_outcomes_cache(tiny_model, sep_ds, tmp_path):
    model, _ = tiny_model
    r1 = RecordedOutcomes(sep_ds, model, cache_dir=tmp_path)
    files = list(tmp_path.glob("outcomes-*.npz"))
    assert len(files) == 1 and r1.key in files[0].name
    r2 = RecordedOutcomes(sep_ds, model, cache_dir=tmp_path)
    np.testing.assert_array_equal(r1.probs, r2.probs)
    np.testing.assert_array_equal(r1.game(2), r1.probs[sep_ds.frames_of(2)])
    f = r1.fields()
    np.testing.assert_allclose(f["entropy"], game_entropy(r1.probs))


def test_frames_table_and_csv(tiny_model, sep_ds, tmp_path):
    model, _ = tiny_model
    ids = [sep_ds.game_id[3], sep_ds.game_id[1]]
    t = frames_table(sep_ds, model, ids)
    n = sep_ds.n_frames[3] + sep_ds.n_frames[1]
    assert len(t["frame"]) == n and t["game_id"][0] == ids[0]
    assert t["frame"][0] == 0 and t["t"][1] == 0.05
    np.testing.assert_allclose(t["svo_sum"], t["svo_ped"] + t["svo_veh"])
    p = write_frames_csv(t, tmp_path / "f.csv")
    rows = list(csv.reader(p.open()))
    assert tuple(rows[0]) == FRAME_COLUMNS and len(rows) == n + 1


def test_resample_games():
    offsets = np.array([0, 3, 8])
    v = np.array([0.0, 1.0, 2.0, 10.0, 11.0, 12.0, 13.0, 14.0])
    r = resample_games(v, offsets, 5)
    np.testing.assert_allclose(r[0], [0, 0.5, 1, 1.5, 2])
    np.testing.assert_allclose(r[1], [10, 11, 12, 13, 14])


def test_analysis_runs(tiny_model, sep_ds, tmp_path):
    model, _ = tiny_model
    a = analyze(sep_ds, model, n_points=20)
    files = write_analysis(a, tmp_path, plots=False)
    assert (tmp_path / "summary.md").read_text().count("synthetic") >= 1
    assert {f.name for f in files} >= {"curves.csv", "vehicle_first.csv", "findings.json"}
    assert "passing_order_follows_advantage" in a.findings
