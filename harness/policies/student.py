"""Distilled students (Supp. Note 5) as policies: the model, its closed-loop controller
(Supp. Note 5.5) and the ``student:<name or dir>`` registry kind.

A student directory holds ``weights.npz`` (the state dict of
:func:`~harness.policies.student_net.make_student_net`; float32, or float16 where
``metadata.json`` says ``"weights_dtype": "float16"``, dequantised to float32 on load),
``scaler.json`` (:class:`~harness.policies.student_net.MinMaxScaler`) and ``metadata.json``.
The package ships four imitation students trained on the default synthetic population
(``hum``, ``h1-2``, ``h1-4``, ``h1-6``; Results 2.4) in ``harness/resources/students/``.

The controller (Supp. Note 5.5; the numbers are this project's, docs/decisions.md): the network
is queried every 10 frames (0.5 s) for a candidate target speed; a candidate is adopted only
when the previous target has been reached (the speed within the deadband of it) and the speed
has stayed within the deadband over the last 5 frames (0.25 s) of the controller's own play;
every frame a deadband rule tracks the current target: accelerate below target - d, decelerate
above target + d, else hold, with d = 2.5 % of the role's v_max (half the larger per-frame speed
step, a_dec * dt / 2, the smallest deadband with which one step can never cross the band: no
accelerate/decelerate reversal while tracking). A target within the deadband of a speed limit
is pressed until the limit (no creeping at 0.05 m/s when the student means to stop).
"""

from __future__ import annotations

import hashlib
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from harness.game import ACC, DEC, DEFAULT_CONFIG, HOLD, GameConfig
from harness.locks import locked_dir
from harness.paths import resources_dir
from harness.policies.registry import PolicyContext, UnknownPolicy, register_kind
from harness.policies.student_net import (
    MinMaxScaler,
    bfloat16_lstm_supported,
    make_student_net,
    role_speed_range,
    student_features,
    window_frames,
)
from harness.types import Choice, Observation, Seats

#: Shipped students (imitation agents of Results 2.4, trained on the synthetic population).
SHIPPED: tuple[str, ...] = ("hum", "h1-2", "h1-4", "h1-6")
SHIPPED_DIR = resources_dir() / "students"
WEIGHTS_FILE, SCALER_FILE, METADATA_FILE = "weights.npz", "scaler.json", "metadata.json"
#: Windows per forward pass at inference.
INFER_BATCH = 4096


class BFloat16Unsupported(RuntimeWarning):
    """bfloat16 inference was asked for on a CPU that cannot run it; float32 is used."""


def model_hash(state: dict[str, np.ndarray], scaler: MinMaxScaler) -> str:
    """sha256 over a float32 state dict (sorted keys) and the scaler."""
    h = hashlib.sha256()
    for k in sorted(state):
        h.update(k.encode())
        h.update(np.ascontiguousarray(state[k], np.float32).tobytes())
    h.update(json.dumps(scaler.to_dict(), sort_keys=True).encode())
    return h.hexdigest()


class StudentModel:
    """A trained student network with its scaler and metadata, for batched inference.

    Attributes:
        net: the torch module (eval mode).
        scaler: the fitted min-max scaler.
        metadata: the ``metadata.json`` content.
        path: directory it was loaded from (``None`` if built in memory).
        bfloat16: run inference under CPU bfloat16 autocast (opt-in: about 2.5x the windows/s
            on CPUs with AMX / AVX-512 BF16, at the price of a few modes and targets that
            differ from float32; docs/distill.md). Off by default: play is then exactly
            reproducible. Where the CPU cannot run it (:func:`bfloat16_lstm_supported`, asked
            once per process), inference falls back to float32 with one
            :class:`BFloat16Unsupported` warning per model.
    """

    def __init__(self, net: Any, scaler: MinMaxScaler, metadata: dict | None = None,
                 path: Path | None = None, config: GameConfig = DEFAULT_CONFIG,
                 bfloat16: bool = False) -> None:
        self.net = net.eval()
        self.scaler = scaler
        self.metadata = dict(metadata or {})
        self.path = path
        self.config = config
        self.bfloat16 = bfloat16
        self._hash: str | None = None
        self._warned_bf16 = False

    def _autocast_bfloat16(self) -> bool:
        """bfloat16 autocast if asked for and supported; else float32 (warned once)."""
        if not self.bfloat16:
            return False
        if bfloat16_lstm_supported():
            return True
        if not self._warned_bf16:
            self._warned_bf16 = True
            warnings.warn("bfloat16 inference is not supported on this CPU (no bfloat16 LSTM "
                          "in oneDNN); the student runs in float32", BFloat16Unsupported,
                          stacklevel=3)
        return False

    def state_dict_numpy(self) -> dict[str, np.ndarray]:
        """The float32 state dict as numpy arrays."""
        return {k: v.detach().cpu().numpy().astype(np.float32)
                for k, v in self.net.state_dict().items()}

    @property
    def hash(self) -> str:
        """sha256 over weights and scaler (identifies the student in manifests)."""
        if self._hash is None:
            self._hash = model_hash(self.state_dict_numpy(), self.scaler)
        return self._hash

    def forward_features(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Logits and normalised residuals, (n, 3) each in ``MODES`` order, of unscaled
        (n, 20, 10) features."""
        import torch

        x = self.scaler.transform(features)
        n = x.shape[0]
        logits = np.empty((n, 3), np.float32)
        res = np.empty((n, 3), np.float32)
        bf16 = self._autocast_bfloat16()
        with torch.inference_mode(), torch.autocast("cpu", torch.bfloat16, enabled=bf16):
            for s in range(0, n, INFER_BATCH):
                lg, r = self.net(torch.from_numpy(x[s:s + INFER_BATCH]))
                logits[s:s + INFER_BATCH] = lg.float().numpy()
                res[s:s + INFER_BATCH] = r.float().numpy()
        return logits, res

    def predict_features(self, features: np.ndarray, role_is_veh, current_speed
                         ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`predict` from unscaled (n, 20, 10) features."""
        veh = np.asarray(role_is_veh, bool).reshape(-1)
        cur = np.asarray(current_speed, np.float64).reshape(-1)
        if features.shape[0] == 0:
            return np.zeros(0, np.int64), np.zeros(0)
        logits, res = self.forward_features(features)
        mode = logits.argmax(axis=1).astype(np.int64)
        r_sel = res[np.arange(mode.size), mode].astype(np.float64)
        lo, hi = role_speed_range(veh, self.config)
        return mode, np.clip(cur + r_sel * hi, lo, hi)

    def predict(self, window: np.ndarray, frames: np.ndarray, role_is_veh, current_speed
                ) -> tuple[np.ndarray, np.ndarray]:
        """The action mode and target speed of n decisions (Supp. Note 5.2).

        Args:
            window: (n, 20, 4) states ``ped_x, ped_v, veh_y, veh_v``, oldest first.
            frames: (n, 20) the frames' indices in their games.
            role_is_veh: (n,) the deciding player's role.
            current_speed: (n,) its speed now, m/s.

        Returns:
            ``(mode, target)``: (n,) indices into ``MODES`` (0 Con, 1 Acc, 2 Dec) of the most
            probable mode, and (n,) target speeds v_cur + r_sel * v_max (the residual is
            normalised by the role's v_max), clipped to the role's speed range, m/s.
        """
        feats = student_features(window, frames, role_is_veh, self.config)
        return self.predict_features(feats, role_is_veh, current_speed)

    def save(self, path: str | Path, *, half: bool = False) -> Path:
        """Write ``weights.npz``, ``scaler.json`` and ``metadata.json`` into ``path``.

        Args:
            half: store the weights as float16 (half the size; the metadata records it and
                :func:`load_student` dequantises). Evaluate the model after
                :func:`quantise_half` so that the stored metrics are those of what loads.
        """
        path = Path(path)
        state = self.state_dict_numpy()
        dtype = np.float16 if half else np.float32
        meta = dict(self.metadata)
        meta["weights_dtype"] = "float16" if half else "float32"
        meta.setdefault("hashes", {})["model"] = self.hash
        with locked_dir(path, "student directory"):  # one writer (harness/locks.py)
            np.savez_compressed(path / WEIGHTS_FILE,
                                **{k: v.astype(dtype) for k, v in state.items()})
            self.scaler.save(path / SCALER_FILE)
            (path / METADATA_FILE).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        self.metadata = meta
        self.path = path
        return path


def quantise_half(model: StudentModel) -> StudentModel:
    """Round the weights through float16 in place (what a float16 file loads as)."""
    import torch

    with torch.no_grad():
        for p in model.net.state_dict().values():
            p.copy_(p.to(torch.float16).to(torch.float32))
    model._hash = None
    return model


def student_dir(path_or_name: str | Path) -> Path:
    """The directory of a shipped name (``hum``, ``h1-2``, ...) or of a path.

    Raises:
        FileNotFoundError: neither a shipped name nor a student directory.
    """
    s = str(path_or_name).strip()
    key = s.lower().rstrip(".")
    if key in SHIPPED and (SHIPPED_DIR / key).is_dir():
        return SHIPPED_DIR / key
    p = Path(s).expanduser()
    if p.is_dir():
        missing = [f for f in (WEIGHTS_FILE, SCALER_FILE, METADATA_FILE) if not (p / f).is_file()]
        if missing:
            raise FileNotFoundError(f"{p}: not a student directory (missing "
                                    f"{', '.join(missing)})")
        return p
    raise FileNotFoundError(f"no student {s!r}: not a shipped name ({', '.join(SHIPPED)}) and "
                            f"no such directory (one with {WEIGHTS_FILE}, {SCALER_FILE} and "
                            f"{METADATA_FILE})")


def load_student(path_or_name: str | Path, config: GameConfig = DEFAULT_CONFIG) -> StudentModel:
    """Load a student by shipped name or directory (float16 weights are dequantised).

    Raises:
        FileNotFoundError: unknown name or missing files.
        ValueError: a file that does not hold a student (the file is named).
    """
    import torch

    d = student_dir(path_or_name)
    mpath = d / METADATA_FILE
    try:
        meta = json.loads(mpath.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{mpath}: cannot read metadata: {exc}") from None
    scaler = MinMaxScaler.load(d / SCALER_FILE)
    wpath = d / WEIGHTS_FILE
    try:
        with np.load(wpath) as z:
            state = {k: torch.from_numpy(np.asarray(z[k], np.float32)) for k in z.files}
    except (OSError, ValueError) as exc:
        raise ValueError(f"{wpath}: cannot read weights: {exc}") from None
    net = make_student_net()
    try:
        net.load_state_dict(state)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise ValueError(f"{wpath}: not the student network of Supp. Note 5.2 ({first})") from None
    return StudentModel(net, scaler, meta, d, config)


# --- the closed-loop controller (Supp. Note 5.5) ----------------------------------------------

@dataclass(frozen=True)
class ControllerParams:
    """The controller's numbers (the paper gives none; docs/decisions.md).

    Attributes:
        query_every: frames between network queries (10 = 0.5 s, Supp. Note 5.5).
        deadband: tracking deadband, fraction of the role's v_max (0.025: ped 0.075 m/s,
            veh 0.15 m/s = a_dec * dt / 2).
        stable_frames: frames over which the speed must have stayed within the deadband of
            its current value for a new target to be adopted (5 = 0.25 s).
    """

    query_every: int = 10
    deadband: float = 0.025
    stable_frames: int = 5


DEFAULT_CONTROLLER = ControllerParams()
#: Float tolerance of the deadband tests, m/s: a speed one rounding error outside the band
#: neither moves (no reversal from rounding) nor counts as unreached (no stall from rounding).
_EPS = 1e-9


def deadband_action(speed, target, deadband, v_min, v_max) -> np.ndarray:
    """Per-frame action tracking ``target``: ACC below target - deadband, DEC above target +
    deadband, else HOLD; a target within the deadband of a speed limit is pressed to the limit.

    All arguments broadcast, m/s; returns int8 action codes.
    """
    v, t = np.asarray(speed, float), np.asarray(target, float)
    db, lo, hi = np.asarray(deadband, float), np.asarray(v_min, float), np.asarray(v_max, float)
    acc = (v < t - db - _EPS) | ((t >= hi - db) & (v < hi))
    dec = (v > t + db + _EPS) | ((t <= lo + db) & (v > lo))
    return np.where(acc, ACC, np.where(dec, DEC, HOLD)).astype(np.int8)


def adoptable(speed, target, recent_speeds, deadband) -> np.ndarray:
    """Where a new target may replace ``target`` (Supp. Note 5.5): it has been reached
    (|speed - target| <= deadband) and the state is stable (every speed of ``recent_speeds``,
    (k, m) the last m frames before now, within the deadband of the current speed; m may be 0).
    """
    v = np.asarray(speed, float)
    db = np.asarray(deadband, float)
    reached = np.abs(v - np.asarray(target, float)) <= db + _EPS
    rs = np.asarray(recent_speeds, float)
    if rs.ndim == 2 and rs.shape[1]:
        stable = np.abs(rs - v[:, None]).max(axis=1) <= db + _EPS
    else:
        stable = np.ones(v.shape, bool)
    return reached & stable


class StudentPolicy:
    """A distilled student behind the closed-loop controller of Supp. Note 5.5.

    Output ``"action"`` at every frame (interval 1); the network is queried every
    ``params.query_every`` frames since the start of play, in one batch, for the running slots
    that may adopt a new target (reached and stable: a candidate elsewhere would be discarded).

    Args:
        model: the student network.
        name: registry name (``student:hum``, ...).
        params: the controller's numbers.
        config: game constants.
    """

    output = "action"
    interval = 1
    needs_outcomes = False

    def __init__(self, model: StudentModel, name: str = "student",
                 params: ControllerParams = DEFAULT_CONTROLLER,
                 config: GameConfig = DEFAULT_CONFIG) -> None:
        self.model, self.name, self.params, self.config = model, name, params, config

    @property
    def identity(self) -> str:
        """What determines its play besides the code: the network's and scaler's hash and
        the controller's parameters (a run's condition identity and the reference cache)."""
        return f"{self.model.hash}:{self.params}"

    def start(self, seats: Seats) -> StudentPlayer:
        """A controller per slot; every slot's first target is its speed at the start."""
        return StudentPlayer(self, seats.role_is_veh)


class StudentPlayer:
    """The controllers of one batch's slots.

    Attributes:
        target: (k,) the target each slot is tracking, m/s (``None`` before the first frame).
        adopted: (k,) how many network targets each slot has adopted (the network runs
            only for slots that may adopt, so this is also its number of forward passes).
    """

    def __init__(self, policy: StudentPolicy, role_is_veh: np.ndarray) -> None:
        self.p = policy
        self.veh = np.asarray(role_is_veh, bool)
        self.v_min, self.v_max = role_speed_range(self.veh, policy.config)
        self.db = policy.params.deadband * self.v_max
        self.target: np.ndarray | None = None
        self.adopted = np.zeros(self.veh.size, np.int64)

    def _query(self, obs: Observation, v: np.ndarray) -> None:
        # only slots that may adopt a new target need the network: a candidate elsewhere would
        # be discarded (same play, fewer forward passes)
        idx = np.flatnonzero(obs.running)
        if not idx.size:
            return
        win = obs.window[idx]
        m = min(self.p.params.stable_frames, int(obs.step), win.shape[1] - 1)
        col = np.where(self.veh[idx], 3, 1)
        recent = win[np.arange(idx.size)[:, None],
                     np.arange(win.shape[1] - 1 - m, win.shape[1] - 1)[None, :], col[:, None]]
        ok = adoptable(v[idx], self.target[idx], recent, self.db[idx])
        take = idx[ok]
        if not take.size:
            return
        _, cand = self.p.model.predict(win[ok], window_frames(obs.frame[take]), self.veh[take],
                                       v[take])
        self.target[take] = cand
        self.adopted[take] += 1

    def act(self, obs: Observation) -> Choice:
        """Query every ``query_every`` frames, then track the target with the deadband rule."""
        v = obs.current_speed
        if self.target is None:
            self.target = np.asarray(v, float).copy()
        if obs.step % self.p.params.query_every == 0:
            self._query(obs, v)
        return Choice(deadband_action(v, self.target, self.db, self.v_min, self.v_max))


# --- registry ------------------------------------------------------------------------------

_MODELS: dict[tuple, StudentModel] = {}


def _stamp(p: Path) -> tuple[int, int]:
    try:
        st = p.stat()
    except OSError:
        return (0, 0)
    return (st.st_mtime_ns, st.st_size)


def _student(rest: str, ctx: PolicyContext) -> StudentPolicy:
    if not rest.strip():
        raise UnknownPolicy(f"student policy: expected student:<name or dir> (shipped: "
                            f"{', '.join('student:' + s for s in SHIPPED)})")
    try:
        d = student_dir(rest)
    except FileNotFoundError as exc:
        raise UnknownPolicy(str(exc)) from None
    # keyed by the files' state too: a student retrained in place is loaded again
    key = (str(d.resolve()), *(_stamp(d / f) for f in (WEIGHTS_FILE, SCALER_FILE)))
    if key not in _MODELS:
        _MODELS[key] = load_student(d, ctx.config)
    name = rest.strip().lower().rstrip(".") if d.parent == SHIPPED_DIR else rest.strip()
    return StudentPolicy(_MODELS[key], f"student:{name}", config=ctx.config)


def _list(ctx: PolicyContext) -> list[str]:
    return [f"student:{s}" for s in SHIPPED if (SHIPPED_DIR / s).is_dir()] + ["student:<dir>"]


register_kind("student", _student, _list, description="a distilled student (Supp. Note 5; docs/distill.md)")

__all__ = [
    "ControllerParams", "DEFAULT_CONTROLLER", "SHIPPED", "SHIPPED_DIR", "StudentModel",
    "StudentPlayer", "StudentPolicy", "adoptable", "deadband_action", "load_student",
    "quantise_half", "student_dir",
]
