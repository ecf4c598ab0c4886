"""Fixtures of the norms tests: toy data sets and a tiny trained model (module-cached)."""

from __future__ import annotations

import numpy as np
import pytest

from harness.data import dataset_from_actions
from harness.game import ACC, DEC, HOLD, factorial_condition


def separable_dataset(n: int = 40, seed: int = 0):
    """Half the games: pedestrian accelerates, vehicle brakes (ped_first); the other half the
    reverse (veh_first); a few games both accelerate (collision at balanced start)."""
    rng = np.random.default_rng(seed)
    T = 400
    c = factorial_condition("balanced", "balanced")
    kind = np.arange(n) % 3  # 0 ped first, 1 veh first, 2 both push
    pa = np.full((n, T), HOLD)
    va = np.full((n, T), HOLD)
    for i, k in enumerate(kind):
        d = int(rng.integers(5, 20))
        if k == 0:
            pa[i, :d + 20] = ACC
            va[i, d:d + 25] = DEC
        elif k == 1:
            va[i, :d + 15] = ACC
            pa[i, d:d + 15] = DEC
        else:
            pa[i, :d] = ACC
            va[i, :d] = ACC
    ones = np.ones(n)
    return dataset_from_actions(c.ped_x0 * ones, c.veh_y0 * ones, c.ped_v0 * ones,
                                c.veh_v0 * ones, pa, va, name="separable", synthetic=True)


@pytest.fixture(scope="session")
def sep_ds():
    return separable_dataset()


@pytest.fixture(scope="session")
def tiny_model(sep_ds):
    from harness.norms.training import train_outcome_model

    model, res = train_outcome_model(sep_ds, epochs=4, thin=3, threads=1)
    return model, res
