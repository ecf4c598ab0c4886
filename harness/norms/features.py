"""Input representation of the outcome model (Supp. Note 6.1), vectorised with numpy.

Each frame becomes 8 features, in this order (:data:`FEATURE_NAMES`)::

    ped_x, ped_v, ped_dist, ped_ttc, veh_y, veh_v, veh_dist, veh_ttc

``*_dist`` is the absolute value of the path coordinate (m) and ``*_ttc`` the estimated time to
the intersection, distance / speed clipped to [0, 10] s (:func:`harness.game.ttc`; a standing
agent gets 10 s). A window is the 20 most recent frames ending at a frame, in temporal order;
inside the first 20 frames of a game it is left-padded by repeating the game's first frame.

Windows over ragged data (games stored back to back, game ``g`` owning rows
``offsets[g]:offsets[g+1]``) are gathered by fancy indexing: for the row of in-game index ``f``
the window rows are ``offsets[g] + clip(f-19 .. f, 0)`` (:func:`window_indices`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.game import TTC_CAP, ttc

#: Frames per window (Supp. Note 6.1: "the twenty most recent frames", 1 s at 20 Hz).
WINDOW = 20
#: Feature order of the outcome model's input.
FEATURE_NAMES: tuple[str, ...] = (
    "ped_x", "ped_v", "ped_dist", "ped_ttc", "veh_y", "veh_v", "veh_dist", "veh_ttc",
)
N_FEATURES = len(FEATURE_NAMES)
#: Clip of the time-to-intersection features, s (Supp. Note 6.1): harness.game.TTC_CAP.


def features(ped_x, ped_v, veh_y, veh_v) -> np.ndarray:
    """The 8 features of Supp. Note 6.1 for frames of any shape.

    Args:
        ped_x, ped_v, veh_y, veh_v: arrays (broadcastable, any shape ``S``) of positions (m)
            and speeds (m/s) on each agent's path coordinate.

    Returns:
        float32 array of shape ``S + (8,)`` in :data:`FEATURE_NAMES` order.
    """
    px, pv, vy, vv = np.broadcast_arrays(*(np.asarray(a, np.float64) for a in
                                           (ped_x, ped_v, veh_y, veh_v)))
    pd, vd = np.abs(px), np.abs(vy)
    out = np.stack([px, pv, pd, ttc(pd, pv, TTC_CAP), vy, vv, vd, ttc(vd, vv, TTC_CAP)], axis=-1)
    return out.astype(np.float32)


def state_features(states) -> np.ndarray:
    """:func:`features` of an ``(..., 4)`` state array (ped_x, ped_v, veh_y, veh_v)."""
    s = np.asarray(states)
    if s.shape[-1] != 4:
        raise ValueError(f"states must have last dimension 4 (ped_x, ped_v, veh_y, veh_v), "
                         f"got shape {s.shape}")
    return features(s[..., 0], s[..., 1], s[..., 2], s[..., 3])


def window_indices(offsets, rows=None, length: int = WINDOW) -> np.ndarray:
    """Row indices of the window ending at each frame row of ragged games.

    Args:
        offsets: (N + 1,) int frame-row offsets (game ``g`` owns ``offsets[g]:offsets[g+1]``).
        rows: frame rows to build windows for (default: every row ``0 .. offsets[-1]-1``).
        length: window length in frames (20).

    Returns:
        (R, length) int64 array: for row ``r`` of game ``g`` at in-game index ``f``,
        ``offsets[g] + clip(f - length + 1 .. f, 0)`` (left-padding repeats the first frame).
    """
    offsets = np.asarray(offsets, np.int64)
    rows = np.arange(offsets[-1], dtype=np.int64) if rows is None else np.asarray(rows, np.int64)
    if rows.size and (rows.min() < 0 or rows.max() >= offsets[-1]):
        raise ValueError(f"rows must lie in [0, {offsets[-1]}), got [{rows.min()}, {rows.max()}]")
    game = np.searchsorted(offsets, rows, side="right") - 1
    start = offsets[game]
    f = rows - start
    lag = np.arange(-length + 1, 1, dtype=np.int64)
    return start[:, None] + np.maximum(f[:, None] + lag[None, :], 0)


def sequence_window_indices(n: int, length: int = WINDOW, first: int = 0) -> np.ndarray:
    """Window indices for one sequence of ``n`` frames (rows ``first .. n-1`` as window ends).

    Equivalent to ``window_indices([0, n], np.arange(first, n))``; handy when the caller
    concatenates a recorded prefix and simulated frames of one game into one sequence.
    """
    f = np.arange(first, n, dtype=np.int64)
    lag = np.arange(-length + 1, 1, dtype=np.int64)
    return np.maximum(f[:, None] + lag[None, :], 0)


def build_windows(frame_features, offsets, rows=None, length: int = WINDOW) -> np.ndarray:
    """Gather ``(R, length, 8)`` windows from per-row features ``(M, 8)`` of ragged games."""
    x = np.asarray(frame_features)
    return x[window_indices(offsets, rows, length)]


class ScalerFile:
    """``save`` / ``load`` of a scaler as JSON, for a class with ``to_dict`` and
    ``from_dict(d, source)`` (the outcome model's :class:`Scaler`, the students' min-max
    scaler)."""

    def save(self, path) -> None:
        """Write as JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n")  # type: ignore[attr-defined]

    @classmethod
    def load(cls, path):
        """Read a JSON file written by :meth:`save`."""
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path}: cannot read scaler: {exc}") from exc
        return cls.from_dict(d, str(path))  # type: ignore[attr-defined]


@dataclass(frozen=True)
class Scaler(ScalerFile):
    """Per-feature standardisation (x - mean) / scale, fitted on the training games.

    ``scale`` is the population standard deviation (ddof = 0); a constant feature gets 1.
    """

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, frame_features) -> Scaler:
        """Fit on ``(M, 8)`` per-frame features (every frame of the training games)."""
        x = np.asarray(frame_features, np.float64).reshape(-1, N_FEATURES)
        mean = x.mean(axis=0)
        std = x.std(axis=0)
        std = np.where(std > 1e-12, std, 1.0)
        return cls(mean.astype(np.float32), std.astype(np.float32))

    def transform(self, x) -> np.ndarray:
        """Standardise an ``(..., 8)`` array; returns float32."""
        x = np.asarray(x, np.float32)
        return (x - self.mean) / self.scale

    def inverse_transform(self, z) -> np.ndarray:
        """Undo :meth:`transform`."""
        return np.asarray(z, np.float32) * self.scale + self.mean

    def to_dict(self) -> dict:
        """JSON-ready form (feature names, mean, scale)."""
        return {"features": list(FEATURE_NAMES), "mean": [float(v) for v in self.mean],
                "scale": [float(v) for v in self.scale]}

    @classmethod
    def from_dict(cls, d: dict, source: str = "scaler") -> Scaler:
        """Inverse of :meth:`to_dict`; ``source`` names the file in error messages."""
        if list(d.get("features", [])) != list(FEATURE_NAMES):
            raise ValueError(f"{source}: feature list {d.get('features')} does not match "
                             f"{list(FEATURE_NAMES)}")
        mean = np.asarray(d["mean"], np.float32)
        scale = np.asarray(d["scale"], np.float32)
        if mean.shape != (N_FEATURES,) or scale.shape != (N_FEATURES,):
            raise ValueError(f"{source}: mean/scale must have {N_FEATURES} values")
        return cls(mean, scale)



def sequence_windows(states_block, first: int = 0, length: int = WINDOW) -> np.ndarray:
    """Windows for a block of equal-length state sequences (e.g. keyframe rollouts).

    Args:
        states_block: (K, L, 4) ped_x, ped_v, veh_y, veh_v; each sequence must start at its
            game's first frame, or carry at least ``length - 1`` frames of history before
            ``first`` (padding repeats the block's first frame).
        first: index of the first window end in each sequence.

    Returns:
        (K * (L - first), length, 8) unscaled feature windows, sequence-major (windows of
        sequence k are rows ``k*(L-first) .. (k+1)*(L-first)-1``), ready for
        ``OutcomeModel.predict_windows``.
    """
    s = np.asarray(states_block)
    if s.ndim != 3 or s.shape[-1] != 4:
        raise ValueError(f"states_block must have shape (K, L, 4), got {s.shape}")
    f = state_features(s)  # (K, L, 8)
    idx = sequence_window_indices(s.shape[1], length, first)  # (L-first, length)
    return f[:, idx].reshape(-1, length, N_FEATURES)
