"""The student network of Supp. Note 5 (Fig. S10): input features, scaler, architecture.

Input (Supp. Note 5.1): a window of the 20 most recent frames, each a 10-dimensional vector
from the ego agent's perspective (:data:`STUDENT_FEATURES`)::

    ego_pos, ego_v, ego_dist, ego_ttc, opp_pos, opp_v, opp_dist, opp_ttc, t, role

``*_pos`` is the agent's path coordinate (m; the pedestrian's x, the vehicle's y), ``*_dist`` its
absolute value, ``*_ttc`` the estimated time to the intersection computed as in live play
(distance / speed clipped to [0, 10] s, :func:`harness.game.ttc`), ``t`` the elapsed game time
(s) and ``role`` 1 for the vehicle, 0 for the pedestrian. The nine physical features are scaled
to [0, 1] by a min-max scaler fitted on all training samples; the role is appended unscaled.
Windows before frame 19 are left-padded by repeating the first frame (time included).

Network (Supp. Note 5.2): a 2-layer LSTM (input 10, hidden 128, dropout 0.2 between the
layers) read in temporal order; its last hidden state feeds an intent head (FC 64, ReLU,
3 logits: Con, Acc, Dec) and a residual head (FC 64, ReLU, 3 residuals r_con, r_acc, r_dec).
The predicted mode selects the residual; v_tar = v_cur + r_sel.

Targets (Supp. Note 5.3, :func:`decision_targets`): the residual is target - current speed; it
is normalised by the role's v_max (the paper regresses "the normalized residual target"), so
the network's residuals are in units of v_max and inference de-normalises them:
v_tar = v_cur + r_sel * v_max (docs/decisions.md, "Distillation"). The action label is Con where
|residual / v_max| < 0.05, else Acc or Dec by its sign.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from harness.game import DEFAULT_CONFIG, GameConfig, ttc
from harness.norms.features import ScalerFile

#: Frames per window (Supp. Note 5.1).
WINDOW = 20
#: Feature order of the student's input (Supp. Note 5.1).
STUDENT_FEATURES: tuple[str, ...] = (
    "ego_pos", "ego_v", "ego_dist", "ego_ttc", "opp_pos", "opp_v", "opp_dist", "opp_ttc", "t",
    "role",
)
N_STUDENT_FEATURES = len(STUDENT_FEATURES)
N_SCALED = 9  # the physical features; the role id is not scaled
#: Action modes, in the order of the intent logits (Supp. Note 5.2).
MODES: tuple[str, str, str] = ("con", "acc", "dec")
MODE_CODES: dict[str, int] = {m: i for i, m in enumerate(MODES)}
HIDDEN, HEAD, DROPOUT = 128, 64, 0.2
#: |residual| / v_max below which a decision is Con (Supp. Note 5.3).
CON_THRESHOLD = 0.05


def role_speed_range(role_is_veh, config: GameConfig = DEFAULT_CONFIG
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(v_min, v_max) per slot, m/s (Table S2)."""
    veh = np.asarray(role_is_veh, bool)
    return (np.where(veh, config.veh.v_min, config.ped.v_min),
            np.where(veh, config.veh.v_max, config.ped.v_max))


def decision_targets(current_speed, target_speed, role_is_veh,
                     config: GameConfig = DEFAULT_CONFIG) -> tuple[np.ndarray, np.ndarray]:
    """The two supervision targets of a decision (Supp. Note 5.3).

    Args:
        current_speed, target_speed: (n,) m/s.
        role_is_veh: (n,) the deciding player's role.

    Returns:
        ``(label, residual)``: the action mode as an index into :data:`MODES` (0 Con, 1 Acc,
        2 Dec) and the normalised residual (target - current) / v_max of the role.
    """
    _, vmax = role_speed_range(role_is_veh, config)
    r = (np.asarray(target_speed, np.float64) - np.asarray(current_speed, np.float64)) / vmax
    label = np.where(np.abs(r) < CON_THRESHOLD, MODE_CODES["con"],
                     np.where(r > 0, MODE_CODES["acc"], MODE_CODES["dec"]))
    return label.astype(np.int64), r


def window_frames(frame, length: int = WINDOW) -> np.ndarray:
    """(n, length) frame indices of the windows ending at ``frame`` ((n,)), left-padded with 0."""
    f = np.asarray(frame, np.int64).reshape(-1)
    return np.maximum(f[:, None] + np.arange(-length + 1, 1)[None, :], 0)


def student_features(window: np.ndarray, frames: np.ndarray, role_is_veh,
                     config: GameConfig = DEFAULT_CONFIG) -> np.ndarray:
    """The unscaled (n, 20, 10) input of Supp. Note 5.1 from state windows.

    Args:
        window: (n, 20, 4) states ``ped_x, ped_v, veh_y, veh_v``, oldest first.
        frames: (n, 20) the frames' indices in their games (for the elapsed time).
        role_is_veh: (n,) the ego's role.
        config: game constants (dt).

    Returns:
        float32 (n, 20, 10) in :data:`STUDENT_FEATURES` order.
    """
    w = np.asarray(window, np.float64)
    veh = np.asarray(role_is_veh, bool).reshape(-1, 1)
    px, pv, vy, vv = w[..., 0], w[..., 1], w[..., 2], w[..., 3]
    ego_pos, ego_v = np.where(veh, vy, px), np.where(veh, vv, pv)
    opp_pos, opp_v = np.where(veh, px, vy), np.where(veh, pv, vv)
    ed, od = np.abs(ego_pos), np.abs(opp_pos)
    t = np.asarray(frames, np.float64) * config.dt
    role = np.broadcast_to(veh.astype(np.float64), ego_pos.shape)
    out = np.stack([ego_pos, ego_v, ed, ttc(ed, ego_v), opp_pos, opp_v, od, ttc(od, opp_v), t,
                    role], axis=-1)
    return out.astype(np.float32)


@dataclass(frozen=True)
class MinMaxScaler(ScalerFile):
    """Min-max scaling of the nine physical features to [0, 1] (Supp. Note 5.1).

    A constant feature gets range 1 (it maps to 0). The role id (last column) is untouched.
    """

    minimum: np.ndarray
    maximum: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray) -> MinMaxScaler:
        """Fit on (..., 10) unscaled features of all training samples."""
        flat = np.asarray(x, np.float64).reshape(-1, N_STUDENT_FEATURES)[:, :N_SCALED]
        return cls(flat.min(axis=0).astype(np.float32), flat.max(axis=0).astype(np.float32))

    def transform(self, x: np.ndarray) -> np.ndarray:
        """Scale (..., 10) features; returns float32."""
        x = np.asarray(x, np.float32).copy()
        span = self.maximum - self.minimum
        span = np.where(span > 0, span, 1.0).astype(np.float32)
        x[..., :N_SCALED] = (x[..., :N_SCALED] - self.minimum) / span
        return x

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"features": list(STUDENT_FEATURES[:N_SCALED]),
                "min": [float(v) for v in self.minimum], "max": [float(v) for v in self.maximum]}

    @classmethod
    def from_dict(cls, d: dict, source: str = "scaler") -> MinMaxScaler:
        """Inverse of :meth:`to_dict`; ``source`` names the file in errors."""
        if list(d.get("features", [])) != list(STUDENT_FEATURES[:N_SCALED]):
            raise ValueError(f"{source}: feature list {d.get('features')} does not match "
                             f"{list(STUDENT_FEATURES[:N_SCALED])}")
        lo, hi = np.asarray(d["min"], np.float32), np.asarray(d["max"], np.float32)
        if lo.shape != (N_SCALED,) or hi.shape != (N_SCALED,):
            raise ValueError(f"{source}: min/max must have {N_SCALED} values")
        return cls(lo, hi)


def make_student_net(hidden: int = HIDDEN, head: int = HEAD, dropout: float = DROPOUT):
    """The network of Supp. Note 5.2 (torch is imported here, lazily).

    ``forward(x)`` takes (B, 20, 10) scaled features and returns ``(logits (B, 3),
    residuals (B, 3))``, both in :data:`MODES` order; ``encode(x)`` returns the last hidden
    state (B, 128) (the RL agents' feature extractor, eq. S5).
    """
    import torch
    from torch import nn

    class StudentNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.lstm = nn.LSTM(N_STUDENT_FEATURES, hidden, num_layers=2, dropout=dropout,
                                batch_first=True)
            self.intent = nn.Sequential(nn.Linear(hidden, head), nn.ReLU(), nn.Linear(head, 3))
            self.residual = nn.Sequential(nn.Linear(hidden, head), nn.ReLU(),
                                          nn.Linear(head, 3))

        def encode(self, x: torch.Tensor) -> torch.Tensor:
            out, _ = self.lstm(x)
            return out[:, -1, :]

        def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            h = self.encode(x)
            return self.intent(h), self.residual(h)

    return StudentNet()


@functools.cache
def bfloat16_lstm_supported() -> bool:
    """Whether this machine runs the student network under CPU bfloat16 autocast.

    Asked of the hardware, once per process: one forward pass of the network of
    :func:`make_student_net` (random weights, two windows) under autocast. oneDNN has no
    bfloat16 LSTM on CPUs without AVX-512 (an AVX2-only AMD EPYC raises "could not create a
    primitive descriptor for the LSTM forward propagation primitive"); any ``RuntimeError`` of
    the probe, or a non-finite output, means unsupported.
    """
    import torch

    net = make_student_net().eval()
    x = torch.zeros(2, WINDOW, N_STUDENT_FEATURES)
    try:
        with torch.inference_mode(), torch.autocast("cpu", torch.bfloat16):
            logits, res = net(x)
    except RuntimeError:
        return False
    return bool(torch.isfinite(logits.float()).all() and torch.isfinite(res.float()).all())
