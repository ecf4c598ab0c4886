"""Training a student on a distillation data set (Supp. Note 5.3-5.4).

Loss = cross-entropy(intent logits, action label) + 1.0 x MSE(residual of the labelled mode's
branch, normalised residual target); Adam, lr 0.001, batch 256, 100 epochs, seed 42,
``torch.use_deterministic_algorithms(True)`` (the previous setting and torch's global random
state are restored afterwards). Held-out split by game: a seeded (42) permutation of the data
set's games, 20 % held out. The min-max scaler is fitted on every frame of the training
decisions' windows ("the full set of training samples").
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from harness.distill.dataset import DistillDataError, DistillDataset
from harness.distill.evaluate import evaluate_student
from harness.game import DEFAULT_CONFIG, GameConfig
from harness.policies.student import DEFAULT_CONTROLLER, StudentModel, quantise_half
from harness.policies.student_net import (
    CON_THRESHOLD,
    MODES,
    STUDENT_FEATURES,
    MinMaxScaler,
    make_student_net,
    student_features,
)

SEED = 42
EPOCHS = 100
BATCH_SIZE = 256
LR = 1e-3
VAL_FRAC = 0.2
REG_WEIGHT = 1.0  # lambda of Methods 4.4


def ids_hash(ids) -> str:
    """sha256 of the sorted unique ids (identifies a split in metadata)."""
    return hashlib.sha256("\n".join(sorted(set(map(str, ids)))).encode()).hexdigest()


def split_by_game(game_id, seed: int = SEED, val_frac: float = VAL_FRAC
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(train, held-out) decision indices: a seeded permutation of the sorted unique games,
    ``val_frac`` of them held out (none when there is a single game)."""
    gid = np.asarray(game_id).astype(str)
    games = np.unique(gid)
    perm = np.random.default_rng(seed).permutation(games.size)
    n_val = int(round(val_frac * games.size)) if games.size > 1 else 0
    held = np.isin(gid, games[perm[:n_val]])
    return np.flatnonzero(~held), np.flatnonzero(held)


@dataclass
class TrainResult:
    """What :func:`train_student` returns besides the model."""

    train_idx: np.ndarray
    heldout_idx: np.ndarray
    epochs: int
    seconds: float
    losses: list[float] = field(default_factory=list)
    heldout: dict = field(default_factory=dict)
    train: dict = field(default_factory=dict)


def train_student(ds: DistillDataset, *, epochs: int = EPOCHS, seed: int = SEED,
                  val_frac: float = VAL_FRAC, batch_size: int = BATCH_SIZE, lr: float = LR,
                  threads: int | None = None, deterministic: bool = True, half: bool = False,
                  on_epoch: Callable[[int, int, float], None] | None = None,
                  config: GameConfig = DEFAULT_CONFIG) -> tuple[StudentModel, TrainResult]:
    """Train a student on ``ds`` and evaluate it on the held-out games.

    Args:
        ds: the decisions.
        epochs, seed, val_frac, batch_size, lr: Supp. Note 5.4 defaults.
        threads: ``torch.set_num_threads`` (default: leave as is).
        deterministic: deterministic torch algorithms while training.
        half: round the weights through float16 before evaluating (for a float16 file;
            the metrics are then those of what loads).
        on_epoch: ``(epoch, epochs, mean loss)`` after every epoch.

    Returns:
        ``(StudentModel, TrainResult)``; the model's metadata is filled in
        (:func:`student_metadata`).

    Raises:
        DistillDataError: an empty data set.
    """
    import torch

    if len(ds) == 0:
        raise DistillDataError("the data set has no decisions to train on")
    t0 = time.perf_counter()
    train_idx, held_idx = split_by_game(ds.game_id, seed, val_frac)
    feats = student_features(ds.windows, ds.frames, ds.role_is_veh, config)
    scaler = MinMaxScaler.fit(feats[train_idx])
    label, resid = ds.targets(config)
    if threads:
        torch.set_num_threads(int(threads))
    rng_state = torch.random.get_rng_state()
    was_det = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(bool(deterministic))
    try:
        torch.manual_seed(seed)
        net = make_student_net()
        x = torch.from_numpy(scaler.transform(feats[train_idx]))
        y = torch.from_numpy(label[train_idx])
        r = torch.from_numpy(resid[train_idx].astype(np.float32))
        losses = _fit(torch, net, x, y, r, epochs, seed, batch_size, lr, on_epoch)
        det_used = torch.are_deterministic_algorithms_enabled()
    finally:
        torch.use_deterministic_algorithms(was_det)
        torch.random.set_rng_state(rng_state)
    model = StudentModel(net.eval(), scaler, config=config)
    if half:
        quantise_half(model)
    seconds = time.perf_counter() - t0
    res = TrainResult(train_idx, held_idx, epochs, seconds, losses)
    res.train = evaluate_student(model, ds.take(train_idx), config=config, features=feats[train_idx])
    if held_idx.size:
        res.heldout = evaluate_student(model, ds.take(held_idx), config=config,
                                       features=feats[held_idx])
    model.metadata = student_metadata(ds, model, res, seed=seed, val_frac=val_frac,
                                      batch_size=batch_size, lr=lr, deterministic=det_used,
                                      half=half)
    return model, res


def _fit(torch, net, x, y, r, epochs, seed, batch_size, lr, on_epoch) -> list[float]:
    from torch import nn

    opt = torch.optim.Adam(net.parameters(), lr=lr)
    ce = nn.CrossEntropyLoss()
    gen = torch.Generator().manual_seed(seed)
    n = x.shape[0]
    losses: list[float] = []
    net.train()
    for ep in range(epochs):
        perm = torch.randperm(n, generator=gen)
        total = 0.0
        for s in range(0, n, batch_size):
            b = perm[s:s + batch_size]
            yb = y[b]
            logits, res = net(x[b])
            sel = res.gather(1, yb[:, None])[:, 0]
            loss = ce(logits, yb) + REG_WEIGHT * torch.mean((sel - r[b]) ** 2)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * b.shape[0]
        losses.append(total / max(n, 1))
        if on_epoch is not None:
            on_epoch(ep, epochs, losses[-1])
    net.eval()
    return losses


def student_metadata(ds: DistillDataset, model: StudentModel, res: TrainResult, *, seed: int,
                     val_frac: float, batch_size: int, lr: float, deterministic: bool,
                     half: bool) -> dict:
    """metadata.json content of a freshly trained student."""
    import torch

    from harness.version import __version__

    m = ds.meta
    sources = m.get("sources", [m])
    agents = sorted({s["agent"] for s in sources if s.get("agent")})
    cats = sorted({s["categories"] for s in sources if s.get("categories")})
    held_games = ds.game_id[res.heldout_idx]
    return {
        "kind": "student",
        "architecture": "LSTM(10,128,layers=2,dropout=0.2) -> intent FC64-ReLU-FC3, residual "
                        "FC64-ReLU-FC3 (Supp. Note 5.2)",
        "features": list(STUDENT_FEATURES), "modes": list(MODES), "window": 20,
        "residual": "normalised: (target - current) / role v_max (ped 3, veh 6 m/s); "
                    "v_tar = v_cur + r_sel * v_max",
        "con_threshold": CON_THRESHOLD,
        "source": m.get("source"),
        "sources": sources,
        "agent": ", ".join(agents) or None,
        "categories": ", ".join(cats) or None,
        "run_id": ", ".join(sorted({str(s["run_id"]) for s in sources if s.get("run_id")})) or None,
        "data_name": ", ".join(sorted({s["data_name"] for s in sources if s.get("data_name")})),
        "synthetic": bool(ds.synthetic),
        "dataset": {"path": m.get("path"), "n_decisions": len(ds),
                    "n_games": int(np.unique(ds.game_id.astype(str)).size)},
        "split": {"by": "game", "seed": seed, "val_frac": val_frac,
                  "n_train": int(res.train_idx.size), "n_heldout": int(res.heldout_idx.size),
                  "n_heldout_games": int(np.unique(held_games.astype(str)).size)},
        "training": {"epochs": res.epochs, "batch_size": batch_size, "lr": lr,
                     "optimizer": "Adam", "loss": f"cross-entropy + {REG_WEIGHT} x MSE on the "
                                                  "labelled mode's residual",
                     "seed": seed, "deterministic_algorithms": bool(deterministic),
                     "seconds": round(res.seconds, 1),
                     "epoch_losses": [round(v, 5) for v in res.losses],
                     "torch_threads": torch.get_num_threads()},
        "scaler": model.scaler.to_dict(),
        "metrics": {"heldout": res.heldout, "train": res.train},
        "hashes": {"dataset": ds.content_hash(),
                   "source_data": ", ".join(sorted({s["data_hash"] for s in sources
                                                    if s.get("data_hash")})),
                   "heldout_games": ids_hash(held_games), "model": model.hash},
        "weights_dtype": "float16" if half else "float32",
        "controller": asdict(DEFAULT_CONTROLLER),
        "code_version": __version__,
        "torch_version": torch.__version__,
    }
