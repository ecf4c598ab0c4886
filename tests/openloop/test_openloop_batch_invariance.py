"""The outcome model's rows do not depend on the batch they are scored in, so open-loop
results do not depend on how keyframes are chunked (workers, shards)."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from openloop_helpers import make_data

from harness.norms.outcome_model import INVARIANT_BATCH, load_outcome_model
from harness.openloop.rollout import keyframe_batch, play_keyframes
from harness.openloop.session import make_predictor
from harness.policies import HoldPolicy, resolve


@pytest.fixture(scope="module")
def model():
    try:
        return load_outcome_model()
    except FileNotFoundError as exc:  # pragma: no cover - the package ships one
        pytest.skip(str(exc))


def test_rows_are_bit_identical_for_every_batch_size(model):
    rng = np.random.default_rng(3)
    x = rng.normal(size=(300, 20, 8)).astype(np.float32)
    whole = model.logits_windows(x, batch_size=300, min_batch=INVARIANT_BATCH)
    for n in (1, 2, 5, 10, 11, 31, 33, 63, 64, 65, 150):
        rows = model.logits_windows(x[:n], min_batch=INVARIANT_BATCH)
        assert np.array_equal(rows, whole[:n]), n
    # a split whose last part is tiny (512 + 3 windows): the tail is padded too
    y = rng.normal(size=(515, 20, 8)).astype(np.float32)
    assert np.array_equal(model.logits_windows(y, batch_size=512, min_batch=INVARIANT_BATCH),
                          np.concatenate([model.logits_windows(y[:300], min_batch=64),
                                          model.logits_windows(y[300:], min_batch=64)]))
    # the padding is what makes it so: unpadded single windows come out otherwise here
    # (CPU GEMM kernels accumulate small batches in another order); if this machine's kernels
    # agree anyway, the padded result above is still the big batch's
    single = np.concatenate([model.logits_windows(x[i:i + 1]) for i in range(8)])
    assert np.allclose(single, whole[:8], atol=1e-4)


def _keyframes(data, n):
    ds = data.dataset
    out = []
    for i in range(n):
        g = i % len(ds)
        f = int(min(20 + 3 * i, data.terminal[g] - 1))
        role = "veh" if i % 2 else "ped"
        out.append({"game_id": str(ds.game_id[g]), "frame": f, "role": role, "kind": "con",
                    "keyframe_id": f"{ds.game_id[g]}:{f}:{role}"})
    return out


@pytest.mark.parametrize("name", ["hold", "robot-neutral"])
def test_open_loop_results_do_not_depend_on_chunking(model, name):
    data = make_data()
    policy = HoldPolicy() if name == "hold" else resolve(name)
    kfs = _keyframes(data, 30)
    predict = make_predictor(model)

    def play(chunks):
        res, dec = [], []
        for ch in chunks:
            r, d = asyncio.run(play_keyframes(data, keyframe_batch(ch, data.dataset.index_of),
                                              policy, predict))
            res += r
            dec += d
        key = {r.keyframe_id: (r.collision_probability, r.first_passage_probability,
                               r.outcome) for r in res}
        return key, sorted((d.keyframe_id, d.decision_index, d.current_speed, d.agent_class)
                           for d in dec)

    whole = play([kfs])
    for size in (1, 4, 7):
        assert play([kfs[i:i + size] for i in range(0, len(kfs), size)]) == whole, size
