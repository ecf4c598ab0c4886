"""Keyframe extraction and ordering for the open-loop evaluation (Methods 4.2).

Three kinds of keyframe, per role (each player's own action stream):

* ``acc``: the player's action goes hold -> acc; the keyframe is the first ``acc`` frame;
* ``dec``: hold -> dec; the keyframe is the first ``dec`` frame;
* ``con``: one random frame of every hold run longer than 20 frames, chosen among the frames
  that are at least 20 frames into the run (so the 1-s history before the keyframe is all hold,
  and the player's decision at the keyframe is still hold).

Rules (docs/data-format.md, docs/decisions.md): frame 0 is never an acc/dec keyframe (there is
no earlier action to transition from); a hold run may start at frame 0. The terminal frame's
action is never applied, so it is neither a keyframe nor part of a run. No margin to the game
end is required: the open loop scores the 40 frames after the keyframe and, where the
recording ends first, the opponent holds its last speed (docs/decisions.md "Data").

The three kinds are sampled 1:1:1 through ONE seeded order (:func:`keyframe_order`): each kind
shuffled, then interleaved round-robin acc, dec, con. A sample of ``count`` keyframes is the
first ``count`` of that order, so every prefix stays within one of 1:1:1 and a small run is a
prefix of a full one.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.data.dataset import Dataset
from harness.data.games_csv import abandoned_mask
from harness.game import ACC, DEC, HOLD
from harness.types import ROLES, KeyframeKind, Role

KINDS: tuple[KeyframeKind, KeyframeKind, KeyframeKind] = ("acc", "dec", "con")
#: A constant-speed run must be longer than this many frames (Methods 4.2).
CON_MIN_RUN = 20
KEYFRAME_COLUMNS: tuple[str, ...] = ("game_id", "frame", "role", "kind", "keyframe_id")


def keyframe_id(game_id: str, frame: int, role: str) -> str:
    """Stable id of a keyframe: ``"{game_id}:{frame}:{role}"``."""
    return f"{game_id}:{frame}:{role}"


@dataclass(frozen=True, slots=True)
class Keyframe:
    """One keyframe: the player ``role`` of game ``game_id`` is replaced from ``frame`` on."""

    game_id: str
    frame: int
    role: Role
    kind: KeyframeKind

    @property
    def id(self) -> str:
        """``"{game_id}:{frame}:{role}"``."""
        return keyframe_id(self.game_id, self.frame, self.role)


@dataclass(frozen=True)
class KeyframeCandidates:
    """All candidate keyframes of a data set, columnar, sorted by (game, frame, role).

    Attributes:
        game_id: (K,) str; ``game_index`` (K,) row in the data set; ``frame`` (K,) int;
        role: (K,) 0 = ped, 1 = veh; ``kind``: (K,) 0 = acc, 1 = dec, 2 = con.
    """

    game_id: np.ndarray
    game_index: np.ndarray
    frame: np.ndarray
    role: np.ndarray
    kind: np.ndarray

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    def counts(self) -> dict[str, int]:
        """Candidates per kind."""
        return {k: int(np.count_nonzero(self.kind == i)) for i, k in enumerate(KINDS)}

    def keyframes(self, idx=None) -> list[Keyframe]:
        """As :class:`Keyframe` objects (all, or rows ``idx`` in that order)."""
        idx = np.arange(len(self)) if idx is None else np.asarray(idx, dtype=np.int64)
        return [Keyframe(str(self.game_id[i]), int(self.frame[i]), ROLES[self.role[i]],
                         KINDS[self.kind[i]]) for i in idx.tolist()]


def _role_candidates(ds: Dataset, actions: np.ndarray, rng: np.random.Generator,
                     min_run: int):
    """(rows, kind) candidates of one role's action stream, vectorised over all frame rows."""
    m = int(ds.offsets[-1])
    a = np.asarray(actions, dtype=np.int8)
    last = np.zeros(m, dtype=bool)
    last[ds.offsets[1:] - 1] = True  # terminal rows: action never applied
    first = np.zeros(m, dtype=bool)
    first[ds.offsets[:-1][ds.n_frames > 0]] = True
    prev = np.empty(m, dtype=np.int8)
    prev[0:1] = HOLD
    prev[1:] = a[:-1]
    trans_ok = ~first & ~last & (prev == HOLD)
    acc_rows = np.flatnonzero(trans_ok & (a == ACC))
    dec_rows = np.flatnonzero(trans_ok & (a == DEC))
    # hold runs; the terminal row is never hold, so a run cannot cross a game boundary
    hold = (a == HOLD) & ~last
    start = hold & ~np.concatenate([[False], hold[:-1]])
    end = hold & ~np.concatenate([hold[1:], [False]])
    s = np.flatnonzero(start)
    e = np.flatnonzero(end) + 1  # exclusive
    lens = e - s
    long = lens > min_run
    s, lens = s[long], lens[long]
    span = lens - min_run  # eligible offsets min_run .. len-1
    pick = s + min_run + np.floor(rng.random(len(s)) * span).astype(np.int64)
    con_rows = pick
    rows = np.concatenate([acc_rows, dec_rows, con_rows])
    kind = np.concatenate([np.zeros(len(acc_rows), np.int8), np.ones(len(dec_rows), np.int8),
                           np.full(len(con_rows), 2, np.int8)])
    return rows, kind


def extract_candidates(ds: Dataset, seed: int = 0, *, min_run: int = CON_MIN_RUN,
                       include_abandoned: bool = False) -> KeyframeCandidates:
    """Every acc / dec transition and one constant-speed frame per long hold run (Methods 4.2).

    Args:
        ds: the games.
        seed: seeds the choice of the frame inside each hold run.
        min_run: a hold run must be longer than this (20 frames = 1 s); the chosen frame is at
            least ``min_run`` frames into the run.
        include_abandoned: keep the games flagged ``abandoned`` in games.csv (a player left:
            their inputs are not a person's decisions); excluded by default. The candidates
            of the other games are the same either way (the draws are made over all games).
    """
    rng = np.random.default_rng([int(seed), 0x4B46])
    all_rows, all_kind, all_role = [], [], []
    for r, acts in enumerate((ds.ped_action, ds.veh_action)):
        rows, kind = _role_candidates(ds, acts, rng, min_run)
        all_rows.append(rows)
        all_kind.append(kind)
        all_role.append(np.full(len(rows), r, np.int8))
    rows = np.concatenate(all_rows)
    kind = np.concatenate(all_kind)
    role = np.concatenate(all_role)
    order = np.lexsort((role, rows))
    rows, kind, role = rows[order], kind[order], role[order]
    game = ds.game_of_row()[rows] if len(rows) else np.zeros(0, np.int64)
    frame = ds.frame_index()[rows] if len(rows) else np.zeros(0, np.int64)
    if not include_abandoned:
        keep = ~abandoned_mask(ds.meta, len(ds))[game]
        game, frame, role, kind = game[keep], frame[keep], role[keep], kind[keep]
    return KeyframeCandidates(game_id=ds.game_id[game], game_index=game, frame=frame,
                              role=role, kind=kind)


def keyframe_order(candidates: KeyframeCandidates | Sequence[Keyframe],
                   seed: int = 0) -> list[Keyframe]:
    """ONE seeded order over keyframes: each kind shuffled, then interleaved acc, dec, con.

    Every prefix of length 3m holds m of each kind while all three kinds last; once a kind is
    exhausted the round-robin continues over the others, so every keyframe appears once.

    Args:
        candidates: keyframes (a :class:`KeyframeCandidates` or a sequence of
            :class:`Keyframe`); the result depends only on their set and the seed.
        seed: the shuffle seed.
    """
    if isinstance(candidates, KeyframeCandidates):
        items = candidates.keyframes()
    else:
        items = list(candidates)
    rng = np.random.default_rng([int(seed), 0x4F52])
    pools: list[list[Keyframe]] = []
    for k in KINDS:
        pool = sorted((kf for kf in items if kf.kind == k),
                      key=lambda kf: (kf.game_id, kf.frame, kf.role))
        perm = rng.permutation(len(pool))
        pools.append([pool[i] for i in perm.tolist()])
    out: list[Keyframe] = []
    longest = max((len(p) for p in pools), default=0)
    for j in range(longest):
        for p in pools:
            if j < len(p):
                out.append(p[j])
    return out


class KeyframeShortageError(ValueError):
    """The data cannot supply the requested count at 1:1:1.

    Attributes:
        requested: the count asked for; ``available``: the most a 1:1:1 sample can hold;
        counts: candidates per kind.
    """

    def __init__(self, requested: int, available: int, counts: dict[str, int]):
        self.requested, self.available, self.counts = requested, available, counts
        super().__init__(
            f"the data supplies at most {available} keyframes at 1:1:1 "
            f"(candidates: acc {counts['acc']}, dec {counts['dec']}, con {counts['con']}); "
            f"{requested} requested")


def max_balanced(counts: dict[str, int]) -> int:
    """Largest prefix of :func:`keyframe_order` whose per-kind counts differ by at most one:
    3 min + (number of kinds with more than the minimum)."""
    m = min(counts[k] for k in KINDS)
    return 3 * m + sum(1 for k in KINDS if counts[k] > m)


def sample_keyframes(source: Dataset | KeyframeCandidates, count: int | None, seed: int = 0, *,
                     allow_fewer: bool = False) -> list[Keyframe]:
    """Sample ``count`` keyframes 1:1:1 (Methods 4.2: 6,924 in the paper), in their order.

    The sample is the first ``count`` of :func:`keyframe_order` over all candidates, so per-kind
    counts differ by at most one (the remainder goes to acc, then dec, where they last) and a smaller count gives
    a prefix of a larger one with the same seed.

    Args:
        source: a data set (candidates extracted with ``seed``) or candidates.
        count: keyframes wanted; ``None`` = as many as 1:1:1 allows.
        seed: the seed of extraction and order.
        allow_fewer: return the largest 1:1:1 sample instead of raising when short.

    Raises:
        KeyframeShortageError: the data cannot supply ``count`` at 1:1:1.
    """
    cands = source if isinstance(source, KeyframeCandidates) else extract_candidates(source, seed)
    counts = cands.counts()
    avail = max_balanced(counts)
    if count is None:
        count = avail
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    if count > avail:
        if not allow_fewer:
            raise KeyframeShortageError(count, avail, counts)
        count = avail
    return keyframe_order(cands, seed)[:count]


def write_keyframes(keyframes: Sequence[Keyframe], path: str | Path) -> Path:
    """Write keyframes in order to a CSV with ``game_id, frame, role, kind, keyframe_id``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(KEYFRAME_COLUMNS)
        for kf in keyframes:
            w.writerow([kf.game_id, kf.frame, kf.role, kf.kind, kf.id])
    return path


def read_keyframes(path: str | Path, ds: Dataset | None = None) -> list[Keyframe]:
    """Read a keyframe file in its order, validated (against ``ds`` when given: the game
    exists and ``0 <= frame <`` its terminal frame).

    Raises:
        DataFormatError: naming file, line and column.
    """
    from harness.data.io import DataFormatError

    path = Path(path)
    if not path.is_file():
        raise DataFormatError(path, None, None, "file not found")
    out: list[Keyframe] = []
    seen: dict[str, int] = {}
    data = path.read_bytes()
    try:
        data.decode("utf-8-sig")
    except UnicodeDecodeError as e:  # named by file and line, not a codec's bare message
        raise DataFormatError(path, data[:e.start].count(b"\n") + 1, None,
                              f"not UTF-8 text (byte 0x{data[e.start]:02x}); save the "
                              "keyframes file as UTF-8") from None
    with path.open(newline="", encoding="utf-8-sig") as fh:
        r = csv.DictReader(fh)
        header = r.fieldnames or []
        for col in KEYFRAME_COLUMNS[:4]:
            if col not in header:
                raise DataFormatError(path, 1, col, "missing required column")
        for row in r:
            line = r.line_num
            gid = row["game_id"]
            if not gid:
                raise DataFormatError(path, line, "game_id", "empty required value")
            try:
                frame = int(row["frame"])
            except (TypeError, ValueError):
                raise DataFormatError(path, line, "frame",
                                      f"not an integer: {row['frame']!r}") from None
            if row["role"] not in ROLES:
                raise DataFormatError(path, line, "role",
                                      f"unknown role {row['role']!r}; expected ped or veh")
            if row["kind"] not in KINDS:
                raise DataFormatError(path, line, "kind",
                                      f"unknown kind {row['kind']!r}; expected acc, dec or con")
            kf = Keyframe(gid, frame, row["role"], row["kind"])  # type: ignore[arg-type]
            if kf.id in seen:
                raise DataFormatError(path, line, None,
                                      f"duplicate keyframe {kf.id} (line {seen[kf.id]})")
            seen[kf.id] = line
            if ds is not None:
                try:
                    i = ds.index_of(gid)
                except KeyError:
                    raise DataFormatError(path, line, "game_id",
                                          f"unknown game_id {gid!r}") from None
                if not 0 <= frame < int(ds.n_frames[i]) - 1:
                    raise DataFormatError(
                        path, line, "frame",
                        f"frame {frame} outside 0..{int(ds.n_frames[i]) - 2} of game {gid!r}")
            out.append(kf)
    return out


__all__ = [
    "CON_MIN_RUN", "KEYFRAME_COLUMNS", "KINDS", "Keyframe", "KeyframeCandidates",
    "KeyframeShortageError", "extract_candidates", "keyframe_id", "keyframe_order",
    "max_balanced", "read_keyframes", "sample_keyframes", "write_keyframes",
]
