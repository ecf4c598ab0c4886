"""Appending finished games to a data set (docs/data-format.md) so a crash loses at most the
game in progress.

Layout of a directory written by ``harness play``::

    DIR/games.csv, DIR/frames.csv, DIR/dataset.json   the data set (``synthetic: false``)
    DIR/participants.csv                             registered participants (protocol modes)
    DIR/.journal/000001.json ...                     one file per game: the source of truth

A game is first written whole to the journal (temporary file, fsync, atomic rename), then its
rows are appended to the two CSV files (one write each, fsync). The CSVs are rebuilt from the
journal whenever a recorder opens the directory, so a crash in the middle of an append (a
partial line, or frames without their games.csv row) is repaired by the next start and loses
nothing that reached the journal.

The recorded states are the server's own (the frames the players saw), written with the
format's ``%.6f``; ``harness data verify`` re-simulates them from the initial state and the
recorded inputs.
"""

from __future__ import annotations

import csv
import json
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness.data.dataset import FRAME_COLUMNS, FRAME_OPTIONAL, GAME_COLUMNS
from harness.data.io import FRAMES_FILE, GAMES_FILE, INFO_FILE, STATE_FORMAT
from harness.game import ACTION_NAMES
from harness.locks import DirLock
from harness.version import __version__

JOURNAL_DIR = ".journal"
PARTICIPANTS_FILE = "participants.csv"

#: games.csv columns after the five required ones (always all written, "" where not used).
GAME_META: tuple[str, ...] = (
    "position_condition", "speed_condition", "orientation", "ped_player", "veh_player", "trial",
    "mode", "session", "group", "block", "opponent", "ped_policy", "veh_policy", "robot_type",
    "agent_strategy", "pairing", "outcome", "ped_score", "veh_score", "started_at",
    "abandoned", "disconnected_frames", "consented_at",
)
PARTICIPANT_COLUMNS: tuple[str, ...] = (
    "participant_id", "protocol", "group", "member", "gender", "age_group", "age", "cohort",
    "consented_at",
)


@dataclass
class GameRecord:
    """One finished game as the server played it.

    Attributes:
        game_id: unique id.
        initial: ``ped_x0, veh_y0, ped_v0, veh_v0`` (m, m/s).
        ped_action, veh_action: (T + 1,) action codes of frames 0..T (T = terminal frame).
        states: (T + 1, 4) ``ped_x, ped_v, veh_y, veh_v`` the server simulated.
        meta: games.csv extra columns (keys of :data:`GAME_META`).
    """

    game_id: str
    initial: tuple[float, float, float, float]
    ped_action: np.ndarray
    veh_action: np.ndarray
    states: np.ndarray
    meta: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The journal form (floats as JSON numbers: exact round trip)."""
        return {"game_id": self.game_id, "initial": [float(v) for v in self.initial],
                "ped_action": [int(a) for a in self.ped_action],
                "veh_action": [int(a) for a in self.veh_action],
                "states": np.asarray(self.states, float).tolist(),
                "meta": {k: str(v) for k, v in self.meta.items()}}

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> GameRecord:
        """Inverse of :meth:`to_json`."""
        return cls(str(d["game_id"]), tuple(float(v) for v in d["initial"]),  # type: ignore[arg-type]
                   np.asarray(d["ped_action"], np.int8), np.asarray(d["veh_action"], np.int8),
                   np.asarray(d["states"], float), dict(d.get("meta", {})))


def _csv_text(value: str) -> str:
    if any(ch in value for ch in ',"\n\r'):
        return '"' + value.replace('"', '""') + '"'
    return value


def _games_line(rec: GameRecord) -> str:
    vals = [_csv_text(rec.game_id), *(repr(float(v)) for v in rec.initial)]
    vals += [_csv_text(str(rec.meta.get(c, ""))) for c in GAME_META]
    return ",".join(vals) + "\n"


def _frames_text(rec: GameRecord) -> str:
    names = ACTION_NAMES
    gid = _csv_text(rec.game_id)
    last = len(rec.states) - 1
    lines = []
    for f in range(last + 1):
        # the terminal frame's input is never applied: written as hold (docs/data-format.md)
        pa = "hold" if f == last else names[int(rec.ped_action[f])]
        va = "hold" if f == last else names[int(rec.veh_action[f])]
        s = rec.states[f]
        lines.append(f"{gid},{f},{pa},{va}," + ",".join(STATE_FORMAT % v for v in s))
    return "\n".join(lines) + "\n"


def _fsync_write(path: Path, text: str, mode: str = "a") -> None:
    with open(path, mode, encoding="utf-8", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    _fsync_write(tmp, text, "w")
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class DataRecorder:
    """A data directory that finished games are appended to (thread-safe).

    Args:
        path: the directory (created). It must be empty or written by ``harness play``.
        name: the data set's name (default: the directory name).

    Raises:
        ValueError: the directory holds a data set that ``harness play`` did not write.
        harness.locks.DirectoryLocked: another process records into this directory (one
            writer per data directory; the lock is released however that process ends).
    """

    def __init__(self, path: str | Path, *, name: str | None = None) -> None:
        self.path = Path(path)
        self.journal = self.path / JOURNAL_DIR
        has_data = (self.path / GAMES_FILE).exists() or (self.path / FRAMES_FILE).exists()
        if has_data and not self.journal.is_dir():
            raise ValueError(f"{self.path}: holds a data set that harness play did not record "
                             "(no .journal/); choose a new or empty directory")
        # one writer per data directory: a second server is refused before it writes anything
        # (the OS releases the lock however this process ends, kill -9 included)
        self._dirlock = DirLock(self.path, "data directory")
        try:
            self._open(name)
        except BaseException:
            self._dirlock.release()
            raise

    def _open(self, name: str | None) -> None:
        self.journal.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self.records: list[GameRecord] = []
        for f in sorted(self.journal.glob("[0-9]*.json")):
            try:
                self.records.append(GameRecord.from_json(json.loads(f.read_text("utf-8"))))
            except (json.JSONDecodeError, KeyError, ValueError) as exc:
                raise ValueError(f"{f}: unreadable journal entry ({exc}); move it away to "
                                 "continue") from None
        self._ids = {r.game_id for r in self.records}
        self.participants: dict[str, dict[str, str]] = self._read_participants()
        info_path = self.path / INFO_FILE
        info: dict[str, Any] = {}
        if info_path.exists():
            try:
                info = json.loads(info_path.read_text("utf-8"))
            except json.JSONDecodeError:
                info = {}
        info.update({"name": name or info.get("name") or self.path.resolve().name,
                     "synthetic": False,
                     "description": "human games recorded with harness play (docs/web.md)",
                     "generator": f"harness play {__version__}"})
        _atomic_write(info_path, json.dumps(info, indent=2, sort_keys=True) + "\n")
        self.rebuild()

    def close(self) -> None:
        """Release the data directory (idempotent; process exit releases it too)."""
        self._dirlock.release()

    def __enter__(self) -> DataRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- games ------------------------------------------------------------------------------

    def rebuild(self) -> None:
        """Rewrite games.csv and frames.csv from the journal (atomic per file)."""
        with self._lock:
            head_g = ",".join([*GAME_COLUMNS, *GAME_META]) + "\n"
            head_f = ",".join([*FRAME_COLUMNS, *FRAME_OPTIONAL]) + "\n"
            # between the two renames the files may disagree for a moment; the journal is
            # complete, so the next rebuild repairs a crash there
            _atomic_write(self.path / FRAMES_FILE,
                          head_f + "".join(_frames_text(r) for r in self.records))
            _atomic_write(self.path / GAMES_FILE,
                          head_g + "".join(_games_line(r) for r in self.records))

    def append(self, rec: GameRecord) -> None:
        """Write one finished game: journal first (atomic), then the CSV rows (fsync'd).

        Raises:
            ValueError: a game with this id is already recorded.
        """
        with self._lock:
            if rec.game_id in self._ids:
                raise ValueError(f"game {rec.game_id!r} is already recorded in {self.path}")
            n = len(self.records) + 1
            _atomic_write(self.journal / f"{n:06d}.json", json.dumps(rec.to_json()))
            self.records.append(rec)
            self._ids.add(rec.game_id)
            _fsync_write(self.path / FRAMES_FILE, _frames_text(rec))
            _fsync_write(self.path / GAMES_FILE, _games_line(rec))

    def has_game(self, game_id: str) -> bool:
        """Whether a game with this id is recorded."""
        return game_id in self._ids

    # -- participants -----------------------------------------------------------------------

    def _read_participants(self) -> dict[str, dict[str, str]]:
        f = self.path / PARTICIPANTS_FILE
        if not f.exists():
            return {}
        with f.open(newline="", encoding="utf-8") as fh:
            return {row["participant_id"]: dict(row) for row in csv.DictReader(fh)}

    def register(self, row: dict[str, Any]) -> None:
        """Add or update a participant (participants.csv rewritten atomically); the first
        ``consented_at`` of a participant is kept."""
        with self._lock:
            pid = str(row["participant_id"])
            new = {c: str(row.get(c, "")) for c in PARTICIPANT_COLUMNS}
            first = self.participants.get(pid, {}).get("consented_at")
            if first:  # registering again (a new page) keeps the first consent's time
                new["consented_at"] = first
            self.participants[pid] = new
            lines = [",".join(PARTICIPANT_COLUMNS)]
            for p in self.participants.values():
                lines.append(",".join(_csv_text(p.get(c, "")) for c in PARTICIPANT_COLUMNS))
            _atomic_write(self.path / PARTICIPANTS_FILE, "\n".join(lines) + "\n")


__all__ = ["DataRecorder", "GAME_META", "GameRecord", "PARTICIPANT_COLUMNS"]
