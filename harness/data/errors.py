"""The one exception of the data format, and the text rules both CSV readers share.

:class:`DataFormatError` names the file, the line (1 = the header) and the column of the first
problem (docs/data-format.md "Validation"); :func:`read_bytes` reads a file as UTF-8 text,
:func:`check_header` checks its header line, :func:`parse_number` one numeric field.
"""

from __future__ import annotations

import math
from pathlib import Path

_BOM = b"\xef\xbb\xbf"


class DataFormatError(ValueError):
    """A data file breaks the format; the message names file, line and column.

    Attributes:
        path: the offending file.
        line: 1-based line number (1 = the header), or ``None``.
        column: the column name, or ``None``.
        problem: what is wrong (one line).
    """

    def __init__(self, path: Path | str, line: int | None, column: str | None, problem: str):
        self.path = Path(path)
        self.line = line
        self.column = column
        self.problem = " ".join(str(problem).split())
        where = str(path)
        if line is not None:
            where += f":{line}"
        if column is not None:
            where += f": column {column!r}"
        super().__init__(f"{where}: {self.problem}")


def read_bytes(path: Path) -> bytes:
    """The bytes of a data file without a UTF-8 BOM, checked to be UTF-8 text without NUL bytes.

    Raises:
        DataFormatError: file missing or unreadable, not UTF-8 (e.g. latin-1 or binary; at the
            line of the first bad byte), or containing a NUL byte.
    """
    if not path.is_file():
        raise DataFormatError(path, None, None, "file not found")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DataFormatError(path, None, None, f"cannot read: {exc.strerror or exc}") from None
    if raw.startswith(_BOM):
        raw = raw[len(_BOM) :]
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise DataFormatError(
            path, line, None, f"not UTF-8 text (byte 0x{raw[exc.start]:02x}); save the file as UTF-8"
        ) from None
    nul = raw.find(b"\x00")
    if nul >= 0:
        raise DataFormatError(path, raw.count(b"\n", 0, nul) + 1, None, "NUL byte (a binary file?)")
    return raw


def parse_number(text: str, *, integer: bool = False) -> int | float:
    """The number in one field (``int()`` / ``float()`` rules, finite).

    Raises:
        ValueError: with the problem as the data-format messages word it (empty required
            value, not an integer, not a number, not a finite number).
    """
    if text.strip() == "":
        raise ValueError("empty required value")
    try:
        value = int(text) if integer else float(text)
    except ValueError:
        raise ValueError(f"not an integer: {text!r}" if integer else f"not a number: {text!r}") from None
    if not integer and not math.isfinite(value):
        raise ValueError(f"not a finite number: {text!r}")
    return value


def check_header(path: Path, header: list[str], required: tuple[str, ...]) -> list[str]:
    """The column names (stripped), checked: none empty, none twice, every required one present.

    Raises:
        DataFormatError: at line 1, naming the column.
    """
    names = [h.strip() for h in header]
    seen: set[str] = set()
    for h in names:
        if h == "":
            raise DataFormatError(path, 1, None, "empty column name in the header")
        if h in seen:
            raise DataFormatError(path, 1, h, "duplicate column in the header")
        seen.add(h)
    for col in required:
        if col not in seen:
            raise DataFormatError(path, 1, col, "missing required column")
    return names
