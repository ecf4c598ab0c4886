"""Supp. Note 5.1-5.2: the student's input features and network shapes."""

from __future__ import annotations

import numpy as np

from harness.policies.student_net import (
    MinMaxScaler,
    make_student_net,
    student_features,
    window_frames,
)


def test_features_are_the_ego_view():
    # one frame: ped at -10 m moving 2 m/s, vehicle at -20 m standing still, frame 40 (t = 2 s)
    w = np.tile([[-10.0, 2.0, -20.0, 0.0]], (2, 20, 1))
    frames = np.full((2, 20), 40)
    f = student_features(w, frames, [False, True])
    # pedestrian's view: ego = ped, ttc 10 / 2 = 5 s; opponent standing -> ttc capped at 10 s
    assert list(f[0, -1]) == [-10.0, 2.0, 10.0, 5.0, -20.0, 0.0, 20.0, 10.0, 2.0, 0.0]
    # vehicle's view: the blocks swap and the role id is 1
    assert list(f[1, -1]) == [-20.0, 0.0, 20.0, 10.0, -10.0, 2.0, 10.0, 5.0, 2.0, 1.0]


def test_window_frames_left_pad_and_scaler_leaves_the_role():
    assert list(window_frames([3])[0]) == [0] * 17 + [1, 2, 3]
    x = np.random.default_rng(0).normal(size=(50, 20, 10)).astype(np.float32)
    x[..., 9] = 1.0
    s = MinMaxScaler.fit(x)
    z = s.transform(x)
    assert z[..., :9].min() == 0.0 and z[..., :9].max() == 1.0
    assert np.all(z[..., 9] == 1.0)
    assert MinMaxScaler.from_dict(s.to_dict()).minimum.tolist() == s.minimum.tolist()


def test_network_shapes():
    import torch

    net = make_student_net()
    logits, res = net(torch.zeros(4, 20, 10))
    assert logits.shape == (4, 3) and res.shape == (4, 3)
    assert net.encode(torch.zeros(4, 20, 10)).shape == (4, 128)
    n_lstm = sum(p.numel() for p in net.lstm.parameters())
    assert n_lstm == 4 * 128 * (10 + 128 + 2) + 4 * 128 * (128 + 128 + 2)
