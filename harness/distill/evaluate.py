"""Held-out evaluation of a student: intent accuracy, confusion matrix, target-speed MAE."""

from __future__ import annotations

from typing import Any

import numpy as np

from harness.game import DEFAULT_CONFIG, GameConfig
from harness.policies.student_net import MODES, role_speed_range, student_features


def evaluate_student(model, ds, *, config: GameConfig = DEFAULT_CONFIG,
                     features: np.ndarray | None = None) -> dict[str, Any]:
    """Metrics of ``model`` (a :class:`~harness.policies.student.StudentModel`) on the
    decisions of ``ds`` (a :class:`~harness.distill.dataset.DistillDataset`).

    Returns:
        ``n``, ``accuracy`` (intent), ``confusion`` (rows = true mode, columns = predicted, in
        ``modes`` order), per-mode ``recall``, ``target_mae`` (m/s, the predicted target as the
        student plays it: v_cur + r_sel * v_max, clipped to the speed range), ``target_mae_ped``
        / ``_veh``, and two references: ``majority_accuracy`` (always the most frequent true
        mode) and ``hold_mae`` (predicting the current speed).
    """
    n = len(ds)
    if n == 0:
        return {"n": 0}
    feats = features if features is not None else student_features(
        ds.windows, ds.frames, ds.role_is_veh, config)
    mode, target = model.predict_features(feats, ds.role_is_veh, ds.current_speed)
    label, _ = ds.targets(config)
    lo, hi = role_speed_range(ds.role_is_veh, config)
    true_t = np.clip(ds.target_speed, lo, hi)
    conf = np.zeros((3, 3), np.int64)
    np.add.at(conf, (label, mode), 1)
    err = np.abs(target - true_t)
    veh = ds.role_is_veh
    counts = conf.sum(axis=1)
    return {
        "n": int(n), "modes": list(MODES),
        "accuracy": float((mode == label).mean()),
        "confusion": conf.tolist(),
        "recall": {m: (float(conf[i, i] / counts[i]) if counts[i] else None)
                   for i, m in enumerate(MODES)},
        "label_share": {m: float(counts[i] / n) for i, m in enumerate(MODES)},
        "target_mae": float(err.mean()),
        "target_mae_ped": float(err[~veh].mean()) if (~veh).any() else None,
        "target_mae_veh": float(err[veh].mean()) if veh.any() else None,
        "majority_accuracy": float(counts.max() / n),
        "hold_mae": float(np.abs(ds.current_speed - true_t).mean()),
    }
