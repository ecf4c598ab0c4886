"""Read and write the trajectory data format (``games.csv`` + ``frames.csv`` + ``dataset.json``).

The format is documented in docs/data-format.md. :func:`load_dataset` validates everything and
raises :class:`DataFormatError` naming the file, line and column of the first problem; nothing
is silently dropped. Parsing uses the C ``csv`` reader and numpy (no pandas): ~450k frame rows
load in about a second.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from harness.data.dataset import (
    FRAME_COLUMNS,
    FRAME_OPTIONAL,
    GAME_COLUMNS,
    Dataset,
)
from harness.game import ACTION_CODES, ACTION_NAMES, DEFAULT_CONFIG, GameConfig

GAMES_FILE = "games.csv"
FRAMES_FILE = "frames.csv"
INFO_FILE = "dataset.json"
#: Keys of dataset.json (all optional).
INFO_KEYS: tuple[str, ...] = ("name", "synthetic", "description", "generator", "seed")
#: Fixed float format of the recorded states in frames.csv (verify compares with a tolerance).
STATE_FORMAT = "%.6f"


class DataFormatError(ValueError):
    """A data file breaks the format; the message names file, line and column.

    Attributes:
        path: the offending file.
        line: 1-based line number (1 = the header), or ``None``.
        column: the column name, or ``None``.
    """

    def __init__(self, path: Path | str, line: int | None, column: str | None, problem: str):
        self.path = Path(path)
        self.line = line
        self.column = column
        self.problem = problem
        where = str(path)
        if line is not None:
            where += f":{line}"
        if column is not None:
            where += f": column {column!r}"
        super().__init__(f"{where}: {problem}")


# ---------------------------------------------------------------------------------------------
# low-level CSV table
# ---------------------------------------------------------------------------------------------


class _Table:
    """A CSV file read into columns of str, with line numbers for error messages."""

    def __init__(self, path: Path, required: tuple[str, ...]):
        self.path = path
        if not path.is_file():
            raise DataFormatError(path, None, None, "file not found")
        with path.open(newline="", encoding="utf-8-sig") as fh:
            text = fh.read()
        reader = csv.reader(text.splitlines() if '"' not in text else _lines(text))
        try:
            header = next(reader)
        except StopIteration:
            raise DataFormatError(path, 1, None, "empty file (no header)") from None
        except csv.Error as exc:
            raise DataFormatError(path, 1, None, f"CSV error: {exc}") from None
        self.header = [h.strip() for h in header]
        seen: set[str] = set()
        for h in self.header:
            if h == "":
                raise DataFormatError(path, 1, None, "empty column name in the header")
            if h in seen:
                raise DataFormatError(path, 1, h, "duplicate column in the header")
            seen.add(h)
        for col in required:
            if col not in seen:
                raise DataFormatError(path, 1, col, "missing required column")
        if '"' not in text:
            # fast path: one record per physical line; line number = row index + 2
            try:
                rows = list(reader)
            except csv.Error as exc:
                raise DataFormatError(path, None, None, f"CSV error: {exc}") from None
            while rows and not rows[-1]:
                rows.pop()
            self.lines = None
        else:
            rows, lines = [], []
            try:
                for row in reader:
                    rows.append(row)
                    lines.append(reader.line_num)
            except csv.Error as exc:
                raise DataFormatError(path, reader.line_num, None, f"CSV error: {exc}") from None
            while rows and not rows[-1]:
                rows.pop()
                lines.pop()
            self.lines = np.asarray(lines, dtype=np.int64)
        ncol = len(self.header)
        lens = np.fromiter((len(r) for r in rows), dtype=np.int64, count=len(rows))
        bad = np.flatnonzero(lens != ncol)
        if bad.size:
            i = int(bad[0])
            raise DataFormatError(path, self.line(i), None,
                                  f"expected {ncol} fields, got {int(lens[i])}")
        self.n = len(rows)
        cols = list(zip(*rows, strict=True)) if rows else [() for _ in self.header]
        self.cols: dict[str, tuple[str, ...]] = dict(zip(self.header, cols, strict=True))

    def line(self, i: int) -> int:
        """1-based file line of data row ``i``."""
        return int(self.lines[i]) if self.lines is not None else i + 2

    def fail(self, i: int, col: str | None, problem: str):
        raise DataFormatError(self.path, self.line(i), col, problem)

    def text(self, col: str, *, required: bool = True) -> np.ndarray:
        values = np.array(self.cols[col], dtype=object) if self.n else np.zeros(0, dtype=object)
        if required and self.n:
            empty = np.flatnonzero(np.array(self.cols[col], dtype=str) == "")
            if empty.size:
                self.fail(int(empty[0]), col, "empty required value")
        return values

    def floats(self, col: str) -> np.ndarray:
        raw = self.cols[col]
        try:
            out = np.fromiter(map(float, raw), dtype=float, count=self.n)
        except ValueError:
            out = None
        if out is None or not np.isfinite(out).all():
            for i, s in enumerate(raw):
                if s.strip() == "":
                    self.fail(i, col, "empty required value")
                try:
                    v = float(s)
                except ValueError:
                    self.fail(i, col, f"not a number: {s!r}")
                if not math.isfinite(v):
                    self.fail(i, col, f"not a finite number: {s!r}")
        return out

    def ints(self, col: str) -> np.ndarray:
        raw = self.cols[col]
        try:
            return np.fromiter(map(int, raw), dtype=np.int64, count=self.n)
        except (ValueError, OverflowError):
            for i, s in enumerate(raw):
                if s.strip() == "":
                    self.fail(i, col, "empty required value")
                try:
                    int(s)
                except ValueError:
                    self.fail(i, col, f"not an integer: {s!r}")
            raise

    def actions(self, col: str) -> np.ndarray:
        raw = self.cols[col]
        try:
            return np.fromiter(map(ACTION_CODES.__getitem__, raw), dtype=np.int8, count=self.n)
        except KeyError:
            for i, name in enumerate(raw):
                if name not in ACTION_CODES:
                    problem = "empty required value" if name == "" else (
                        f"unknown action {name!r}; expected one of acc, dec, hold")
                    self.fail(i, col, problem)
            raise

    def lookup(self, col: str, index: dict[str, int], other: str) -> np.ndarray:
        """Map the values of ``col`` through ``index`` (unknown -> error naming ``other``)."""
        raw = self.cols[col]
        try:
            return np.fromiter(map(index.__getitem__, raw), dtype=np.int64, count=self.n)
        except KeyError:
            for i, gid in enumerate(raw):
                if gid == "":
                    self.fail(i, col, "empty required value")
                if gid not in index:
                    self.fail(i, col, f"unknown game_id {gid!r} (not in {other})")
            raise


def _lines(text: str):
    """Lines keeping their ends, so the csv reader can join quoted multi-line fields."""
    return text.splitlines(keepends=True)


# ---------------------------------------------------------------------------------------------
# fast path for frames.csv: byte-level numpy parsing
# ---------------------------------------------------------------------------------------------

_DIGIT0 = 48


class _FastFrames:
    """frames.csv parsed with numpy from bytes; ``None`` from :func:`_fast_frames` whenever
    anything is irregular, so that the csv path (:class:`_Table`) reports the exact error."""

    def __init__(self, path: Path, n: int, header: list[str], fgame, frame, ped, veh, rec):
        self.path, self.n, self.cols = path, n, dict.fromkeys(header)
        self.fgame, self.frame, self.ped, self.veh, self.rec = fgame, frame, ped, veh, rec

    def line(self, i: int) -> int:
        return i + 2

    def fail(self, i: int, col: str | None, problem: str):
        raise DataFormatError(self.path, self.line(i), col, problem)


def _field_matrix(data: np.ndarray, start: np.ndarray, length: np.ndarray, width: int):
    """(n, width) bytes of each field, zero-padded, and the mask of real bytes."""
    k = np.arange(width, dtype=np.int64)
    idx = start[:, None] + k[None, :]
    np.minimum(idx, len(data) - 1, out=idx)
    out = data[idx]
    m = k[None, :] < length[:, None]
    out[~m] = 0
    return out, m


def _parse_ints(data, start, length):
    if len(start) == 0:
        return np.zeros(0, np.int64)
    if length.min() < 1 or length.max() > 9:
        return None
    mat, m = _field_matrix(data, start, length, int(length.max()))
    dig = mat.astype(np.int64) - _DIGIT0
    if ((dig < 0) | (dig > 9))[m].any():
        return None
    val = np.zeros(len(start), np.int64)
    for j in range(mat.shape[1]):
        val = np.where(m[:, j], val * 10 + dig[:, j], val)
    return val


def _parse_decimals(data, start, length):
    """Plain decimals ``-?d+(.d*)?``; ``None`` if any field is anything else. The value is
    within one ulp of ``float()`` (integer and fraction parts combined in float64)."""
    if len(start) == 0:
        return np.zeros(0)
    if length.min() < 1 or length.max() > 24:
        return None
    mat, m = _field_matrix(data, start, length, int(length.max()))
    neg = mat[:, 0] == 45
    m = m.copy()
    m[:, 0] &= ~neg
    dot = (mat == 46) & m
    if (dot.sum(axis=1) > 1).any():
        return None
    digit_mask = m & ~dot
    dig = mat.astype(np.int64) - _DIGIT0
    if ((dig < 0) | (dig > 9))[digit_mask].any():
        return None
    has_dot = dot.any(axis=1)
    dot_pos = np.where(has_dot, dot.argmax(axis=1), length)
    n_int = dot_pos - neg
    n_frac = np.where(has_dot, length - dot_pos - 1, 0)
    if (n_int < 1).any() or (n_int > 15).any() or (n_frac > 15).any():
        return None
    ipart = np.zeros(len(start), np.int64)
    fpart = np.zeros(len(start), np.int64)
    cols = np.arange(mat.shape[1])
    for j in cols.tolist():
        in_int = digit_mask[:, j] & (j < dot_pos)
        in_frac = digit_mask[:, j] & (j > dot_pos)
        ipart = np.where(in_int, ipart * 10 + dig[:, j], ipart)
        fpart = np.where(in_frac, fpart * 10 + dig[:, j], fpart)
    val = ipart + fpart / np.power(10.0, n_frac)
    return np.where(neg, -val, val)


_ACTION_BYTES = {b"acc": 1, b"dec": -1, b"hold": 0}


def _fast_frames(path: Path, index: dict[str, int]) -> _FastFrames | None:
    try:
        raw = path.read_bytes()
    except OSError:
        return None
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    if b'"' in raw or b"\r" in raw:
        return None
    raw = raw.rstrip(b"\n") + b"\n"
    head_end = raw.find(b"\n")
    try:
        header = [h.strip() for h in raw[:head_end].decode("utf-8").split(",")]
    except UnicodeDecodeError:
        return None
    if len(set(header)) != len(header) or any(c not in header for c in FRAME_COLUMNS):
        return None
    ncol = len(header)
    data = np.frombuffer(raw, dtype=np.uint8)
    body0 = head_end + 1
    sep = np.flatnonzero((data[body0:] == 44) | (data[body0:] == 10)) + body0
    if len(sep) % ncol:
        return None
    n = len(sep) // ncol
    is_nl = (data[sep] == 10).reshape(n, ncol)
    if not (is_nl[:, -1].all() and not is_nl[:, :-1].any()):
        return None
    ends = sep.reshape(n, ncol)
    starts = np.empty_like(ends)
    starts[:, 1:] = ends[:, :-1] + 1
    starts[1:, 0] = ends[:-1, -1] + 1
    if n:
        starts[0, 0] = body0
    lens = ends - starts
    col = {c: j for j, c in enumerate(header)}
    # game_id -> index, by blocks of equal bytes
    j = col["game_id"]
    if n and lens[:, j].min() < 1:
        return None
    width = int(lens[:, j].max()) if n else 1
    mat, _ = _field_matrix(data, starts[:, j], lens[:, j], width)
    ids = np.ascontiguousarray(mat).view(f"S{width}").reshape(n)
    change = np.flatnonzero(ids[1:] != ids[:-1]) + 1 if n else np.zeros(0, np.int64)
    bstart = np.concatenate([[0], change]).astype(np.int64) if n else np.zeros(0, np.int64)
    try:
        bgame = np.array([index[ids[b].decode("utf-8")] for b in bstart.tolist()], np.int64)
    except (KeyError, UnicodeDecodeError):
        return None
    blen = np.diff(np.concatenate([bstart, [n]]))
    fgame = np.repeat(bgame, blen)
    frame = _parse_ints(data, starts[:, col["frame"]], lens[:, col["frame"]])
    if frame is None:
        return None
    acts = []
    for c in ("ped_action", "veh_action"):
        jj = col[c]
        ln = lens[:, jj]
        st = starts[:, jj]
        if n and (ln.min() < 3 or ln.max() > 4):
            return None
        mat, _ = _field_matrix(data, st, ln, 4)
        words = np.ascontiguousarray(mat).view("S4").reshape(n)
        code = np.full(n, 99, np.int8)
        for w, v in _ACTION_BYTES.items():
            code[words == w] = v
        if (code == 99).any():
            return None
        acts.append(code)
    rec = {}
    for c in FRAME_OPTIONAL:
        if c in col:
            v = _parse_decimals(data, starts[:, col[c]], lens[:, col[c]])
            if v is None:
                return None
            rec[c] = v
    return _FastFrames(path, n, header, fgame, frame, acts[0], acts[1], rec)


# ---------------------------------------------------------------------------------------------
# load
# ---------------------------------------------------------------------------------------------


def read_info(path: str | Path) -> dict[str, Any]:
    """The optional ``dataset.json`` of a data directory (``{}`` if absent).

    Raises:
        DataFormatError: if the file is not a JSON object or ``synthetic`` is not a boolean.
    """
    f = Path(path) / INFO_FILE
    if not f.is_file():
        return {}
    try:
        info = json.loads(f.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DataFormatError(f, exc.lineno, None, f"not valid JSON: {exc.msg}") from None
    if not isinstance(info, dict):
        raise DataFormatError(f, None, None, "must be a JSON object")
    if "synthetic" in info and not isinstance(info["synthetic"], bool):
        raise DataFormatError(f, None, "synthetic", "must be true or false")
    if "name" in info and not isinstance(info["name"], str):
        raise DataFormatError(f, None, "name", "must be a string")
    return info


CACHE_FILE = ".cache.npz"
_CACHE_VERSION = 1


def _cache_key(path: Path) -> str:
    """Identity of the CSV files: size, mtime and sha256 of games.csv, frames.csv, dataset.json."""
    h = hashlib.sha256(f"harness-data-cache-v{_CACHE_VERSION}".encode())
    for name in (GAMES_FILE, FRAMES_FILE, INFO_FILE):
        f = path / name
        if not f.is_file():
            h.update(f"{name}:absent".encode())
            continue
        st = f.stat()
        h.update(f"{name}:{st.st_size}:{st.st_mtime_ns}:".encode())
        with f.open("rb") as fh:
            for chunk in iter(lambda fh=fh: fh.read(1 << 22), b""):
                h.update(chunk)
    return h.hexdigest()


def _save_cache(path: Path, key: str, ds: Dataset) -> None:
    arrays = {
        "key": np.array(key), "game_id": np.array(ds.game_id.tolist(), dtype=str),
        "ped_x0": ds.ped_x0, "veh_y0": ds.veh_y0, "ped_v0": ds.ped_v0, "veh_v0": ds.veh_v0,
        "offsets": ds.offsets, "ped_action": ds.ped_action, "veh_action": ds.veh_action,
        "meta_names": np.array(json.dumps(list(ds.meta))),
        "recorded_names": np.array(json.dumps(list(ds.recorded))),
    }
    for i, v in enumerate(ds.meta.values()):
        arrays[f"meta_{i}"] = np.array([str(x) for x in v.tolist()], dtype=str)
    for i, v in enumerate(ds.recorded.values()):
        arrays[f"recorded_{i}"] = v
    tmp = path / (CACHE_FILE + ".tmp.npz")
    try:
        np.savez(tmp, **arrays)
        tmp.replace(path / CACHE_FILE)
    except OSError:  # read-only data directory: no cache
        tmp.unlink(missing_ok=True)


def _load_cache(path: Path, key: str) -> dict[str, Any] | None:
    f = path / CACHE_FILE
    if not f.is_file():
        return None
    try:
        with np.load(f, allow_pickle=False) as z:
            if str(z["key"]) != key:
                return None
            meta_names = json.loads(str(z["meta_names"]))
            rec_names = json.loads(str(z["recorded_names"]))
            return dict(
                game_id=z["game_id"].astype(object), ped_x0=z["ped_x0"], veh_y0=z["veh_y0"],
                ped_v0=z["ped_v0"], veh_v0=z["veh_v0"], offsets=z["offsets"],
                ped_action=z["ped_action"], veh_action=z["veh_action"],
                meta={n: z[f"meta_{i}"].astype(object) for i, n in enumerate(meta_names)},
                recorded={n: z[f"recorded_{i}"] for i, n in enumerate(rec_names)},
            )
    except (OSError, ValueError, KeyError):
        return None


def load_dataset(path: str | Path, *, cache: bool = False) -> Dataset:
    """Load and validate a data directory (docs/data-format.md).

    Args:
        path: directory holding ``games.csv``, ``frames.csv`` and optionally ``dataset.json``.

    Returns:
        The :class:`Dataset`, games in ``games.csv`` order. ``dataset.json`` fills ``name``,
        ``synthetic`` and ``info``; without it ``name`` is the directory name and
        ``synthetic`` is False.

    Raises:
        DataFormatError: naming file, line and column of the first problem (missing column,
            empty required value, non-numeric value, duplicate game_id, unknown game_id in
            frames.csv, rows of a game not contiguous, frames not starting at 0 / gap / out of
            order, unknown action, game with no frames).

    With ``cache=True`` a columnar ``.cache.npz`` beside the CSVs, keyed by their size,
    mtime and sha256, is used when it matches and (re)written otherwise (skipped silently
    where the directory is read-only). Only validated data is ever cached.
    """
    path = Path(path)
    if not path.is_dir():
        raise DataFormatError(path, None, None, "not a directory")
    info = read_info(path)
    key = _cache_key(path) if cache else ""
    cached = _load_cache(path, key) if cache else None
    if cached is not None:
        return Dataset(**cached, name=str(info.get("name", path.resolve().name)),
                       synthetic=bool(info.get("synthetic", False)),
                       info={k: v for k, v in info.items() if k not in ("name", "synthetic")})
    ds = _parse(path, info)
    if cache:
        _save_cache(path, key, ds)
    return ds


def _parse(path: Path, info: dict[str, Any], fast_path: bool = True) -> Dataset:

    g = _Table(path / GAMES_FILE, GAME_COLUMNS)
    game_id = g.text("game_id")
    ids = game_id.tolist()
    index: dict[str, int] = {}
    for i, gid in enumerate(ids):
        if gid in index:
            g.fail(i, "game_id", f"duplicate game_id {gid!r} (first on line {g.line(index[gid])})")
        index[gid] = i
    init = {c: g.floats(c) for c in GAME_COLUMNS[1:]}
    meta = {c: g.text(c, required=False) for c in g.header if c not in GAME_COLUMNS}

    fast = _fast_frames(path / FRAMES_FILE, index) if fast_path else None
    if fast is not None:
        f = fast
        fgame, frame, ped_action, veh_action = fast.fgame, fast.frame, fast.ped, fast.veh
        recorded = fast.rec
    else:
        f = _Table(path / FRAMES_FILE, FRAME_COLUMNS)
        fgame = f.lookup("game_id", index, GAMES_FILE)
        frame = f.ints("frame")
        ped_action = f.actions("ped_action")
        veh_action = f.actions("veh_action")
        recorded = {c: f.floats(c) for c in FRAME_OPTIONAL if c in f.cols}

    # blocks of contiguous game_id
    n_rows = f.n
    if n_rows:
        change = np.flatnonzero(fgame[1:] != fgame[:-1]) + 1
        starts = np.concatenate([[0], change]).astype(np.int64)
    else:
        starts = np.zeros(0, dtype=np.int64)
    ends = np.concatenate([starts[1:], [n_rows]]).astype(np.int64)
    block_game = fgame[starts]
    seen_block = np.full(len(ids), -1, dtype=np.int64)
    counts = np.bincount(block_game, minlength=len(ids))
    if (counts > 1).any():
        for b, j in enumerate(block_game.tolist()):
            if seen_block[j] >= 0:
                f.fail(int(starts[b]), "game_id",
                       f"rows of game {ids[j]!r} are not contiguous "
                       f"(its earlier rows end on line {f.line(int(ends[seen_block[j]]) - 1)})")
            seen_block[j] = b
    seen_block[block_game] = np.arange(len(block_game))
    # frames 0..n-1 within each block
    expected = np.arange(n_rows, dtype=np.int64) - np.repeat(starts, ends - starts)
    bad = np.flatnonzero(frame != expected)
    if bad.size:
        i = int(bad[0])
        got, exp = int(frame[i]), int(expected[i])
        gid = ids[int(fgame[i])]
        if exp == 0:
            problem = f"frames of game {gid!r} must start at 0, got {got}"
        elif got < exp:
            problem = f"frame {got} of game {gid!r} out of order or repeated (expected {exp})"
        else:
            problem = f"gap in frames of game {gid!r}: expected frame {exp}, got {got}"
        f.fail(i, "frame", problem)
    missing = np.flatnonzero(seen_block < 0)
    if missing.size:
        j = int(missing[0])
        g.fail(j, "game_id", f"game {ids[j]!r} has no frames in {FRAMES_FILE}")

    # reorder frame rows into games.csv order
    lens = (ends - starts)[seen_block]
    order = np.concatenate([np.arange(starts[b], ends[b]) for b in seen_block.tolist()]) \
        if len(ids) else np.zeros(0, dtype=np.int64)
    if len(order) and np.any(order[1:] < order[:-1]):
        ped_action, veh_action = ped_action[order], veh_action[order]
        recorded = {k: v[order] for k, v in recorded.items()}
    offsets = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)

    return Dataset(
        game_id=np.array(ids, dtype=object), ped_x0=init["ped_x0"], veh_y0=init["veh_y0"],
        ped_v0=init["ped_v0"], veh_v0=init["veh_v0"], offsets=offsets,
        ped_action=ped_action.astype(np.int8), veh_action=veh_action.astype(np.int8),
        meta=meta, recorded=recorded,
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
    """
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    meta_cols = list(ds.meta)
    with (path / GAMES_FILE).open("w", newline="", encoding="utf-8") as fh:
        fh.write(",".join([*GAME_COLUMNS, *meta_cols]) + "\n")
        lines = []
        for i in range(len(ds)):
            vals = [_csv_text(str(ds.game_id[i])), repr(float(ds.ped_x0[i])),
                    repr(float(ds.veh_y0[i])), repr(float(ds.ped_v0[i])),
                    repr(float(ds.veh_v0[i]))]
            vals += [_csv_text("" if ds.meta[c][i] is None else str(ds.meta[c][i]))
                     for c in meta_cols]
            lines.append(",".join(vals))
        fh.write("\n".join(lines) + ("\n" if lines else ""))

    lens = ds.n_frames
    gid = np.repeat(np.array([_csv_text(str(x)) for x in ds.game_id], dtype=object),
                    lens).tolist()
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
    "CACHE_FILE", "DataFormatError", "FRAMES_FILE", "GAMES_FILE", "INFO_FILE", "INFO_KEYS", "STATE_FORMAT",
    "load_dataset", "read_info", "write_dataset",
]
