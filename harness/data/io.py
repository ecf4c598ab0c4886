"""Read and write the trajectory data format (``games.csv`` + ``frames.csv`` + ``dataset.json``).

The format is documented in docs/data-format.md. :func:`load_dataset` validates everything --
types, structure and value ranges against the game configuration -- and raises
:class:`DataFormatError` naming the file, line and column of the first problem; nothing is
silently dropped and nothing is written. games.csv is read with the ``csv`` module
(:mod:`harness.data.games_csv`), frames.csv with one vectorised reader
(:mod:`harness.data.frames_csv`); the checks are in :mod:`harness.data.checks`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from harness.data.checks import (
    check_game_lengths,
    check_initial_states,
    check_recorded_states,
    frame_blocks,
)
from harness.data.dataset import (
    FRAME_COLUMNS,
    FRAME_OPTIONAL,
    GAME_COLUMNS,
    TARGET_COLUMNS,
    Dataset,
)
from harness.data.errors import DataFormatError, read_bytes
from harness.data.frames_csv import read_frames
from harness.data.games_csv import GAME_ID_FORBIDDEN, GamesTable
from harness.game import ACTION_NAMES, DEFAULT_CONFIG, GameConfig

GAMES_FILE = "games.csv"
FRAMES_FILE = "frames.csv"
INFO_FILE = "dataset.json"
#: Fixed float format of the recorded states in frames.csv (verify compares with a tolerance).
STATE_FORMAT = "%.6f"


def read_info(path: str | Path) -> dict[str, Any]:
    """The optional ``dataset.json`` of a data directory (``{}`` if absent).

    Raises:
        DataFormatError: if the file is not a JSON object or ``synthetic`` is not a boolean.
    """
    f = Path(path) / INFO_FILE
    if not f.is_file():
        return {}
    try:
        info = json.loads(read_bytes(f).decode("utf-8"))
    except json.JSONDecodeError as exc:
        raise DataFormatError(f, exc.lineno, None, f"not valid JSON: {exc.msg}") from None
    if not isinstance(info, dict):
        raise DataFormatError(f, None, None, "must be a JSON object")
    if "synthetic" in info and not isinstance(info["synthetic"], bool):
        raise DataFormatError(f, None, "synthetic", "must be true or false")
    if "name" in info and not isinstance(info["name"], str):
        raise DataFormatError(f, None, "name", "must be a string")
    return info


def load_dataset(path: str | Path, *, config: GameConfig = DEFAULT_CONFIG,
                 cache: bool | None = None) -> Dataset:
    """Load and validate a data directory (docs/data-format.md).

    Args:
        path: directory holding ``games.csv``, ``frames.csv`` and optionally ``dataset.json``.
        config: the game configuration the values are checked against (speed ranges,
            destinations, timeout).
        cache: ignored (the loader keeps no cache and writes nothing); accepted so that older
            callers keep working.

    Returns:
        The :class:`Dataset`, games in ``games.csv`` order. ``dataset.json`` fills ``name``,
        ``synthetic`` and ``info``; without it ``name`` is the directory name and
        ``synthetic`` is False.

    Raises:
        DataFormatError: naming file, line and column of the first problem (see the table in
            docs/data-format.md "Validation").
    """
    del cache
    path = Path(path)
    if not path.is_dir():
        raise DataFormatError(path, None, None, "not a directory")
    info = read_info(path)
    g = GamesTable(path / GAMES_FILE, GAME_COLUMNS)
    ids = g.game_ids()
    init = {c: g.floats(c) for c in GAME_COLUMNS[1:]}
    meta = {c: g.text(c, required=False) for c in g.header if c not in GAME_COLUMNS}
    index = {gid: i for i, gid in enumerate(ids)}
    f = read_frames(path / FRAMES_FILE, FRAME_COLUMNS, FRAME_OPTIONAL, index, GAMES_FILE,
                    TARGET_COLUMNS)
    starts, ends = frame_blocks(f, g, ids)
    check_initial_states(g, init, config)
    check_recorded_states(f, config)
    check_game_lengths(f, g, ids, init, starts, ends, config)

    # frame rows into games.csv order
    lens = ends - starts
    ped_action, veh_action, recorded = f.ped_action, f.veh_action, f.recorded
    targets = f.targets
    if len(starts) > 1 and np.any(starts[1:] < starts[:-1]):
        order = np.concatenate([np.arange(a, b) for a, b in zip(starts.tolist(), ends.tolist(), strict=True)])
        ped_action, veh_action = ped_action[order], veh_action[order]
        recorded = {k: v[order] for k, v in recorded.items()}
        targets = {k: v[order] for k, v in targets.items()}
    return Dataset(
        game_id=np.array(ids, dtype=object), ped_x0=init["ped_x0"], veh_y0=init["veh_y0"],
        ped_v0=init["ped_v0"], veh_v0=init["veh_v0"],
        offsets=np.concatenate([[0], np.cumsum(lens)]).astype(np.int64),
        ped_action=ped_action.astype(np.int8), veh_action=veh_action.astype(np.int8),
        meta=meta, recorded=recorded, targets=targets,
        name=str(info.get("name", path.resolve().name)),
        synthetic=bool(info.get("synthetic", False)),
        info={k: v for k, v in info.items() if k not in ("name", "synthetic")},
    )


# ---------------------------------------------------------------------------------------------
# write
# ---------------------------------------------------------------------------------------------


def _csv_text(value: str) -> str:
    if any(ch in value for ch in ',"\n\r'):
        return '"' + value.replace('"', '""') + '"'
    return value


def write_dataset(ds: Dataset, path: str | Path, *, include_states: bool = True,
                  config: GameConfig = DEFAULT_CONFIG, info: dict[str, Any] | None = None) -> Path:
    """Write ``ds`` in the data format (docs/data-format.md).

    Initial states are written with ``repr`` (exact round trip); recorded states with the
    fixed format ``%.6f`` (so verify compares with a tolerance).

    Args:
        ds: the games.
        path: output directory (created).
        include_states: write ``ped_x, ped_v, veh_y, veh_v`` per frame, from re-simulation
            (:meth:`Dataset.states`) under ``config``.
        config: game configuration for the re-simulation.
        info: extra ``dataset.json`` keys (description, generator, seed); ``name`` and
            ``synthetic`` always come from ``ds``.

    Returns:
        The directory.

    Raises:
        ValueError: a game_id contains a comma, a quote or a line break (frames.csv cannot
            hold it).
    """
    for g in ds.game_id.tolist():
        if any(c in str(g) for c in GAME_ID_FORBIDDEN):
            raise ValueError(f"game_id {g!r} must not contain commas, quotes or line breaks")
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    meta_cols = list(ds.meta)
    with (path / GAMES_FILE).open("w", newline="", encoding="utf-8") as fh:
        fh.write(",".join([*GAME_COLUMNS, *meta_cols]) + "\n")
        lines = []
        for i in range(len(ds)):
            vals = [str(ds.game_id[i]), repr(float(ds.ped_x0[i])),
                    repr(float(ds.veh_y0[i])), repr(float(ds.ped_v0[i])),
                    repr(float(ds.veh_v0[i]))]
            vals += [_csv_text("" if ds.meta[c][i] is None else str(ds.meta[c][i]))
                     for c in meta_cols]
            lines.append(",".join(vals))
        fh.write("\n".join(lines) + ("\n" if lines else ""))

    lens = ds.n_frames
    gid = np.repeat(np.array([str(x) for x in ds.game_id], dtype=object), lens).tolist()
    frame = ds.frame_index().tolist()
    names = np.array([ACTION_NAMES[-1], ACTION_NAMES[0], ACTION_NAMES[1]], dtype=object)
    cols = [gid, frame, names[ds.ped_action.astype(np.int64) + 1].tolist(),
            names[ds.veh_action.astype(np.int64) + 1].tolist()]
    header = list(FRAME_COLUMNS)
    fmt = "%s,%d,%s,%s"
    if include_states:
        st = ds.states(config)
        for k, c in enumerate(FRAME_OPTIONAL):
            cols.append(st[:, k].tolist())
            header.append(c)
            fmt += "," + STATE_FORMAT
    for c in TARGET_COLUMNS if ds.targets else ():  # exact round trip; empty: keys pressed
        cols.append(["" if np.isnan(v) else repr(v) for v in ds.targets[c].tolist()])
        header.append(c)
        fmt += ",%s"
    with (path / FRAMES_FILE).open("w", newline="", encoding="utf-8") as fh:
        fh.write(",".join(header) + "\n")
        if gid:
            fh.write("\n".join(map(fmt.__mod__, zip(*cols, strict=True))) + "\n")

    doc = dict(ds.info)
    doc.update(info or {})
    doc["name"] = ds.name
    doc["synthetic"] = bool(ds.synthetic)
    (path / INFO_FILE).write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n",
                                  encoding="utf-8")
    return path


__all__ = [
    "DataFormatError", "FRAMES_FILE", "GAMES_FILE", "INFO_FILE", "STATE_FORMAT",
    "load_dataset", "read_info", "write_dataset",
]
