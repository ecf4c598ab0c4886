"""Per-frame norm metrics of games (Methods 4.3): outcome probabilities, game entropy,
cumulative entropy, SVO angles and their sum, plus the cache of recorded frames' outcomes.

:func:`augmented_fields` works on arbitrary state sequences (recorded or simulated), so the
open loop builds the HSN prompt's augmented snapshot (Fig. S5) from the same code as
``harness norms frames``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from harness.game import DEFAULT_CONFIG, GameConfig
from harness.norms import recorded_store
from harness.norms.entropy import DT, cumulative_entropy, game_entropy
from harness.norms.svo import svo_angles

#: Column order of ``harness norms frames`` (angles in degrees, entropy in bits / bit·s).
FRAME_COLUMNS: tuple[str, ...] = (
    "game_id", "frame", "t", "p_ped", "p_veh", "p_col", "entropy", "cum_entropy",
    "svo_ped", "svo_veh", "svo_sum",
)


def augmented_fields(probs, states, init, offsets=None, frame0=0, cum_entropy0=0.0,
                     v_mean: float | None = None, config: GameConfig = DEFAULT_CONFIG
                     ) -> dict[str, np.ndarray]:
    """Norm fields per frame row for state sequences of one or many games.

    Args:
        probs: (M, 3) outcome probabilities (p_P, p_V, p_C), temperature applied.
        states: (M, 4) ped_x, ped_v, veh_y, veh_v per row, games back to back.
        init: the games' initial states ``(ped_x0, veh_y0, ped_v0, veh_v0)``, each scalar or
            (N,) (SVO's distance travelled and its t = 0 fallback, eq. 2).
        offsets: (N + 1,) row offsets; ``None`` = one game.
        frame0: (N,) or scalar in-game frame index of each sequence's first row (a sequence
            may start mid-game, e.g. simulated frames after a keyframe): t = (frame0 + i) dt.
        cum_entropy0: (N,) or scalar cumulative entropy accumulated before the first row,
            bit·s (0 for a sequence from the game's start).
        v_mean: eq. 2's v_mean (m/s; default the config's 3.0; pass ``model.v_mean``).

    Returns:
        dict of (M,) arrays: ``frame, t, p_ped, p_veh, p_col, entropy, cum_entropy, svo_ped,
        svo_veh, svo_sum`` (degrees for the angles).
    """
    p = np.asarray(probs, np.float64)
    s = np.asarray(states, np.float64)
    m = s.shape[0]
    if p.shape != (m, 3):
        raise ValueError(f"probs must have shape ({m}, 3) to match states, got {p.shape}")
    if offsets is None:
        offsets = np.array([0, m], np.int64)
    offsets = np.asarray(offsets, np.int64)
    lens = np.diff(offsets)
    n = lens.shape[0]
    game = np.repeat(np.arange(n), lens)
    f0 = np.broadcast_to(np.asarray(frame0, np.int64), (n,))
    frame = f0[game] + (np.arange(m) - offsets[game])
    t = frame * config.dt
    h = game_entropy(p)
    cum = cumulative_entropy(h, offsets, config.dt, np.broadcast_to(
        np.asarray(cum_entropy0, np.float64), (n,)))
    px0, vy0, pv0, vv0 = (np.broadcast_to(np.asarray(a, np.float64), (n,))[game] for a in init)
    svo_ped, svo_veh, svo_sum = svo_angles(s[:, 0], s[:, 1], s[:, 2], s[:, 3], t, px0, vy0, pv0, vv0,
                            config, v_mean)
    return {"frame": frame, "t": t, "p_ped": p[:, 0], "p_veh": p[:, 1], "p_col": p[:, 2],
            "entropy": h, "cum_entropy": cum, "svo_ped": svo_ped, "svo_veh": svo_veh, "svo_sum": svo_sum}


class RecordedOutcomes:
    """Outcome probabilities of every recorded frame row of a data set, computed once.

    ``probs[r]`` is the model's (p_P, p_V, p_C) for the window ending at frame row ``r``
    (rows as in :class:`harness.data.Dataset`). With ``cache_dir`` the array is persisted as
    ``outcomes-<data hash[:16]>-<model hash[:16]>.npz`` and reused; with ``cache_dir`` and no
    cached file, the package's shipped outputs of the same key are read, checked
    (:mod:`harness.norms.recorded_store`; ``shipped=None``: never) and cached. Computing it
    takes minutes for a full data set (about 443,000 windows): ``progress(rows done, rows)``
    reports it, and :meth:`cached` / :meth:`shipped` say beforehand whether it will be needed.

    Attributes:
        probs: (M, 3) float32.
        states: (M, 4) float64 re-simulated states.
        key: the cache key.
    """

    def __init__(self, dataset, model, cache_dir=None, progress=None, *,
                 shipped: Path | None | bool = True) -> None:
        self.dataset = dataset
        self.model = model
        self.states = dataset.states()
        self.key = recorded_store.outcomes_key(dataset.content_hash(), model.hash)
        path = Path(cache_dir) / f"{self.key}.npz" if cache_dir is not None else None
        n = int(dataset.offsets[-1])
        probs = None
        if path is not None and path.is_file():
            with np.load(path) as z:
                if z["probs"].shape == (n, 3):
                    probs = z["probs"]
        if probs is None and cache_dir is not None:  # shipped (the default population)
            probs = recorded_store.read_shipped(
                self.key, n, recorded_store.SHIPPED_DIR if shipped is True else shipped or None)
            if probs is not None and recorded_store.verify_sample(
                    model, self.states, dataset.offsets, probs) > recorded_store.SAMPLE_ATOL:
                probs = None  # this machine's model disagrees: compute every row
        if probs is None:
            probs = model.predict_states(self.states, dataset.offsets, progress=progress)
        if path is not None and not path.is_file():
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp.npz")
            np.savez(tmp, probs=probs)
            tmp.replace(path)
        self.probs = probs
        self._fields: dict[str, np.ndarray] | None = None

    @staticmethod
    def cached(dataset, model, cache_dir) -> bool:
        """Whether the outputs of ``dataset`` under ``model`` are already in ``cache_dir``."""
        key = recorded_store.outcomes_key(dataset.content_hash(), model.hash)
        return cache_dir is not None and (Path(cache_dir) / f"{key}.npz").is_file()

    @staticmethod
    def shipped(dataset, model) -> bool:
        """Whether the package ships the outputs of ``dataset`` under ``model`` (checked when
        they are read: :mod:`harness.norms.recorded_store`)."""
        key = recorded_store.outcomes_key(dataset.content_hash(), model.hash)
        return recorded_store.is_shipped(key, recorded_store.SHIPPED_DIR)

    def game(self, i: int) -> np.ndarray:
        """(n_frames_i, 3) probabilities of game ``i``'s rows."""
        return self.probs[self.dataset.frames_of(i)]

    def fields(self) -> dict[str, np.ndarray]:
        """:func:`augmented_fields` of every recorded row (cached)."""
        if self._fields is None:
            ds = self.dataset
            self._fields = augmented_fields(
                self.probs, self.states, (ds.ped_x0, ds.veh_y0, ds.ped_v0, ds.veh_v0),
                ds.offsets, v_mean=self.model.v_mean)
        return self._fields


def frames_table(dataset, model, games=None, recorded: RecordedOutcomes | None = None
                 ) -> dict[str, np.ndarray]:
    """Per-frame norm metrics (:data:`FRAME_COLUMNS`) for games of a data set.

    Args:
        games: game ids to include (default all), in the given order.
        recorded: reuse a :class:`RecordedOutcomes` of the full data set.
    """
    if games is not None:
        idx = np.array([dataset.index_of(g) for g in games], np.int64)
        dataset = dataset.subset(idx)
        recorded = None
    rec = recorded or RecordedOutcomes(dataset, model)
    f = rec.fields()
    gid = np.repeat(dataset.game_id, dataset.n_frames)
    return {"game_id": gid, **{k: f[k] for k in FRAME_COLUMNS[1:]}}


def write_frames_csv(table: dict[str, np.ndarray], path) -> Path:
    """Write a :func:`frames_table` as CSV (probabilities 6 decimals, angles 4)."""
    import csv

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = FRAME_COLUMNS
    fmt = {"frame": "{:d}", "t": "{:.2f}", "p_ped": "{:.6f}", "p_veh": "{:.6f}",
           "p_col": "{:.6f}", "entropy": "{:.6f}", "cum_entropy": "{:.6f}",
           "svo_ped": "{:.4f}", "svo_veh": "{:.4f}", "svo_sum": "{:.4f}"}
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        arrays = [table[c] for c in cols]
        for i in range(len(arrays[0])):
            w.writerow([str(arrays[0][i])] + [fmt[c].format(int(a[i]) if c == "frame"
                                                            else float(a[i]))
                                              for c, a in zip(cols[1:], arrays[1:], strict=True)])
    return path


__all__ = ["FRAME_COLUMNS", "DT", "augmented_fields", "RecordedOutcomes", "frames_table",
           "write_frames_csv"]
