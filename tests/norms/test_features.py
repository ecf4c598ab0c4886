import json

import numpy as np
import pytest

from harness.norms.features import (
    FEATURE_NAMES,
    Scaler,
    build_windows,
    features,
    sequence_window_indices,
    state_features,
    window_indices,
)


def test_feature_values_and_order():
    f = features([-15.0, 1.0], [1.5, 0.0], [-30.0, -2.0], [3.0, 0.5])
    assert f.shape == (2, 8) and f.dtype == np.float32
    assert FEATURE_NAMES == ("ped_x", "ped_v", "ped_dist", "ped_ttc",
                             "veh_y", "veh_v", "veh_dist", "veh_ttc")
    np.testing.assert_allclose(f[0], [-15, 1.5, 15, 10, -30, 3, 30, 10])
    # standing pedestrian -> ttc capped at 10 s; distance is |x| past the conflict point
    np.testing.assert_allclose(f[1], [1, 0, 1, 10, -2, 0.5, 2, 4])
    # clip to 10 s
    assert features(-40.0, 1.0, -1.0, 1.0)[3] == 10.0


def test_state_features_rejects_bad_shape():
    with pytest.raises(ValueError, match="last dimension 4"):
        state_features(np.zeros((3, 5)))


def test_window_indices_left_padding_and_ragged():
    offsets = np.array([0, 3, 30])
    w = window_indices(offsets)
    assert w.shape == (30, 20)
    # game 0, frame 0: all rows repeat the first frame
    assert (w[0] == 0).all()
    # game 0, frame 2: 18 copies of row 0, then rows 1, 2
    assert w[2].tolist() == [0] * 18 + [1, 2]
    # game 1 starts at row 3: never reaches into game 0
    assert w[3].tolist() == [3] * 20
    assert w[3 + 25].tolist() == list(range(3 + 6, 3 + 26))
    assert w[5].tolist() == [3] * 18 + [4, 5]
    np.testing.assert_array_equal(sequence_window_indices(27), w[3:] - 3)
    with pytest.raises(ValueError):
        window_indices(offsets, [30])


def test_build_windows_matches_loop():
    rng = np.random.default_rng(0)
    offsets = np.array([0, 5, 41, 42])
    x = rng.normal(size=(42, 8)).astype(np.float32)
    w = build_windows(x, offsets)
    for g in range(3):
        for r in range(offsets[g], offsets[g + 1]):
            f = r - offsets[g]
            expect = [x[offsets[g] + max(f - 19 + j, 0)] for j in range(20)]
            np.testing.assert_array_equal(w[r], np.stack(expect))


def test_scaler_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    x = rng.normal(3.0, 2.0, size=(500, 8))
    x[:, 5] = 7.0  # constant feature -> scale 1
    s = Scaler.fit(x)
    z = s.transform(x)
    np.testing.assert_allclose(z[:, :5].mean(0), 0, atol=1e-5)
    np.testing.assert_allclose(z[:, :5].std(0), 1, atol=1e-4)
    assert s.scale[5] == 1.0
    np.testing.assert_allclose(s.inverse_transform(z), x, rtol=1e-5, atol=1e-5)
    s.save(tmp_path / "scaler.json")
    s2 = Scaler.load(tmp_path / "scaler.json")
    np.testing.assert_array_equal(s2.mean, s.mean)
    np.testing.assert_array_equal(s2.scale, s.scale)
    bad = json.loads((tmp_path / "scaler.json").read_text())
    bad["features"] = bad["features"][::-1]
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="bad.json"):
        Scaler.load(tmp_path / "bad.json")


def test_sequence_windows_block():
    from harness.norms.features import sequence_windows

    rng = np.random.default_rng(2)
    block = rng.normal(size=(3, 25, 4))
    w = sequence_windows(block, first=20)
    assert w.shape == (3 * 5, 20, 8)
    f = state_features(block[1])
    np.testing.assert_array_equal(w[5 + 2], f[3:23])  # sequence 1, window ending at 22
    w0 = sequence_windows(block)
    np.testing.assert_array_equal(w0[0], np.repeat(state_features(block[0, :1]), 20, 0))
