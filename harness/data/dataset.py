"""In-memory form of a set of recorded games: columnar, ragged over frames.

The on-disk format (``games.csv`` + ``frames.csv``) is documented in docs/data-format.md and
read/written by :mod:`harness.data.io`. Real and synthetic games share this structure.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from harness.game import DEFAULT_CONFIG, GameConfig, simulate_actions

#: Required columns of games.csv, in order.
GAME_COLUMNS: tuple[str, ...] = ("game_id", "ped_x0", "veh_y0", "ped_v0", "veh_v0")
#: Optional, known columns of games.csv (any further column is kept as text).
GAME_OPTIONAL: tuple[str, ...] = (
    "position_condition", "speed_condition", "orientation", "ped_player", "veh_player", "trial",
)
#: Required and optional columns of frames.csv.
FRAME_COLUMNS: tuple[str, ...] = ("game_id", "frame", "ped_action", "veh_action")
FRAME_OPTIONAL: tuple[str, ...] = ("ped_x", "ped_v", "veh_y", "veh_v")
#: Optional target-speed columns of frames.csv (closed-loop games of target-speed players).
TARGET_COLUMNS: tuple[str, ...] = ("ped_target", "veh_target")


@dataclass
class Dataset:
    """N games; frames stored back to back, game i owning rows ``offsets[i]:offsets[i+1]``.

    Attributes:
        game_id: (N,) str.
        ped_x0, veh_y0, ped_v0, veh_v0: (N,) float initial states (m, m/s).
        meta: optional per-game text columns (position_condition, ..., any extra column),
            each an (N,) object array; "" where absent.
        offsets: (N + 1,) int64 frame-row offsets.
        ped_action, veh_action: (M,) int8 action codes (ACC 1, HOLD 0, DEC -1) per frame row.
        recorded: optional recorded states per frame row: keys ``ped_x, ped_v, veh_y, veh_v``.
        targets: optional tracked target speeds per frame row, keys ``ped_target,
            veh_target`` (NaN where the player pressed keys): a target-speed player (an LLM)
            lands exactly on its target, which the action codes alone cannot replay.
        name: a label for reports (e.g. "synthetic-v1 (seed 0)").
        synthetic: whether the games come from the synthetic human-proxy population.
        info: the rest of ``dataset.json`` (description, generator, seed, ...).
    """

    game_id: np.ndarray
    ped_x0: np.ndarray
    veh_y0: np.ndarray
    ped_v0: np.ndarray
    veh_v0: np.ndarray
    offsets: np.ndarray
    ped_action: np.ndarray
    veh_action: np.ndarray
    meta: dict[str, np.ndarray] = field(default_factory=dict)
    recorded: dict[str, np.ndarray] = field(default_factory=dict)
    targets: dict[str, np.ndarray] = field(default_factory=dict)
    name: str = "dataset"
    synthetic: bool = False
    info: dict[str, Any] = field(default_factory=dict)
    _index: dict[str, int] | None = field(default=None, repr=False, compare=False)
    _sim: object | None = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.game_id.shape[0])

    @property
    def n_frames(self) -> np.ndarray:
        """(N,) number of frame rows per game (terminal frame index + 1)."""
        return np.diff(self.offsets)

    def frame_index(self) -> np.ndarray:
        """(M,) within-game frame number of every frame row (0 = initial state)."""
        lens = self.n_frames
        return (np.arange(int(self.offsets[-1])) - np.repeat(self.offsets[:-1], lens)).astype(
            np.int64)

    def game_of_row(self) -> np.ndarray:
        """(M,) game row index of every frame row."""
        return np.repeat(np.arange(len(self)), self.n_frames)

    def index_of(self, game_id: str) -> int:
        """Row index of ``game_id``; KeyError with the id if unknown."""
        if self._index is None:
            self._index = {g: i for i, g in enumerate(self.game_id.tolist())}
        try:
            return self._index[game_id]
        except KeyError:
            raise KeyError(f"unknown game_id {game_id!r}") from None

    def frames_of(self, i: int) -> slice:
        """Frame-row slice of game ``i``."""
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))

    def padded_actions(self) -> tuple[np.ndarray, np.ndarray]:
        """(N, T_max) ped and veh action arrays, HOLD-padded after each game's rows."""
        n, lens = len(self), self.n_frames
        t_max = int(lens.max()) if n else 0
        pa = np.zeros((n, t_max), dtype=np.int8)
        va = np.zeros((n, t_max), dtype=np.int8)
        rows = np.repeat(np.arange(n), lens)
        cols = np.arange(self.offsets[-1]) - np.repeat(self.offsets[:-1], lens)
        pa[rows, cols] = self.ped_action
        va[rows, cols] = self.veh_action
        return pa, va

    def padded_targets(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(N, T_max) ped and veh target speeds, NaN-padded (``None, None`` without targets)."""
        if not self.targets:
            return None, None
        n, lens = len(self), self.n_frames
        t_max = int(lens.max()) if n else 0
        rows = np.repeat(np.arange(n), lens)
        cols = self.frame_index()
        out = []
        for k in TARGET_COLUMNS:
            a = np.full((n, t_max), np.nan)
            a[rows, cols] = self.targets[k]
            out.append(a)
        return out[0], out[1]

    def simulate(self, config: GameConfig = DEFAULT_CONFIG):
        """Re-simulate every game from its initial state and actions (cached).

        Returns:
            :class:`harness.game.BatchResult` with ``states`` (N, T_max + 1, 4).
        """
        if self._sim is None:
            pa, va = self.padded_actions()
            # the last recorded frame is terminal: its action is never applied
            lens = self.n_frames
            mask = np.arange(pa.shape[1])[None, :] >= (lens[:, None] - 1)
            pa = np.where(mask, 0, pa)
            va = np.where(mask, 0, va)
            pt, vt = self.padded_targets()
            self._sim = simulate_actions(self.ped_x0, self.veh_y0, self.ped_v0, self.veh_v0,
                                         pa, va, config, ped_targets=pt, veh_targets=vt)
        return self._sim

    def states(self, config: GameConfig = DEFAULT_CONFIG) -> np.ndarray:
        """(M, 4) simulated ped_x, ped_v, veh_y, veh_v per frame row, aligned with actions."""
        sim = self.simulate(config)
        lens = self.n_frames
        rows = np.repeat(np.arange(len(self)), lens)
        cols = np.arange(self.offsets[-1]) - np.repeat(self.offsets[:-1], lens)
        return sim.states[rows, cols]

    def subset(self, idx) -> Dataset:
        """A new Dataset with games ``idx`` (array of row indices or boolean mask)."""
        idx = np.arange(len(self))[np.asarray(idx)]
        lens = self.n_frames[idx]
        rows = np.concatenate([np.arange(self.offsets[i], self.offsets[i + 1]) for i in idx]) \
            if len(idx) else np.zeros(0, dtype=np.int64)
        return Dataset(
            game_id=self.game_id[idx], ped_x0=self.ped_x0[idx], veh_y0=self.veh_y0[idx],
            ped_v0=self.ped_v0[idx], veh_v0=self.veh_v0[idx],
            offsets=np.concatenate([[0], np.cumsum(lens)]).astype(np.int64),
            ped_action=self.ped_action[rows], veh_action=self.veh_action[rows],
            meta={k: v[idx] for k, v in self.meta.items()},
            recorded={k: v[rows] for k, v in self.recorded.items()},
            targets={k: v[rows] for k, v in self.targets.items()},
            name=self.name, synthetic=self.synthetic, info=dict(self.info),
        )

    def content_hash(self) -> str:
        """sha256 over initial states and actions (identifies the data in manifests)."""
        h = hashlib.sha256()
        h.update("\n".join(self.game_id.tolist()).encode())
        for a in (self.ped_x0, self.veh_y0, self.ped_v0, self.veh_v0):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(self.offsets, dtype=np.int64).tobytes())
        h.update(np.ascontiguousarray(self.ped_action, dtype=np.int8).tobytes())
        h.update(np.ascontiguousarray(self.veh_action, dtype=np.int8).tobytes())
        for k in sorted(self.targets):  # absent for key-press games: their hash is unchanged
            h.update(np.ascontiguousarray(self.targets[k], dtype=np.float64).tobytes())
        return h.hexdigest()


def dataset_from_actions(ped_x0, veh_y0, ped_v0, veh_v0, ped_actions, veh_actions, *,
                         game_id=None, meta: dict[str, np.ndarray] | None = None,
                         name: str = "dataset", synthetic: bool = False,
                         config: GameConfig = DEFAULT_CONFIG, ped_targets=None,
                         veh_targets=None) -> Dataset:
    """Build a :class:`Dataset` from initial states and (N, T) action arrays.

    Each game is simulated and cut at its terminal frame (frames 0..terminal are kept; the
    action on the terminal frame is kept as given but never applied). ``ped_targets`` /
    ``veh_targets``: (N, T) tracked target speeds of target-speed players (NaN elsewhere),
    kept as the data set's ``targets`` and honoured by the simulation.

    Raises:
        ValueError: if a game has not ended within the T frames given (naming it).
    """
    pa = np.asarray(ped_actions, dtype=np.int8)
    va = np.asarray(veh_actions, dtype=np.int8)
    tg = None if ped_targets is None and veh_targets is None else [
        np.full(pa.shape, np.nan) if t is None else np.asarray(t, float)
        for t in (ped_targets, veh_targets)]
    sim = simulate_actions(ped_x0, veh_y0, ped_v0, veh_v0, pa, va, config, record=False,
                           ped_targets=None if tg is None else tg[0],
                           veh_targets=None if tg is None else tg[1])
    n = pa.shape[0]
    ids = np.array([f"g{i:05d}" for i in range(n)] if game_id is None else
                   [str(g) for g in game_id], dtype=object)
    term = np.asarray(sim.terminal_frame, dtype=np.int64)
    if (term < 0).any():
        i = int(np.flatnonzero(term < 0)[0])
        raise ValueError(f"game {ids[i]!r} has not ended within {pa.shape[1]} frames")
    if (term >= pa.shape[1]).any():
        # the terminal frame's action is needed as a row: pad with HOLD
        extra = int(term.max()) + 1 - pa.shape[1]
        pa = np.pad(pa, ((0, 0), (0, extra)))
        va = np.pad(va, ((0, 0), (0, extra)))
        if tg is not None:
            tg = [np.pad(t, ((0, 0), (0, extra)), constant_values=np.nan) for t in tg]
    lens = term + 1
    mask = np.arange(pa.shape[1])[None, :] < lens[:, None]
    return Dataset(
        game_id=ids,
        ped_x0=np.asarray(ped_x0, float).reshape(-1).copy(),
        veh_y0=np.asarray(veh_y0, float).reshape(-1).copy(),
        ped_v0=np.asarray(ped_v0, float).reshape(-1).copy(),
        veh_v0=np.asarray(veh_v0, float).reshape(-1).copy(),
        offsets=np.concatenate([[0], np.cumsum(lens)]).astype(np.int64),
        ped_action=pa[mask], veh_action=va[mask],
        meta={k: np.asarray(v, dtype=object) for k, v in (meta or {}).items()},
        targets={} if tg is None else dict(zip(TARGET_COLUMNS, (t[mask] for t in tg),
                                               strict=True)),
        name=name, synthetic=synthetic,
    )


def random_policy_dataset(n_games: int, seed: int = 0, *, persist: float = 0.9,
                          config: GameConfig = DEFAULT_CONFIG) -> Dataset:
    """A random-policy data set for tests and benchmarks -- NOT a human-proxy population.

    Games cycle through the nine Table S3 conditions (``position_condition`` /
    ``speed_condition`` / ``orientation`` meta). Each player keeps its previous action with
    probability ``persist``, else draws hold / acc / dec with probabilities 0.6 / 0.28 / 0.12.
    Flagged ``synthetic``.
    """
    from harness.game import LEVELS, ORIENTATIONS, factorial_condition

    rng = np.random.default_rng(seed)
    conds = [factorial_condition(p, s) for p in LEVELS for s in LEVELS]
    pick = np.arange(n_games) % len(conds)
    ped_x0 = np.array([conds[i].ped_x0 for i in pick])
    veh_y0 = np.array([conds[i].veh_y0 for i in pick])
    ped_v0 = np.array([conds[i].ped_v0 for i in pick])
    veh_v0 = np.array([conds[i].veh_v0 for i in pick])
    t = config.max_frames + 1
    acts = []
    for _ in range(2):
        draw = rng.choice(np.array([0, 1, -1], dtype=np.int8), size=(n_games, t),
                          p=[0.6, 0.28, 0.12])
        keep = rng.random((n_games, t)) < persist
        keep[:, 0] = False
        a = draw.copy()
        for f in range(1, t):
            a[:, f] = np.where(keep[:, f], a[:, f - 1], draw[:, f])
        acts.append(a)
    meta = {
        "position_condition": np.array([conds[i].position_condition for i in pick], object),
        "speed_condition": np.array([conds[i].speed_condition for i in pick], object),
        "orientation": np.array([ORIENTATIONS[(i // 9) % 2] for i in range(n_games)], object),
    }
    return dataset_from_actions(ped_x0, veh_y0, ped_v0, veh_v0, acts[0], acts[1], meta=meta,
                                name=f"random-policy (seed {seed})", synthetic=True,
                                config=config)
