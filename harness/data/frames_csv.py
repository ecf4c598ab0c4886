"""Reading ``frames.csv`` (one row per game and frame, ~450k rows for the default population).

One vectorised reader, with exact errors: the file is split into fields with numpy on the raw
bytes (one record per line; a field may be wrapped in double quotes as a whole, as R's
``write.csv`` does, but no field contains a comma, quote or line break), plain decimal
numbers are converted with integer arithmetic (bit-identical to ``float()``: see
:func:`_decimals`), and only the fields that are not plain (exponents, signs, spaces, junk) go
through Python one by one, which also names the first bad one. Line ``i + 2`` is data row ``i``.
docs/data-format.md "frames.csv".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from harness.data.errors import DataFormatError, check_header, parse_number, read_bytes
from harness.game import ACTION_CODES

_COMMA, _NL, _QUOTE, _MINUS, _DOT, _ZERO = 44, 10, 34, 45, 46, 48
#: Longest field converted without Python (18 characters keep the digits' integer in int64).
_MAX_FAST = 18
_EXACT = 2**53  # integers up to this are exact in float64


@dataclass
class FrameColumns:
    """The typed columns of frames.csv.

    Attributes:
        path: the file.
        n: number of data rows.
        game: (n,) int64 row index into games.csv of each frame row.
        frame: (n,) int64 frame numbers.
        ped_action, veh_action: (n,) int8 action codes.
        recorded: optional recorded-state columns present in the file, (n,) float64 each.
        targets: optional target-speed columns present in the file, (n,) float64 each, NaN
            where the field is empty.
    """

    path: Path
    n: int
    game: np.ndarray
    frame: np.ndarray
    ped_action: np.ndarray
    veh_action: np.ndarray
    recorded: dict[str, np.ndarray] = field(default_factory=dict)
    targets: dict[str, np.ndarray] = field(default_factory=dict)

    def line(self, i: int) -> int:
        """1-based file line of data row ``i``."""
        return int(i) + 2

    def fail(self, i: int, col: str | None, problem: str):
        """Raise the DataFormatError of row ``i``, column ``col``."""
        raise DataFormatError(self.path, self.line(i), col, problem)


class _Fields:
    """Start and length of every field of the body, (n, ncol) each, quotes removed."""

    def __init__(self, path: Path, data: np.ndarray, body0: int, ncol: int, quoted: bool):
        self.path, self.data = path, data
        body = data[body0:]
        sep = np.flatnonzero((body == _COMMA) | (body == _NL)) + body0
        nl = data[sep] == _NL
        n_lines = int(np.count_nonzero(nl))
        ok = len(sep) == n_lines * ncol
        if ok and n_lines:
            is_nl = nl.reshape(n_lines, ncol)
            ok = bool(is_nl[:, -1].all() and not is_nl[:, :-1].any())
        if not ok:
            self._bad_field_count(body, body0, ncol)
        self.n = n_lines
        ends = sep.reshape(n_lines, ncol)
        starts = np.empty_like(ends)
        starts[:, 1:] = ends[:, :-1] + 1
        if n_lines:
            starts[1:, 0] = ends[:-1, -1] + 1
            starts[0, 0] = body0
        self.starts, self.lens = starts, ends - starts
        if quoted:
            self._unquote()
        self.pad = max(int(self.lens.max()) if n_lines else 0, 4)
        self.padded = np.concatenate([np.zeros(self.pad, np.uint8), data, np.zeros(self.pad, np.uint8)])

    def _bad_field_count(self, body: np.ndarray, body0: int, ncol: int) -> None:
        nl = np.flatnonzero(body == _NL)
        commas = np.flatnonzero(body == _COMMA)
        per_line = np.bincount(np.searchsorted(nl, commas), minlength=len(nl))[: len(nl)] + 1
        line_len = np.diff(np.concatenate([[-1], nl])) - 1
        per_line[line_len == 0] = 0  # an empty line has no field (as the csv module says)
        i = int(np.flatnonzero(per_line != ncol)[0])
        raise DataFormatError(self.path, i + 2, None, f"expected {ncol} fields, got {int(per_line[i])}")

    def _unquote(self) -> None:
        """Strip the quotes of fields quoted as a whole; any other quote is an error."""
        data, starts, lens = self.data, self.starts, self.lens
        q = np.flatnonzero(data == _QUOTE)
        q = q[q >= (starts[0, 0] if self.n else len(data))]
        flat_starts = starts.ravel()
        cell = np.searchsorted(flat_starts, q, side="right") - 1
        counts = np.bincount(cell, minlength=flat_starts.size)
        st, ln = flat_starts, lens.ravel()
        quoted = counts > 0
        first = data[st[quoted]]
        last = data[np.maximum(st[quoted] + ln[quoted] - 1, 0)]
        good = (counts[quoted] == 2) & (ln[quoted] >= 2) & (first == _QUOTE) & (last == _QUOTE)
        if not good.all():
            bad = int(np.flatnonzero(quoted)[np.flatnonzero(~good)[0]])
            raise DataFormatError(
                self.path, bad // lens.shape[1] + 2, None,
                "a quote inside a field: frames.csv fields may be quoted as a whole but cannot "
                "contain commas, quotes or line breaks",
            )
        st = st.copy()
        ln = ln.copy()
        st[quoted] += 1
        ln[quoted] -= 2
        self.starts, self.lens = st.reshape(starts.shape), ln.reshape(lens.shape)

    def text(self, i: int, j: int) -> str:
        """The text of field (row ``i``, column ``j``)."""
        s = int(self.starts[i, j])
        return self.data[s : s + int(self.lens[i, j])].tobytes().decode("utf-8")

    def window(self, j: int, width: int, *, right: bool) -> tuple[np.ndarray, np.ndarray]:
        """(n, width) bytes of column ``j``, left- or right-aligned, and the mask of real bytes.

        ``width`` is at most :attr:`pad`; bytes outside the field are garbage (see the mask).
        """
        starts, lens = self.starts[:, j], self.lens[:, j]
        view = sliding_window_view(self.padded, width)  # row r = padded[r : r + width]
        k = np.arange(width)
        if right:  # the window ends where the field ends
            mat = view[starts + lens + self.pad - width]
            inside = k[None, :] >= (width - lens)[:, None]
        else:
            mat = view[starts + self.pad]
            inside = k[None, :] < lens[:, None]
        return mat, inside


def _decimals(f: _Fields, j: int, *, integer: bool) -> tuple[np.ndarray, np.ndarray]:
    """Column ``j`` as numbers, and the mask of the fields that are plain ``-?digits[.digits]``.

    The digits of a plain field are read as one integer ``m`` with ``d`` digits after the point
    (float64 arithmetic on integers below 2**53 is exact); the value ``m / 10**d`` is then one
    correctly rounded division of two exact numbers, i.e. bit-identical to ``float(text)``.
    ``m`` comes from one dot product: with the point read as a digit 0 the field's digits are
    ``r = A * 10q + B`` (A the integer part, B < q = 10**d the fraction digits), and
    ``m = A * q + B = (r - B) / 10 + B``.
    Fields with more digits, or anything else, are left to the caller (mask False).
    """
    n = f.n
    out = np.zeros(n, np.int64 if integer else np.float64)
    lens = f.lens[:, j]
    fits = (lens >= 1) & (lens <= _MAX_FAST)
    if not fits.any():
        return out, fits
    width = int(lens[fits].max())
    mat, inside = f.window(j, width, right=True)
    mat = np.where(inside, mat, _ZERO)
    neg = (f.data[f.starts[:, j]] == _MINUS) & fits
    rows = np.flatnonzero(neg)
    mat[rows, width - lens[rows]] = _ZERO  # the sign
    dig = mat - np.uint8(_ZERO)  # digits 0..9; anything else wraps above 9
    digit = dig <= 9
    k = np.arange(width)
    w1 = 10.0 ** (width - 1 - k)  # place values without a point
    if integer:
        plain = fits & digit.all(axis=1) & (lens - neg >= 1)
        m = dig.astype(np.float64) @ w1
        plain &= m <= _EXACT
        out = np.where(neg, -m, m)
        return np.where(plain, out, 0).astype(np.int64), plain
    dot = mat == _DOT
    n_dots = np.count_nonzero(dot, axis=1)
    plain = fits & (digit | dot).all(axis=1) & (n_dots <= 1) & (lens - neg - n_dots >= 1)
    dig[~digit] = 0  # the point (and junk of rows that are not plain) counts as digit 0
    r = dig.astype(np.float64) @ w1  # the digits with the point as a 0 digit: A * 10q + B
    plain &= r <= _EXACT
    has_point = n_dots == 1
    frac = np.where(has_point, width - 1 - dot.argmax(axis=1), 0)
    q = 10.0**frac  # place value of the point's position; B < q are the fraction digits
    b = np.fmod(r, q)
    m = np.where(has_point, (r - b) / 10.0 + b, r)  # A * q + B: every step exact below 2**53
    v = m / q
    return np.where(plain, np.where(neg, -v, v), 0.0), plain


def _numbers(f: _Fields, j: int, col: str, columns: FrameColumns, *, integer: bool) -> np.ndarray:
    """Column ``j``: the plain fields vectorised, the others one by one (naming the first bad one)."""
    out, plain = _decimals(f, j, integer=integer)
    for i in np.flatnonzero(~plain).tolist():
        text = f.text(i, j)
        try:
            v = parse_number(text, integer=integer)
        except ValueError as exc:
            columns.fail(i, col, str(exc))
        if integer and abs(v) >= 2**62:
            columns.fail(i, col, f"frame number {text.strip()} out of range")
        out[i] = v
    return out


def _optional_numbers(f: _Fields, j: int, col: str, columns: FrameColumns) -> np.ndarray:
    """Column ``j`` as floats, NaN where a field is empty (a target-speed column)."""
    out, plain = _decimals(f, j, integer=False)
    for i in np.flatnonzero(~plain).tolist():
        text = f.text(i, j)
        if text.strip() == "":
            out[i] = np.nan
            continue
        try:
            out[i] = parse_number(text)
        except ValueError as exc:
            columns.fail(i, col, str(exc))
    return out


def _actions(f: _Fields, j: int, col: str, columns: FrameColumns) -> np.ndarray:
    n = f.n
    code = np.full(n, 99, np.int8)
    lens = f.lens[:, j]
    mat, inside = f.window(j, 4, right=False)
    words = np.ascontiguousarray(np.where(inside, mat, 0)).view("S4").reshape(n)
    for word, value in ACTION_CODES.items():
        code[(words == word.encode()) & (lens == len(word))] = value
    bad = np.flatnonzero(code == 99)
    if bad.size:
        i = int(bad[0])
        name = f.text(i, j)
        problem = "empty required value" if name == "" else f"unknown action {name!r}; expected one of acc, dec, hold"
        columns.fail(i, col, problem)
    return code


def _games(f: _Fields, j: int, index: dict[str, int], games_file: str, columns: FrameColumns) -> np.ndarray:
    """games.csv row of every frame row, by blocks of equal game_id bytes."""
    n = f.n
    lens = f.lens[:, j]
    if n == 0:
        return np.zeros(0, np.int64)
    empty = np.flatnonzero(lens < 1)
    if empty.size:
        columns.fail(int(empty[0]), "game_id", "empty required value")
    width = int(lens.max())
    mat, inside = f.window(j, width, right=False)
    ids = np.ascontiguousarray(np.where(inside, mat, 0)).view(f"S{width}").reshape(n)
    change = np.flatnonzero(ids[1:] != ids[:-1]) + 1
    block = np.concatenate([[0], change]).astype(np.int64)
    rows = np.empty(len(block), np.int64)
    for b, start in enumerate(block.tolist()):
        gid = f.text(start, j)
        if gid not in index:
            columns.fail(start, "game_id", f"unknown game_id {gid!r} (not in {games_file})")
        rows[b] = index[gid]
    return np.repeat(rows, np.diff(np.concatenate([block, [n]])))


def read_frames(path: Path, required: tuple[str, ...], optional: tuple[str, ...],
                index: dict[str, int], games_file: str,
                targets: tuple[str, ...] = ()) -> FrameColumns:
    """Read and type-check frames.csv.

    Args:
        path: the file.
        required: the required columns (``game_id``, ``frame``, the two actions).
        optional: the recorded-state columns read when present.
        targets: the target-speed columns read when present (empty fields: NaN).
        index: game_id -> games.csv row.
        games_file: name of games.csv, for messages.

    Raises:
        DataFormatError: naming line and column of the first problem.
    """
    raw = read_bytes(path)
    if b"\r" in raw:
        raw = raw.replace(b"\r\n", b"\n")
        cr = raw.find(b"\r")
        if cr >= 0:
            raise DataFormatError(path, raw.count(b"\n", 0, cr) + 1, None, "stray carriage return (CR)")
    if not raw.endswith(b"\n") or raw.endswith(b"\n\n"):  # one final newline, no blank lines
        raw = raw.rstrip(b"\n") + b"\n"
    head_end = raw.find(b"\n")
    header = [h.strip() for h in raw[:head_end].decode("utf-8").split(",")]
    header = [h[1:-1] if len(h) >= 2 and h[0] == h[-1] == '"' else h for h in header]
    if header == [""]:
        raise DataFormatError(path, 1, None, "empty file (no header)")
    header = check_header(path, header, required)
    col = {c: j for j, c in enumerate(header)}
    f = _Fields(path, np.frombuffer(raw, dtype=np.uint8), head_end + 1, len(header), b'"' in raw[head_end:])
    empty = np.zeros(0, np.int64)
    columns = FrameColumns(path, f.n, empty, empty, empty, empty)
    columns.game = _games(f, col["game_id"], index, games_file, columns)
    columns.frame = _numbers(f, col["frame"], "frame", columns, integer=True)
    columns.ped_action = _actions(f, col["ped_action"], "ped_action", columns)
    columns.veh_action = _actions(f, col["veh_action"], "veh_action", columns)
    columns.recorded = {c: _numbers(f, col[c], c, columns, integer=False) for c in optional if c in col}
    columns.targets = {c: _optional_numbers(f, col[c], c, columns) for c in targets if c in col}
    if columns.targets and len(columns.targets) != len(targets):
        raise DataFormatError(path, 1, None, f"target-speed columns come together: "
                              f"{', '.join(targets)}")
    return columns
