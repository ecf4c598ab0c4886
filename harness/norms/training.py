"""Training and evaluation of the outcome model (Supp. Note 6.3).

Every frame of a game inherits the game's terminal outcome as its label; games that end as
``timeout`` are excluded. Loss: cross-entropy over (P, V, C) with equal class weights. Adam,
lr 1e-3, batch 256, 25 epochs, seed 42, deterministic torch algorithms. Games are split 80/20
into training and held-out sets (seeded permutation of the eligible games), the scaler is
fitted on every frame of the training games. ``thin = k`` keeps every k-th frame (in-game
index f with f % k == 0, plus each game's terminal frame) of the training games as window ends
per epoch, to fit the CPU time budget (docs/outcome-model.md).
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from harness.data.games_csv import abandoned_mask
from harness.game import COLLISION, PED_FIRST, VEH_FIRST, category_codes
from harness.norms.entropy import (
    DT,
    PAPER_ENTROPY_THRESHOLD,
    cumulative_entropy,
    entropy_threshold,
    game_entropy,
    game_totals,
)
from harness.norms.features import Scaler, state_features, window_indices

SEED = 42
#: Bins of time before the end of the game used by the evaluation, s.
TIME_BINS: tuple[tuple[float, float], ...] = (
    (0.0, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, float("inf")),
)


def outcome_labels(outcome_codes) -> np.ndarray:
    """Class index 0/1/2 (P/V/C) per game from simulator outcome codes; -1 for others."""
    o = np.asarray(outcome_codes)
    lab = np.full(o.shape, -1, np.int64)
    lab[o == PED_FIRST], lab[o == VEH_FIRST], lab[o == COLLISION] = 0, 1, 2
    return lab


def split_games(game_ids, eligible, seed: int = SEED, val_frac: float = 0.2
                ) -> tuple[np.ndarray, np.ndarray]:
    """Seeded split by game: (train_idx, heldout_idx) row indices among ``eligible`` games."""
    idx = np.flatnonzero(np.asarray(eligible))
    perm = np.random.default_rng(seed).permutation(idx)
    n_val = int(round(val_frac * idx.size)) if idx.size > 1 else 0
    return np.sort(perm[n_val:]), np.sort(perm[:n_val])


def ids_hash(ids) -> str:
    """sha256 of the sorted game ids (identifies a split in metadata)."""
    return hashlib.sha256("\n".join(sorted(map(str, ids))).encode()).hexdigest()


def v_mean_of(states, config=None) -> float:
    """v_mean of eq. 2: mean of alpha*v over all frames and both players (m/s).

    alpha is 2 for the pedestrian and 1 for the vehicle; the two players' frames are pooled
    (equal counts), i.e. (mean(2 ped_v) + mean(veh_v)) / 2.
    """
    from harness.game import DEFAULT_CONFIG

    c = config or DEFAULT_CONFIG
    s = np.asarray(states, np.float64)
    return float((c.ped.svo_alpha * s[:, 1].mean() + c.veh.svo_alpha * s[:, 3].mean()) / 2.0)


def _rows_of(offsets, games) -> np.ndarray:
    offsets = np.asarray(offsets, np.int64)
    games = np.asarray(games, np.int64)
    lens = offsets[games + 1] - offsets[games]
    base = np.repeat(offsets[games], lens)
    return base + (np.arange(lens.sum()) - np.repeat(np.cumsum(lens) - lens, lens))


def _thin_rows(offsets, rows, k: int) -> np.ndarray:
    if k <= 1:
        return rows
    offsets = np.asarray(offsets, np.int64)
    g = np.searchsorted(offsets, rows, side="right") - 1
    f = rows - offsets[g]
    last = rows == offsets[g + 1] - 1
    return rows[(f % k == 0) | last]


@dataclass
class TrainResult:
    """What :func:`train_outcome_model` returns besides the model."""

    train_games: np.ndarray
    heldout_games: np.ndarray
    n_train_windows: int
    epochs: int
    seconds: float
    losses: list[float] = field(default_factory=list)
    heldout: dict = field(default_factory=dict)


def train_outcome_model(dataset, epochs: int = 25, thin: int = 1, seed: int = SEED,
                        val_frac: float = 0.2, batch_size: int = 256, lr: float = 1e-3,
                        threads: int | None = None,
                        on_step: Callable[[int, int, int, float], None] | None = None,
                        states=None, deterministic: bool = True,
                        include_abandoned: bool = False):
    """Train the outcome model on a :class:`harness.data.Dataset` (Supp. Note 6.3).

    Args:
        dataset: the games (timeouts are excluded, and games flagged ``abandoned`` in
            games.csv unless ``include_abandoned``).
        epochs: passes over the training windows (paper: 25).
        thin: keep every k-th frame of each training game as a window end (1 = all).
        seed: seeds the split, shuffling, initialisation and dropout (paper: 42).
        val_frac: held-out fraction of games.
        threads: ``torch.set_num_threads`` (default: leave as is).
        on_step: callback ``(epoch, step, steps_per_epoch, loss)`` after every batch.
        states: precomputed ``dataset.states()`` (optional).
        deterministic: ``torch.use_deterministic_algorithms(True)`` during training (the
            previous setting is restored afterwards). On CPU it costs nothing measurable
            (benchmarks/bench_outcome.py).
        include_abandoned: train on abandoned games too (docs/data-format.md).

    Returns:
        ``(OutcomeModel, TrainResult)``; the model's metadata holds split, metrics, v_mean and
        the recomputed entropy threshold (:func:`model_metadata`).
    """
    import torch
    from torch import nn

    from harness.norms.outcome_model import OutcomeModel, OutcomeNet

    t0 = time.perf_counter()
    if threads:
        torch.set_num_threads(int(threads))
    torch.manual_seed(seed)
    np.random.seed(seed)
    was_det = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(bool(deterministic))
    try:
        net, res_parts = _fit(torch, nn, OutcomeNet, dataset, epochs, thin, seed, val_frac,
                              batch_size, lr, on_step, states, include_abandoned)
    finally:
        deterministic_used = torch.are_deterministic_algorithms_enabled()
        torch.use_deterministic_algorithms(was_det)
    scaler, train_g, held_g, labels_game, states, n, losses = res_parts
    model = OutcomeModel(net, scaler)
    seconds = time.perf_counter() - t0
    res = TrainResult(train_g, held_g, int(n), epochs, seconds, losses)
    offsets = dataset.offsets
    probs_all = model.predict_states(states, offsets)
    if held_g.size:
        res.heldout = evaluate_probs(probs_all, dataset, held_g, labels_game)
    model.metadata = model_metadata(dataset, model, res, thin, seed, val_frac, probs_all,
                                    states, batch_size, lr)
    model.metadata["training"]["deterministic_algorithms"] = deterministic_used
    return model, res


def _fit(torch, nn, OutcomeNet, dataset, epochs, thin, seed, val_frac, batch_size, lr, on_step,
         states, include_abandoned=False):
    sim = dataset.simulate()
    labels_game = outcome_labels(sim.outcome)
    eligible = labels_game >= 0
    if not include_abandoned:  # a player left: the rest of the game is not a person's play
        eligible &= ~abandoned_mask(dataset.meta, len(dataset))
    train_g, held_g = split_games(dataset.game_id, eligible, seed, val_frac)
    if train_g.size == 0:
        raise ValueError(f"data set {dataset.name!r}: no game with a ped_first / veh_first / "
                         f"collision outcome to train on")
    states = dataset.states() if states is None else states
    offsets = dataset.offsets
    feats_raw = state_features(states)
    train_rows_all = _rows_of(offsets, train_g)
    scaler = Scaler.fit(feats_raw[train_rows_all])
    feats = torch.from_numpy(scaler.transform(feats_raw))
    row_game = np.repeat(np.arange(len(dataset)), dataset.n_frames)
    row_label = torch.from_numpy(labels_game[row_game])
    rows = _thin_rows(offsets, train_rows_all, thin)
    win = torch.from_numpy(window_indices(offsets, rows))

    net = OutcomeNet()
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    loss_fn = nn.CrossEntropyLoss()
    gen = torch.Generator().manual_seed(seed)
    n = rows.shape[0]
    steps = (n + batch_size - 1) // batch_size
    losses: list[float] = []
    net.train()
    for ep in range(epochs):
        perm = torch.randperm(n, generator=gen)
        total = 0.0
        for s in range(steps):
            b = perm[s * batch_size:(s + 1) * batch_size]
            wi = win[b]
            xb = feats[wi]
            yb = row_label[wi[:, -1]]
            opt.zero_grad(set_to_none=True)
            loss = loss_fn(net(xb), yb)
            loss.backward()
            opt.step()
            lv = float(loss.detach())
            total += lv * b.shape[0]
            if on_step is not None:
                on_step(ep, s, steps, lv)
        losses.append(total / max(n, 1))
    net.eval()
    return net, (scaler, train_g, held_g, labels_game, states, n, losses)


def model_metadata(dataset, model, res: TrainResult, thin: int, seed: int, val_frac: float,
                   probs_all, states, batch_size: int, lr: float) -> dict:
    """metadata.json content of a freshly trained model."""
    import torch

    from harness.version import __version__

    sim = dataset.simulate()
    h = game_entropy(probs_all)
    cum = game_totals(cumulative_entropy(h, dataset.offsets, DT), dataset.offsets)
    cats = category_codes(sim.outcome, sim.ped_score, sim.veh_score)
    try:
        thr = entropy_threshold(cum, cats)
    except ValueError:
        thr = None
    return {
        "architecture": "LSTM(8,128,layers=2,dropout=0.2)-Linear(64)-ReLU-Dropout(0.1)-Linear(3)",
        "hidden": 128, "head": 64, "window": 20,
        "classes": ["ped_first", "veh_first", "collision"],
        "dataset": {"name": dataset.name, "content_hash": dataset.content_hash(),
                    "synthetic": bool(dataset.synthetic), "n_games": len(dataset),
                    "n_frames": int(dataset.offsets[-1])},
        "split": {"seed": seed, "val_frac": val_frac, "n_train_games": int(res.train_games.size),
                  "n_heldout_games": int(res.heldout_games.size),
                  "n_excluded_timeout": int(len(dataset) - res.train_games.size
                                            - res.heldout_games.size),
                  "heldout_ids_hash": ids_hash(dataset.game_id[res.heldout_games])},
        "training": {"epochs": res.epochs, "thin": thin, "n_train_windows": res.n_train_windows,
                     "batch_size": batch_size, "lr": lr, "optimizer": "Adam",
                     "loss": "cross-entropy, equal class weights", "seconds": round(res.seconds, 1),
                     "epoch_losses": [round(v, 5) for v in res.losses],
                     "torch_threads": torch.get_num_threads()},
        "metrics": res.heldout,
        "v_mean": v_mean_of(states),
        "entropy_threshold": thr,
        "entropy_threshold_rule": "(Q3 of C1-C2 + Q1 of C3-C4) / 2 of per-game cumulative "
                                  "entropy, all games of the training data set",
        "paper_entropy_threshold": PAPER_ENTROPY_THRESHOLD,
        "code_version": __version__,
        "torch_version": torch.__version__,
    }


def _ece(probs, y, n_bins: int = 10) -> float:
    conf = probs.max(axis=1)
    correct = probs.argmax(axis=1) == y
    bins = np.minimum((conf * n_bins).astype(int), n_bins - 1)
    ece = 0.0
    for b in range(n_bins):
        m = bins == b
        if m.any():
            ece += m.mean() * abs(correct[m].mean() - conf[m].mean())
    return float(ece)


def _metrics(p, p1, y) -> dict:
    eps = 1e-7
    n = int(y.size)
    if n == 0:
        return {"n": 0}
    pick = np.arange(n), y
    return {"n": n, "accuracy": float((p.argmax(1) == y).mean()),
            "log_loss_T4": float(-np.log(np.clip(p[pick], eps, 1)).mean()),
            "log_loss_T1": float(-np.log(np.clip(p1[pick], eps, 1)).mean()),
            "ece_T4": _ece(p, y), "ece_T1": _ece(p1, y)}


def evaluate_probs(probs, dataset, games, labels_game=None, probs_t1=None) -> dict:
    """Held-out metrics of per-frame probabilities: overall and by time before the game's end.

    Args:
        probs: (M, 3) probabilities at T = 4 for every frame row of ``dataset``.
        games: row indices of the games to score.
        probs_t1: (M, 3) probabilities at T = 1 (default: recovered from ``probs``, since
            softmax(z/4) determines softmax(z) up to numerical precision).

    Returns:
        ``{"overall": {...}, "by_time_to_end": {"0-0.5s": {...}, ...}}`` with accuracy,
        log-loss and ECE (10 bins) at T = 4 and T = 1.
    """
    if labels_game is None:
        labels_game = outcome_labels(dataset.simulate().outcome)
    offsets = dataset.offsets
    rows = _rows_of(offsets, games)
    p = np.asarray(probs)[rows].astype(np.float64)
    if probs_t1 is None:
        # p_T1 ∝ p_T4^4 (z/4 -> z)
        q = np.clip(p, 1e-30, 1.0) ** 4
        p1 = q / q.sum(axis=1, keepdims=True)
    else:
        p1 = np.asarray(probs_t1)[rows].astype(np.float64)
    g = np.searchsorted(offsets, rows, side="right") - 1
    y = labels_game[g]
    keep = y >= 0
    p, p1, y, rows, g = p[keep], p1[keep], y[keep], rows[keep], g[keep]
    t_to_end = (offsets[g + 1] - 1 - rows) * DT
    out = {"overall": _metrics(p, p1, y), "by_time_to_end": {}}
    for lo, hi in TIME_BINS:
        m = (t_to_end >= lo - 1e-9) & (t_to_end < hi - 1e-9)
        name = f"{lo:g}-{hi:g}s" if np.isfinite(hi) else f">{lo:g}s"
        out["by_time_to_end"][name] = _metrics(p[m], p1[m], y[m])
    m = t_to_end < 1.0 - 1e-9
    out["last_1s"] = _metrics(p[m], p1[m], y[m])
    return out
