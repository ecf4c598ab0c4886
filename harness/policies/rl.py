"""Trained RL agents of Supp. Note 7 as policies: ``rl:<dir>`` (and the student directories
they start from).

An agent directory (written by ``harness rl train``, :mod:`harness.rl.train`) holds

* ``weights.npz``: the float32 state dict of :func:`make_rl_net`: ``lstm.*``, the two-layer LSTM
  of Supp. Note 5.2 over the 20 x 10 window (eq. S3), and ``policy.0.*`` / ``policy.2.*``, the
  policy head f^π (Linear 128 -> 64, ReLU, Linear 64 -> 3: logits over {con, acc, dec},
  eq. S4-S5). Only the policy is kept for deployment (Supp. Note 7.1); the value head lives
  in the training checkpoint;
* ``scaler.json``: the min-max scaler of the student it was initialised from (Supp. Note 5.1);
* ``metadata.json``: reward variant and coefficients, E_0 and its source, opponents, seed,
  PPO arguments, training data (synthetic or not), metrics.

It plays every frame (``interval`` 1) and takes the most probable action (greedy, as the
student's intent head does, Supp. Note 5.2). This module imports no higher stage.

A student directory (Supp. Note 5; ``harness/resources/students/<name>/``) holds
``weights.npz`` (the state dict of :func:`harness.policies.student_net.make_student_net`),
``scaler.json`` and ``metadata.json``; :func:`read_student` reads one.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from harness.game import ACC, DEC, DEFAULT_CONFIG, HOLD, GameConfig
from harness.paths import resources_dir
from harness.policies.registry import PolicyContext, UnknownPolicy, register_kind
from harness.policies.student_net import (
    HEAD,
    HIDDEN,
    N_STUDENT_FEATURES,
    MinMaxScaler,
    make_student_net,
    student_features,
    window_frames,
)
from harness.types import Choice, Observation, Seats

#: Per-frame action codes of the modes {con, acc, dec} (eq. S4, :data:`student_net.MODES`).
MODE_CODES = np.array([HOLD, ACC, DEC], dtype=np.int8)
#: Shipped students (Supp. Note 5) and RL agents.
STUDENTS_DIR = resources_dir() / "students"
AGENTS_DIR = resources_dir() / "rl"
WEIGHTS_FILE, SCALER_FILE, METADATA_FILE = "weights.npz", "scaler.json", "metadata.json"


def make_rl_net(hidden: int = HIDDEN, head: int = HEAD):
    """The deployed RL network: the student's LSTM and the policy head (torch imported here).

    ``forward(x)`` takes (B, 20, 10) scaled features and returns (B, 3) logits in
    {con, acc, dec} order.
    """
    import torch
    from torch import nn

    class RLNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.lstm = nn.LSTM(N_STUDENT_FEATURES, hidden, num_layers=2, dropout=0.2,
                                batch_first=True)
            self.policy = nn.Sequential(nn.Linear(hidden, head), nn.ReLU(), nn.Linear(head, 3))

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            out, _ = self.lstm(x)
            return self.policy(out[:, -1, :])

    return RLNet()


def _files(d: Path, what: str) -> None:
    if not d.is_dir():
        raise FileNotFoundError(f"{what} {d}: no such directory")
    for name in (WEIGHTS_FILE, SCALER_FILE, METADATA_FILE):
        if not (d / name).is_file():
            raise FileNotFoundError(f"{what} {d}: missing {name}")


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot read: {exc}") from exc


def _load_state(net, path: Path) -> None:
    import torch

    with np.load(path) as z:
        state = {k: torch.from_numpy(np.asarray(z[k], np.float32)) for k in z.files}
    try:
        net.load_state_dict(state)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise ValueError(f"{path}: weights do not fit the architecture: {first}") from None


def weights_hash(path: Path) -> str:
    """sha256 of a weights file's tensors (sorted by name)."""
    h = hashlib.sha256()
    with np.load(path) as z:
        for k in sorted(z.files):
            h.update(k.encode())
            h.update(np.ascontiguousarray(z[k], np.float32).tobytes())
    return h.hexdigest()


def student_dir(spec: str) -> Path:
    """A student directory from ``DIR``, ``NAME`` or ``student:NAME`` (shipped students live in
    ``harness/resources/students/NAME``; :func:`harness.policies.student.student_dir`).

    Raises:
        FileNotFoundError: neither a directory nor a shipped student (the message lists the
            shipped ones).
    """
    from harness.policies.student import student_dir as find_student

    return find_student(spec.removeprefix("student:"))


def read_student(path) -> tuple[dict[str, np.ndarray], MinMaxScaler, dict]:
    """A student directory's float32 state dict, scaler and metadata.

    Raises:
        FileNotFoundError / ValueError: naming the directory and the missing or bad file.
    """
    d = Path(path)
    _files(d, "student")
    meta = _read_json(d / METADATA_FILE)
    scaler = MinMaxScaler.load(d / SCALER_FILE)
    net = make_student_net()
    _load_state(net, d / WEIGHTS_FILE)  # validates the architecture
    state = {k: v.detach().numpy().copy() for k, v in net.state_dict().items()}
    return state, scaler, meta


class RLPolicy:
    """A trained agent as a :class:`~harness.types.Policy` (per-frame actions, greedy).

    Args:
        name: registry name (``rl:<dir>``).
        net: the :func:`make_rl_net` network.
        scaler: its input scaler.
        metadata: the agent's ``metadata.json``.
        config: game constants.
    """

    output = "action"
    interval = 1
    needs_outcomes = False

    def __init__(self, name: str, net, scaler: MinMaxScaler, metadata: dict | None = None,
                 config: GameConfig = DEFAULT_CONFIG) -> None:
        self.name, self.net, self.scaler = name, net.eval(), scaler
        self.metadata = dict(metadata or {})
        self.config = config

    def logits(self, window: np.ndarray, frame: np.ndarray, role_is_veh: np.ndarray
               ) -> np.ndarray:
        """(k, 3) logits over {con, acc, dec} for (k, 20, 4) state windows ending at frames
        ``frame``."""
        import torch

        x = self.scaler.transform(student_features(window, window_frames(frame), role_is_veh,
                                                   self.config))
        with torch.inference_mode():
            return self.net(torch.from_numpy(x)).numpy()

    def start(self, seats: Seats) -> _RLPlayer:
        """Stateless per slot (the window is the state, eq. S3)."""
        return _RLPlayer(self, np.asarray(seats.role_is_veh, bool))


class _RLPlayer:
    def __init__(self, policy: RLPolicy, role_is_veh: np.ndarray) -> None:
        self.p, self.veh = policy, role_is_veh

    def act(self, obs: Observation) -> Choice:
        out = np.full(len(self.veh), MODE_CODES[0], np.int8)
        run = np.flatnonzero(obs.running)  # a finished game's answer is never applied
        if run.size:
            z = self.p.logits(obs.window[run], obs.frame[run], self.veh[run])
            out[run] = MODE_CODES[np.argmax(z, axis=1)]
        return Choice(out)


def agent_dir(spec: str) -> Path:
    """An agent directory from the name of a shipped agent (``harness/resources/rl/NAME``:
    ``base``, ``hsn``) or ``DIR``. A shipped name wins over a directory of that name in the
    working directory (as for students): write ``rl:./base`` for the latter."""
    shipped = AGENTS_DIR / spec.strip().lower()
    if "/" not in spec and shipped.is_dir():
        return shipped
    p = Path(spec).expanduser()
    if p.is_dir():
        return p
    have = sorted(d.name for d in AGENTS_DIR.iterdir()) if AGENTS_DIR.is_dir() else []
    raise UnknownPolicy(f"rl agent {spec!r}: no such directory, and no shipped agent of that "
                        f"name (shipped: {', '.join(have) or 'none yet'})")


def load_rl_agent(path, config: GameConfig = DEFAULT_CONFIG, name: str | None = None
                  ) -> RLPolicy:
    """Load an agent directory as an :class:`RLPolicy`.

    Raises:
        FileNotFoundError / ValueError: naming the directory and the missing or bad file.
    """
    d = Path(path)
    _files(d, "rl agent")
    meta = _read_json(d / METADATA_FILE)
    net = make_rl_net()
    _load_state(net, d / WEIGHTS_FILE)
    stored = meta.get("weights_sha256")
    if stored and stored != weights_hash(d / WEIGHTS_FILE):
        raise ValueError(f"rl agent {d}: {WEIGHTS_FILE} does not match metadata.json "
                         "weights_sha256")
    pol = RLPolicy(name or f"rl:{d}", net, MinMaxScaler.load(d / SCALER_FILE), meta, config)
    # what determines its play besides the code (a run's condition identity, the reference
    # cache): the weights and the scaler
    pol.identity = (weights_hash(d / WEIGHTS_FILE) + ":"
                    + hashlib.sha256((d / SCALER_FILE).read_bytes()).hexdigest()[:16])
    return pol


def _factory(rest: str, ctx: PolicyContext) -> RLPolicy:
    if not rest:
        raise UnknownPolicy("rl policy 'rl:': expected rl:<agent directory>")
    return load_rl_agent(agent_dir(rest), ctx.config, name=f"rl:{rest}")


def _lister(ctx: PolicyContext) -> list[str]:
    shipped = sorted(d.name for d in AGENTS_DIR.iterdir()) if AGENTS_DIR.is_dir() else []
    return [f"rl:{n}" for n in shipped] or ["rl:<dir>"]


register_kind("rl", _factory, _lister, description="a PPO agent (Supp. Note 7; docs/rl.md)")

__all__ = ["MODE_CODES", "RLPolicy", "agent_dir", "load_rl_agent", "make_rl_net",
           "read_student", "student_dir", "weights_hash"]
