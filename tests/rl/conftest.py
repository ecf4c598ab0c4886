"""Fixtures of the RL tests: a student directory in the format of Supp. Note 5 (random
weights: the shipped students are built elsewhere) and the shipped outcome model."""

from __future__ import annotations

import json

import numpy as np
import pytest


def write_student(d, seed: int = 0):
    """A student directory (weights.npz, scaler.json, metadata.json) with random weights."""
    import torch

    from harness.policies.student_net import MinMaxScaler, make_student_net

    torch.manual_seed(seed)
    net = make_student_net()
    d.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(d / "weights.npz", **{k: v.detach().numpy().astype(np.float32)
                                              for k, v in net.state_dict().items()})
    lo = np.array([-33, 0, 0, 0, -33, 0, 0, 0, 0], np.float32)
    hi = np.array([5.3, 6, 33, 10, 5.3, 6, 33, 10, 20], np.float32)
    MinMaxScaler(lo, hi).save(d / "scaler.json")
    (d / "metadata.json").write_text(json.dumps({"name": "test student (random weights)",
                                                 "synthetic": True}))
    return d


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """Small forward passes: one thread (two spin against each other on a shared machine)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def student(tmp_path_factory):
    return write_student(tmp_path_factory.mktemp("students") / "rand")


@pytest.fixture(scope="session")
def outcome_model():
    from harness.norms.outcome_model import load_outcome_model

    return load_outcome_model()
