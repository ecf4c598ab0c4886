"""Reading ``games.csv``: one row per game, any number of free-text columns (csv rules).

The file is small (one row per game), so it is read with the stdlib ``csv`` module: fields
may be quoted and contain commas, quotes and line breaks; line numbers follow the file's
physical lines. docs/data-format.md "games.csv".
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from harness.data.errors import DataFormatError, check_header, parse_number, read_bytes

#: Characters a game_id may not contain (frames.csv is read without csv quoting rules).
GAME_ID_FORBIDDEN = ',"\r\n'
#: Optional games.csv column flagging a game a player left (docs/data-format.md): ``1`` /
#: ``true`` abandoned, ``0`` / ``false`` / empty (or no column) a complete game.
ABANDONED = "abandoned"
_TRUE, _FALSE = {"1", "true", "yes"}, {"", "0", "false", "no"}


def abandoned_mask(meta: dict, n: int) -> np.ndarray:
    """(n,) bool: the games flagged ``abandoned`` in games.csv (all False without the column).

    Args:
        meta: a data set's text columns (``Dataset.meta``).
        n: the number of games.

    Raises:
        ValueError: a value other than 1/0/true/false/yes/no/empty (names the row and value).
    """
    col = meta.get(ABANDONED)
    if col is None:
        return np.zeros(n, dtype=bool)
    out = np.zeros(n, dtype=bool)
    for i, raw in enumerate(col.tolist()):
        v = str(raw).strip().lower()
        if v in _TRUE:
            out[i] = True
        elif v not in _FALSE:
            raise ValueError(f"games.csv row {i + 1}, column {ABANDONED}: {raw!r} is not "
                             "1/0/true/false (empty = not abandoned)")
    return out


class GamesTable:
    """A CSV file read into columns of text, with line numbers for error messages.

    Args:
        path: the file.
        required: columns that must be present.

    Raises:
        DataFormatError: unreadable or non-UTF-8 file, CSV error, empty file, empty or
            duplicate column name, missing required column, wrong number of fields on a line.
    """

    def __init__(self, path: Path, required: tuple[str, ...]):
        self.path = path
        text = read_bytes(path).decode("utf-8")
        reader = csv.reader(text.splitlines(keepends=True))
        rows: list[list[str]] = []
        lines: list[int] = []
        try:
            header = next(reader, None)
            if header is None:
                raise DataFormatError(path, 1, None, "empty file (no header)")
            for row in reader:
                rows.append(row)
                lines.append(reader.line_num)
        except csv.Error as exc:
            raise DataFormatError(path, reader.line_num, None, f"CSV error: {exc}") from None
        while rows and not rows[-1]:  # trailing blank lines
            rows.pop()
            lines.pop()
        self.header = check_header(path, header, required)
        self.lines = lines
        ncol = len(self.header)
        for i, r in enumerate(rows):
            if len(r) != ncol:
                raise DataFormatError(path, lines[i], None, f"expected {ncol} fields, got {len(r)}")
        self.n = len(rows)
        cols = list(zip(*rows, strict=True)) if rows else [() for _ in self.header]
        self.cols: dict[str, tuple[str, ...]] = dict(zip(self.header, cols, strict=True))

    def line(self, i: int) -> int:
        """1-based file line of data row ``i``."""
        return self.lines[i]

    def fail(self, i: int, col: str | None, problem: str):
        """Raise the DataFormatError of row ``i``, column ``col``."""
        raise DataFormatError(self.path, self.line(i), col, problem)

    def text(self, col: str, *, required: bool = True) -> np.ndarray:
        """(n,) object array of the column's text; "" allowed only if not ``required``."""
        raw = self.cols[col]
        if required:
            for i, s in enumerate(raw):
                if s == "":
                    self.fail(i, col, "empty required value")
        return np.array(raw, dtype=object) if self.n else np.zeros(0, dtype=object)

    def game_ids(self, col: str = "game_id") -> list[str]:
        """The game ids: non-empty, unique, without commas, quotes or line breaks."""
        ids = self.text(col).tolist()
        first: dict[str, int] = {}
        for i, gid in enumerate(ids):
            if any(c in gid for c in GAME_ID_FORBIDDEN):
                self.fail(i, col, f"game_id {gid!r} must not contain commas, quotes or line breaks")
            if gid in first:
                self.fail(i, col, f"duplicate game_id {gid!r} (first on line {self.line(first[gid])})")
            first[gid] = i
        return ids

    def floats(self, col: str) -> np.ndarray:
        """(n,) finite floats of the column."""
        out = np.empty(self.n)
        for i, s in enumerate(self.cols[col]):
            try:
                out[i] = parse_number(s)
            except ValueError as exc:
                self.fail(i, col, str(exc))
        return out
