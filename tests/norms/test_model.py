import numpy as np
import pytest
import torch

from harness.norms.features import state_features, window_indices
from harness.norms.outcome_model import (
    OutcomeModel,
    OutcomeNet,
    load_outcome_model,
    softmax,
)
from harness.norms.training import train_outcome_model


def test_net_shapes_and_parameter_count():
    net = OutcomeNet()
    out = net(torch.zeros(5, 20, 8))
    assert out.shape == (5, 3)
    n = sum(p.numel() for p in net.parameters())
    assert 200_000 < n < 220_000  # ~211k: LSTM 70,656 + 132,096, head 8,256 + 195
    assert net.lstm.num_layers == 2 and net.lstm.hidden_size == 128 and net.lstm.dropout == 0.2


def test_temperature_softmax():
    z = np.array([[2.0, 0.0, -2.0]])
    p4 = softmax(z, 4.0)
    e = np.exp(z[0] / 4)
    np.testing.assert_allclose(p4[0], e / e.sum(), rtol=1e-6)
    # T = 4 is flatter than T = 1
    assert p4.max() < softmax(z, 1.0).max()


def test_tiny_training_learns_separable_set(tiny_model, sep_ds):
    model, res = tiny_model
    acc = res.heldout["overall"]["accuracy"]
    assert acc > 0.9, res.heldout
    assert res.heldout["last_1s"]["accuracy"] > 0.9
    meta = model.metadata
    assert meta["split"]["n_train_games"] + meta["split"]["n_heldout_games"] == len(sep_ds)
    assert meta["paper_entropy_threshold"] == 5.27
    assert meta["dataset"]["synthetic"] is True
    assert meta["v_mean"] > 0


def test_predict_paths_agree_and_temperature(tiny_model, sep_ds):
    model, _ = tiny_model
    st = sep_ds.states()
    p = model.predict_states(st, sep_ds.offsets)
    assert p.shape == (st.shape[0], 3)
    np.testing.assert_allclose(p.sum(1), 1, atol=1e-5)
    w = state_features(st)[window_indices(sep_ds.offsets)]
    np.testing.assert_allclose(model.predict_windows(w[:300], batch_size=64), p[:300], atol=1e-5)
    z = model.logits_windows(w[:50])
    np.testing.assert_allclose(model.predict_windows(w[:50]), softmax(z, 4.0), atol=1e-6)
    np.testing.assert_allclose(model.predict_windows(w[:50], temperature=1.0), softmax(z, 1.0),
                               atol=1e-6)
    with pytest.raises(ValueError, match="windows must have shape"):
        model.predict_windows(np.zeros((3, 19, 8)))


def test_save_load_round_trip(tiny_model, tmp_path):
    model, _ = tiny_model
    model.save(tmp_path / "m")
    m2 = load_outcome_model(tmp_path / "m")
    assert isinstance(m2, OutcomeModel) and m2.hash == model.hash
    x = np.random.default_rng(0).normal(size=(7, 20, 8)).astype(np.float32)
    np.testing.assert_allclose(m2.predict_windows(x), model.predict_windows(x), atol=1e-6)
    assert (tmp_path / "m" / "weights.npz").stat().st_size < 2_000_000
    # tampering with the weights is detected
    with np.load(tmp_path / "m" / "weights.npz") as z:
        state = {k: z[k].copy() for k in z.files}
    state["head.3.bias"] += 1.0
    np.savez(tmp_path / "m" / "weights.npz", **state)
    with pytest.raises(ValueError, match="hash"):
        load_outcome_model(tmp_path / "m")
    with pytest.raises(FileNotFoundError, match="missing"):
        load_outcome_model(tmp_path / "nothing")


def test_training_is_reproducible(sep_ds):
    small = sep_ds.subset(np.arange(12))
    a, _ = train_outcome_model(small, epochs=1, thin=6, threads=1)
    b, _ = train_outcome_model(small, epochs=1, thin=6, threads=1)
    assert a.hash == b.hash


def test_loading_and_hashing_need_no_torch():
    """load_outcome_model checks and hashes the weights without torch; the network is built
    on the first forward pass (a run served from the caches never imports torch)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from harness.norms.outcome_model import load_outcome_model\n"
        "m = load_outcome_model()\n"
        "assert m.hash == m.metadata['model_hash'] and m.v_mean > 0\n"
        "assert 'torch' not in sys.modules, 'torch imported by loading'\n"
        "import numpy as np\n"
        "p = m.predict_windows(np.zeros((2, 20, 8), np.float32))\n"
        "assert 'torch' in sys.modules and p.shape == (2, 3)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_lazy_network_predicts_as_the_eager_one(tiny_model, tmp_path):
    """A model loaded from a directory (network built on first use) gives the bytes of the
    same model built in memory from its network."""
    model, _ = tiny_model
    model.save(tmp_path / "m")
    lazy = load_outcome_model(tmp_path / "m")
    assert lazy._net is None  # not built by loading
    x = np.random.default_rng(1).normal(size=(70, 20, 8)).astype(np.float32)
    eager = OutcomeModel(lazy.net, lazy.scaler, lazy.metadata, lazy.temperature)
    np.testing.assert_array_equal(lazy.predict_windows(x, min_batch=64),
                                  eager.predict_windows(x, min_batch=64))
    np.testing.assert_array_equal(lazy.predict_windows(x, min_batch=64),
                                  model.predict_windows(x, min_batch=64))
    assert eager.hash == lazy.hash == model.hash


def test_weights_of_another_architecture_are_refused_by_name(tiny_model, tmp_path):
    """The shape check without torch names the file and the tensor (as load_state_dict would)."""
    model, _ = tiny_model
    model.save(tmp_path / "m")
    with np.load(tmp_path / "m" / "weights.npz") as z:
        state = {k: z[k].copy() for k in z.files}
    state["head.0.weight"] = state["head.0.weight"][:, :100]
    del state["head.3.bias"]
    state["extra"] = np.zeros(3, np.float32)
    np.savez(tmp_path / "m" / "weights.npz", **state)
    with pytest.raises(ValueError) as e:
        load_outcome_model(tmp_path / "m")
    msg = str(e.value)
    assert "weights.npz: weights do not fit the architecture" in msg
    assert "missing head.3.bias" in msg and "unexpected extra" in msg
    assert "head.0.weight has shape (64, 100), the architecture needs (64, 128)" in msg
