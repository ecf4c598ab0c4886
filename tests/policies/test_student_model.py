"""The student model (Supp. Note 5.2): inference, files, shipped students, registry."""

from __future__ import annotations

import json

import numpy as np
import pytest

from harness.game import DEFAULT_CONFIG, random_conditions
from harness.game.episode import GameBatch, pairing, play_sync
from harness.policies import UnknownPolicy, known_names, resolve
from harness.policies.student import (
    SHIPPED,
    SHIPPED_DIR,
    StudentModel,
    StudentPolicy,
    load_student,
    quantise_half,
)
from harness.policies.student_net import (
    MinMaxScaler,
    decision_targets,
    make_student_net,
    student_features,
    window_frames,
)


def _windows(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    w = np.empty((n, 20, 4))
    w[..., 0] = rng.uniform(-15, 2, (n, 1)) + np.linspace(0, 1, 20)
    w[..., 1] = rng.uniform(0, 3, (n, 1))
    w[..., 2] = rng.uniform(-30, 4, (n, 1)) + np.linspace(0, 2, 20)
    w[..., 3] = rng.uniform(0, 6, (n, 1))
    frames = window_frames(rng.integers(0, 200, n))
    veh = rng.random(n) < 0.5
    cur = np.where(veh, w[:, -1, 3], w[:, -1, 1])
    return w, frames, veh, cur


@pytest.fixture(scope="module")
def model():
    import torch

    torch.manual_seed(0)
    net = make_student_net()
    with torch.no_grad():  # larger residuals than the initialisation gives, to test the scale
        net.residual[2].bias.copy_(torch.tensor([0.01, 0.3, -0.2]))
    w, f, veh, _ = _windows(300, 1)
    return StudentModel(net, MinMaxScaler.fit(student_features(w, f, veh)), {"kind": "student"})


def test_target_is_the_current_speed_plus_the_selected_residual_times_vmax(model):
    import torch

    w, f, veh, cur = _windows(64)
    mode, target = model.predict(w, f, veh, cur)
    x = torch.from_numpy(model.scaler.transform(student_features(w, f, veh)))
    with torch.no_grad():
        logits, res = model.net(x)
    want_mode = logits.numpy().argmax(1)
    vmax = np.where(veh, 6.0, 3.0)
    want = np.clip(cur + res.numpy()[np.arange(64), want_mode] * vmax, 0, vmax)
    assert (mode == want_mode).all()
    np.testing.assert_allclose(target, want, rtol=0, atol=1e-6)


def test_labels_and_normalised_residuals():
    label, r = decision_targets([1.0, 1.0, 1.0, 3.0, 3.0], [1.149, 1.151, 0.5, 3.29, 2.0],
                                [False, False, False, True, True])
    assert label.tolist() == [0, 1, 2, 0, 2]  # con, acc, dec, con, dec
    np.testing.assert_allclose(r, [0.149 / 3, 0.151 / 3, -0.5 / 3, 0.29 / 6, -1 / 6])


def test_save_load_float32_exact_and_float16_dequantised(model, tmp_path):
    w, f, veh, cur = _windows(50, 3)
    model.save(tmp_path / "f32")
    a = load_student(tmp_path / "f32")
    assert a.hash == model.hash
    assert np.array_equal(a.predict(w, f, veh, cur)[1], model.predict(w, f, veh, cur)[1])
    model.save(tmp_path / "f16", half=True)
    b = load_student(tmp_path / "f16")
    assert json.loads((tmp_path / "f16" / "metadata.json").read_text())["weights_dtype"] == "float16"
    with np.load(tmp_path / "f16" / "weights.npz") as z:
        assert {z[k].dtype for k in z.files} == {np.dtype(np.float16)}
    assert all(p.dtype.is_floating_point and p.dtype.itemsize == 4 for p in b.net.parameters())
    import copy

    q = quantise_half(copy.deepcopy(model))
    assert b.hash == q.hash
    np.testing.assert_array_equal(b.predict(w, f, veh, cur)[1], q.predict(w, f, veh, cur)[1])
    assert (tmp_path / "f16" / "weights.npz").stat().st_size < 0.6 * (
        tmp_path / "f32" / "weights.npz").stat().st_size


def test_bad_student_directories_are_named(tmp_path, model):
    with pytest.raises(FileNotFoundError, match="not a shipped name"):
        load_student(tmp_path / "nowhere")
    model.save(tmp_path / "s")
    (tmp_path / "s" / "scaler.json").unlink()
    with pytest.raises(FileNotFoundError, match="missing scaler.json"):
        load_student(tmp_path / "s")
    model.save(tmp_path / "t")
    np.savez(tmp_path / "t" / "weights.npz", w=np.zeros(3, np.float32))
    with pytest.raises(ValueError, match=r"weights\.npz: not the student network"):
        load_student(tmp_path / "t")


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_students_are_small_synthetic_and_evaluated(name):
    d = SHIPPED_DIR / name
    assert (d / "weights.npz").stat().st_size < 512 * 1024
    m = load_student(name)
    meta = m.metadata
    assert meta["synthetic"] is True and meta["weights_dtype"] == "float16"
    assert meta["hashes"]["model"] == m.hash  # the stored hash is that of what loads
    assert meta["training"]["epochs"] == 100 and meta["training"]["seed"] == 42
    cats = {"hum": "all", "h1-2": "C1-C2", "h1-4": "C1-C4", "h1-6": "C1-C6"}[name]
    assert meta["categories"] == cats
    held = meta["metrics"]["heldout"]
    assert held["n"] > 0 and held["accuracy"] > held["majority_accuracy"]
    assert held["target_mae"] < held["hold_mae"]


def test_registry_resolves_students(tmp_path, model):
    p = resolve("student:hum")
    assert isinstance(p, StudentPolicy) and p.output == "action" and p.interval == 1
    assert resolve("STUDENT:H1-2").name == "student:h1-2"
    assert {f"student:{s}" for s in SHIPPED} <= set(known_names())
    model.save(tmp_path / "mine")
    assert resolve(f"student:{tmp_path / 'mine'}").model.hash == model.hash
    with pytest.raises(UnknownPolicy, match="not a shipped name"):
        resolve("student:h1-3")


def test_shipped_student_plays_closed_loop_games_to_their_end():
    n = 100
    c = random_conditions(np.random.default_rng(0), n)
    b = GameBatch.from_initial(c["ped_x0"], c["veh_y0"], c["ped_v0"], c["veh_v0"])
    for ped, veh in (("student:hum", "robot-neutral"), ("robot-neutral", "student:h1-6")):
        ep = play_sync(b, pairing(resolve(ped), resolve(veh), n), record=True)
        assert (ep.terminal_frame > 0).all()
        assert (ep.outcome != 3).all()  # nobody stalls into the 60-s timeout
        a = ep.ped_actions if ped.startswith("student") else ep.veh_actions
        assert not ((a[:, 1:].astype(int) * a[:, :-1]) < 0).any()  # the student never chatters
    # self-play: one player holds both seats
    s = resolve("student:h1-4")
    ep = play_sync(b, pairing(s, s, n))
    assert (ep.terminal_frame > 0).all()
    assert DEFAULT_CONFIG.max_frames > ep.terminal_frame.max()


def _bf16_decisions():
    from harness.data import random_policy_dataset
    from harness.distill import dataset_from_data

    return dataset_from_data(random_policy_dataset(40, seed=5), "all")


def _predict(m, dd):
    return m.predict(dd.windows, dd.frames, dd.role_is_veh, dd.current_speed)


def test_bfloat16_inference_is_opt_in_and_close():
    """Where the hardware runs it (asked by the probe, never assumed), bfloat16 changes few
    modes and little target; where it cannot, the model warns once and plays float32."""
    import warnings

    from harness.policies.student import BFloat16Unsupported
    from harness.policies.student_net import bfloat16_lstm_supported

    dd = _bf16_decisions()
    m = load_student("h1-4")
    assert m.bfloat16 is False
    a_mode, a_t = _predict(m, dd)
    m16 = StudentModel(m.net, m.scaler, m.metadata, bfloat16=True)
    if not bfloat16_lstm_supported():  # e.g. an AVX2-only CPU: the fallback, for real
        with pytest.warns(BFloat16Unsupported):
            b_mode, b_t = _predict(m16, dd)
        assert (a_mode == b_mode).all() and (a_t == b_t).all()
        return
    with warnings.catch_warnings():
        warnings.simplefilter("error", BFloat16Unsupported)
        b_mode, b_t = _predict(m16, dd)
    assert (a_mode == b_mode).mean() > 0.97
    same = a_mode == b_mode
    assert np.median(np.abs(a_t - b_t)[same]) < 0.05
    assert not (a_t == b_t).all()  # bfloat16 really ran: some targets differ from float32


def test_bfloat16_unsupported_falls_back_to_float32_with_one_warning(monkeypatch):
    """The unsupported branch on every machine: one one-line warning per model, then exactly
    the float32 play."""
    from harness.policies import student as student_mod
    from harness.policies.student import BFloat16Unsupported

    monkeypatch.setattr(student_mod, "bfloat16_lstm_supported", lambda: False)
    dd = _bf16_decisions()
    m = load_student("h1-4")
    a_mode, a_t = _predict(m, dd)
    m16 = StudentModel(m.net, m.scaler, m.metadata, bfloat16=True)
    with pytest.warns(BFloat16Unsupported) as rec:
        b_mode, b_t = _predict(m16, dd)
        c_mode, c_t = _predict(m16, dd)
    ours = [w for w in rec if issubclass(w.category, BFloat16Unsupported)]
    assert len(ours) == 1
    msg = str(ours[0].message)
    assert "\n" not in msg and "bfloat16" in msg and "float32" in msg
    for mode, t in ((b_mode, b_t), (c_mode, c_t)):
        assert (mode == a_mode).all() and (t == a_t).all()


def test_bfloat16_probe_reports_a_cpu_without_bfloat16_lstm(monkeypatch):
    """The probe itself: oneDNN's refusal (as on an AVX2-only CPU) reads as unsupported."""
    import torch

    from harness.policies.student_net import bfloat16_lstm_supported

    def refuse(self, *a, **k):
        if torch.is_autocast_enabled("cpu"):
            raise RuntimeError("could not create a primitive descriptor for the LSTM forward "
                               "propagation primitive")
        return real(self, *a, **k)

    real = torch.nn.LSTM.forward
    monkeypatch.setattr(torch.nn.LSTM, "forward", refuse)
    assert bfloat16_lstm_supported.__wrapped__() is False
    monkeypatch.setattr(torch.nn.LSTM, "forward", real)
    if bfloat16_lstm_supported.__wrapped__():  # supported here: so said by a real forward pass
        net = make_student_net().eval()
        with torch.inference_mode(), torch.autocast("cpu", torch.bfloat16):
            lg, _ = net(torch.zeros(1, 20, 10))
        assert lg.dtype == torch.bfloat16
