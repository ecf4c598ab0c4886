"""Training (Supp. Note 5.3-5.4): the loss learns modes and de-normalised residuals,
deterministically, with a held-out split by game, leaving torch's global state alone."""

from __future__ import annotations

import numpy as np
import pytest

from harness.data import random_policy_dataset
from harness.distill import DistillDataset, dataset_from_data, split_by_game, train_student
from harness.distill.train import ids_hash
from harness.policies.student_net import window_frames


def _learnable(n: int = 240) -> DistillDataset:
    """Decisions whose mode follows the role and where the opponent is, with fixed residuals:
    a pedestrian whose vehicle is far -> accelerate by 0.5 v_max, near -> keep the speed; the
    vehicle -> decelerate by 0.3 v_max."""
    rng = np.random.default_rng(0)
    w = np.empty((n, 20, 4))
    w[..., 0] = rng.uniform(-15, -2, (n, 1))
    w[..., 1] = rng.uniform(0.5, 1.5, (n, 1))
    far = rng.random(n) < 0.5
    w[..., 2] = np.where(far, -28.0, -6.0)[:, None] + rng.uniform(0, 2, (n, 1))
    w[..., 3] = rng.uniform(2.0, 4.0, (n, 1))
    veh = np.arange(n) % 3 == 0
    ahead = far
    cur = np.where(veh, w[:, -1, 3], w[:, -1, 1])
    tgt = np.where(veh, cur - 0.3 * 6.0, np.where(ahead, cur + 0.5 * 3.0, cur))
    ids = np.array([f"g{i // 2}" for i in range(n)], dtype=object)
    return DistillDataset(w, window_frames(np.full(n, 50)), veh, cur, tgt, ids,
                          np.array([f"k{i}" for i in range(n)], dtype=object),
                          np.zeros(n, np.int64), np.full(n, "con", dtype=object),
                          np.full(n, "", dtype=object), {"source": "test", "synthetic": True})


def test_it_learns_the_modes_and_the_residuals_in_units_of_vmax():
    ds = _learnable()
    model, res = train_student(ds, epochs=20, batch_size=32, val_frac=0.25, threads=1)
    h = res.heldout
    assert h["accuracy"] == 1.0
    # residuals are regressed as fractions of v_max and de-normalised at inference: the
    # vehicle's 1.8 m/s and the pedestrian's 1.5 m/s come out right
    assert h["target_mae"] < 0.12, h
    assert res.losses[-1] < 0.1 * res.losses[0]


def test_training_is_deterministic_and_restores_torch_state():
    import torch

    ds = dataset_from_data(random_policy_dataset(24, seed=1), "all")
    torch.use_deterministic_algorithms(False)
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    a, ra = train_student(ds, epochs=2, threads=1)
    assert not torch.are_deterministic_algorithms_enabled()
    assert torch.equal(torch.random.get_rng_state(), before)
    b, rb = train_student(ds, epochs=2, threads=1)
    assert a.hash == b.hash and ra.losses == rb.losses
    assert a.metadata["training"]["deterministic_algorithms"] is True
    c, _ = train_student(ds, epochs=2, seed=7, threads=1)
    assert c.hash != a.hash


def test_the_split_holds_out_whole_games():
    ds = dataset_from_data(random_policy_dataset(40, seed=3), "all")
    tr, held = split_by_game(ds.game_id)
    gt, gh = set(ds.game_id[tr]), set(ds.game_id[held])
    assert not gt & gh and gt | gh == set(ds.game_id)
    assert len(gh) == round(0.2 * len(gt | gh))
    assert np.array_equal(split_by_game(ds.game_id)[1], held)  # re-derivable
    model, res = train_student(ds, epochs=1, threads=1)
    meta = model.metadata
    assert meta["hashes"]["heldout_games"] == ids_hash(ds.game_id[held])
    assert meta["split"]["n_heldout"] == held.size == res.heldout["n"]
    assert meta["hashes"]["dataset"] == ds.content_hash()
    assert meta["synthetic"] is True and meta["categories"] == "all"
    # the scaler saw the training games only
    from harness.policies.student_net import student_features

    f = student_features(ds.windows[tr], ds.frames[tr], ds.role_is_veh[tr])
    assert np.allclose(model.scaler.minimum, f.reshape(-1, 10)[:, :9].min(0))


def test_empty_data_is_refused():
    ds = _learnable().take(np.zeros(0, np.int64))
    with pytest.raises(ValueError, match="no decisions"):
        train_student(ds, epochs=1)
