"""The distillation data set: one decision per row, from a run's decision log or from recorded
games, in one format (docs/distill.md).

A data-set directory holds::

    decisions.csv   one row per decision (inspectable): game_id, keyframe_id, decision_index,
                    frame, role, kind, category, current_speed, target_speed, residual, label
    windows.npz     states (n, 20, 4) ped_x, ped_v, veh_y, veh_v of the 20 frames before and at
                    each decision (as the decider saw them), frames (n, 20) their indices
    dataset.json    where the decisions come from (run / data, agent, categories, hashes, counts)

``residual`` is (target - current) / the role's v_max and ``label`` the action mode (Con / Acc /
Dec, Supp. Note 5.3); both are derived from the speeds and only written for reading. Rows of
the CSV and of the npz arrays correspond one to one, so data sets can be concatenated
(:meth:`DistillDataset.concat`) to train on a mix.
"""

from __future__ import annotations

import csv
import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness.game import DEFAULT_CONFIG, GameConfig
from harness.policies.student_net import MODES, WINDOW, decision_targets
from harness.types import role_name

CSV_FILE, WINDOWS_FILE, META_FILE = "decisions.csv", "windows.npz", "dataset.json"
CSV_COLUMNS: tuple[str, ...] = (
    "game_id", "keyframe_id", "decision_index", "frame", "role", "kind", "category",
    "current_speed", "target_speed", "residual", "label",
)
FORMAT_VERSION = 1


class DistillDataError(ValueError):
    """A distillation data set or its source that cannot be used (message names the file)."""


@dataclass
class DistillDataset:
    """n decisions with the windows their deciders saw.

    Attributes:
        windows: (n, 20, 4) float64 states, oldest first, ending at the decision frame.
        frames: (n, 20) int64 the window frames' indices in their games (left-padded with 0).
        role_is_veh: (n,) the decider's role.
        current_speed, target_speed: (n,) m/s.
        game_id: (n,) str, the game (the held-out split groups by it).
        keyframe_id: (n,) str; decision_index: (n,) int (0 at the keyframe, 1.. every 0.5 s).
        kind: (n,) str, the keyframe's kind (acc / dec / con).
        category: (n,) str, the game's coordination category (C1..C7; "" where unknown).
        meta: provenance (``dataset.json``).
    """

    windows: np.ndarray
    frames: np.ndarray
    role_is_veh: np.ndarray
    current_speed: np.ndarray
    target_speed: np.ndarray
    game_id: np.ndarray
    keyframe_id: np.ndarray
    decision_index: np.ndarray
    kind: np.ndarray
    category: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.windows.shape[0]
        if self.windows.shape[1:] != (WINDOW, 4) or self.frames.shape != (n, WINDOW):
            raise DistillDataError(f"windows must be (n, {WINDOW}, 4) and frames (n, {WINDOW}); "
                                   f"got {self.windows.shape} and {self.frames.shape}")
        for name in ("role_is_veh", "current_speed", "target_speed", "game_id", "keyframe_id",
                     "decision_index", "kind", "category"):
            if getattr(self, name).shape != (n,):
                raise DistillDataError(f"{name} must have shape ({n},), got "
                                       f"{getattr(self, name).shape}")

    def __len__(self) -> int:
        return int(self.windows.shape[0])

    @property
    def synthetic(self) -> bool:
        """Whether any source is synthetic data."""
        return bool(self.meta.get("synthetic", False))

    def targets(self, config: GameConfig = DEFAULT_CONFIG) -> tuple[np.ndarray, np.ndarray]:
        """(label, normalised residual) per decision (Supp. Note 5.3)."""
        return decision_targets(self.current_speed, self.target_speed, self.role_is_veh, config)

    def content_hash(self) -> str:
        """sha256 over every array (identifies the data set in a student's metadata)."""
        h = hashlib.sha256()
        for a, dt in ((self.windows, np.float64), (self.frames, np.int64),
                      (self.role_is_veh, np.bool_), (self.current_speed, np.float64),
                      (self.target_speed, np.float64), (self.decision_index, np.int64)):
            h.update(np.ascontiguousarray(a, dtype=dt).tobytes())
        for a in (self.game_id, self.keyframe_id):
            h.update("\n".join(map(str, a.tolist())).encode())
        return h.hexdigest()

    def take(self, idx) -> DistillDataset:
        """The decisions ``idx`` (indices or mask), same provenance."""
        idx = np.arange(len(self))[np.asarray(idx)]
        return DistillDataset(self.windows[idx], self.frames[idx], self.role_is_veh[idx],
                              self.current_speed[idx], self.target_speed[idx],
                              self.game_id[idx], self.keyframe_id[idx],
                              self.decision_index[idx], self.kind[idx], self.category[idx],
                              dict(self.meta))

    @classmethod
    def concat(cls, parts: Sequence[DistillDataset]) -> DistillDataset:
        """One data set of several (a mix); ``meta["sources"]`` lists the parts' provenance."""
        if not parts:
            raise DistillDataError("no data set to concatenate")
        if len(parts) == 1:
            return parts[0]
        cat = {name: np.concatenate([getattr(p, name) for p in parts])
               for name in ("windows", "frames", "role_is_veh", "current_speed", "target_speed",
                            "game_id", "keyframe_id", "decision_index", "kind", "category")}
        sources = []
        for p in parts:
            sources += p.meta.get("sources", [p.meta])
        meta = {"source": "mixed", "sources": sources,
                "synthetic": any(bool(s.get("synthetic")) for s in sources),
                "n_decisions": int(sum(len(p) for p in parts))}
        return cls(**cat, meta=meta)

    def save(self, path: str | Path) -> Path:
        """Write ``decisions.csv``, ``windows.npz`` and ``dataset.json`` into ``path``."""
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        label, res = self.targets()
        with (path / CSV_FILE).open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(CSV_COLUMNS)
            for i in range(len(self)):
                w.writerow([self.game_id[i], self.keyframe_id[i], int(self.decision_index[i]),
                            int(self.frames[i, -1]), role_name(self.role_is_veh[i]),
                            self.kind[i], self.category[i], repr(float(self.current_speed[i])),
                            repr(float(self.target_speed[i])), f"{res[i]:.6g}",
                            MODES[int(label[i])]])
        np.savez_compressed(path / WINDOWS_FILE, windows=self.windows.astype(np.float64),
                            frames=self.frames.astype(np.int64))
        meta = dict(self.meta)
        meta.update(format_version=FORMAT_VERSION, n_decisions=len(self),
                    n_games=int(np.unique(self.game_id).size), content_hash=self.content_hash())
        (path / META_FILE).write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        self.meta = meta
        return path


def _bad(path: Path, line: int | None, msg: str) -> DistillDataError:
    where = f"{path}:{line}" if line is not None else str(path)
    return DistillDataError(f"{where}: {msg}")


def load_distill_dataset(path: str | Path) -> DistillDataset:
    """Read a data-set directory written by :meth:`DistillDataset.save`.

    The speeds, roles and ids come from ``decisions.csv`` (so an edited CSV is what trains);
    ``residual`` and ``label`` are recomputed, not read.

    Raises:
        DistillDataError: missing file, bad value (file and line named) or a row count that
            does not match ``windows.npz``.
    """
    path = Path(path)
    for f in (CSV_FILE, WINDOWS_FILE, META_FILE):
        if not (path / f).is_file():
            raise _bad(path / f, None, "missing (not a distillation data set: harness distill "
                                       "from-run / from-data write one)")
    try:
        meta = json.loads((path / META_FILE).read_text())
    except json.JSONDecodeError as exc:
        raise _bad(path / META_FILE, None, f"invalid JSON ({exc})") from None
    try:
        with np.load(path / WINDOWS_FILE) as z:
            windows, frames = np.asarray(z["windows"], np.float64), np.asarray(z["frames"],
                                                                                np.int64)
    except (OSError, KeyError, ValueError) as exc:
        raise _bad(path / WINDOWS_FILE, None, f"cannot read windows/frames ({exc})") from None
    cols: dict[str, list] = {c: [] for c in CSV_COLUMNS}
    with (path / CSV_FILE).open(newline="", encoding="utf-8") as fh:
        r = csv.DictReader(fh)
        missing = [c for c in CSV_COLUMNS[:9] if c not in (r.fieldnames or [])]
        if missing:
            raise _bad(path / CSV_FILE, 1, f"missing column(s) {', '.join(missing)}")
        for row in r:
            ln = r.line_num
            if row["role"] not in ("ped", "veh"):
                raise _bad(path / CSV_FILE, ln, f"role: expected ped or veh, got {row['role']!r}")
            for c in ("current_speed", "target_speed"):
                try:
                    v = float(row[c])
                except (TypeError, ValueError):
                    raise _bad(path / CSV_FILE, ln, f"{c}: not a number: {row[c]!r}") from None
                if not np.isfinite(v):
                    raise _bad(path / CSV_FILE, ln, f"{c}: not finite: {row[c]!r}")
                cols[c].append(v)
            try:
                cols["decision_index"].append(int(row["decision_index"]))
            except (TypeError, ValueError):
                raise _bad(path / CSV_FILE, ln, f"decision_index: not an integer: "
                                                f"{row['decision_index']!r}") from None
            for c in ("game_id", "keyframe_id", "role", "kind", "category"):
                cols[c].append(row.get(c) or "")
    n = len(cols["game_id"])
    if windows.shape[0] != n or frames.shape[0] != n:
        raise _bad(path / WINDOWS_FILE, None, f"{windows.shape[0]} windows for {n} rows of "
                                              f"{CSV_FILE}")
    obj = lambda c: np.array(cols[c], dtype=object)  # noqa: E731
    return DistillDataset(
        windows, frames, np.array([r == "veh" for r in cols["role"]], bool),
        np.array(cols["current_speed"], np.float64), np.array(cols["target_speed"], np.float64),
        obj("game_id"), obj("keyframe_id"), np.array(cols["decision_index"], np.int64),
        obj("kind"), obj("category"), meta)


def load_distill_datasets(paths: Sequence[str | Path]) -> DistillDataset:
    """Load and concatenate several data sets (a mix)."""
    return DistillDataset.concat([load_distill_dataset(p) for p in paths])
