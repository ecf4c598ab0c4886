"""Tables that fit the terminal: the leaderboard, the preflight and the usage tables at 80
columns and wider (issue 33; docs/reports.md "Narrow terminals").

rich squeezes a table wider than the console by cutting its cells ("$5.88-6…") or emptying
them altogether. :func:`fit_table` never lets it: it tries the table as declared, then applies
the caller's steps one at a time (shorter headers, a column left out, a compact frame) until
the table's narrowest rendering fits. Cells of ``no_wrap`` columns then print in full on one
line; the cells of ``wrap`` columns (reasons, notes) may break at spaces, never inside a word.
If nothing fits, the columns marked ``fold`` (names) fold across lines, still shown in full;
on a console narrower still, every cell folds (never an ellipsis, never an emptied cell).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

#: A step that shortens the headers (``Column.short``).
SHORT = "short"
#: A step that drops the outer frame and the padding of the edge columns (4 columns).
COMPACT = "compact"


@dataclass(frozen=True)
class Column:
    """A column of a fitted table.

    Attributes:
        key: the name the caller's steps use to leave it out.
        header: the header at full width.
        short: a shorter header (after the ``SHORT`` step); ``None``: the header.
        justify: ``left`` or ``right``.
        wrap: the cells may break at spaces (long texts); otherwise a cell is one line.
        fold: when nothing else fits, the cells fold across lines (long names: shown whole,
            on two lines); other columns stay one line.
    """

    key: str
    header: str
    short: str | None = None
    justify: str = "right"
    wrap: bool = False
    fold: bool = False


@dataclass
class Fitted:
    """The table that fits, and what was given up for it.

    Attributes:
        table: the ``rich.table.Table``.
        dropped: headers of the columns left out, in the order they were dropped.
        folded: nothing fitted: the ``fold`` columns fold across lines (shown in full).
    """

    table: Any
    dropped: list[str]
    folded: bool = False


def _build(columns: Sequence[Column], rows: Sequence[Sequence[Any]], keep: set[str],
           short: bool, compact: bool, fold: bool, table_kw: dict[str, Any]) -> Any:
    from rich.table import Table

    kw = dict(table_kw)
    if compact:
        kw.update(show_edge=False, pad_edge=False)
    t = Table(**kw)
    idx = [i for i, c in enumerate(columns) if c.key in keep]
    for i in idx:
        c = columns[i]
        t.add_column(c.short if short and c.short else c.header, justify=c.justify,
                     no_wrap=not (c.wrap or (fold and c.fold)), overflow="fold")
    for r in rows:
        t.add_row(*(r[i] for i in idx))
    return t


#: The narrowest a folding column (a long name) gets, in characters.
FOLD_MIN = 8


def _layout(columns: Sequence[Column], table: Any, width: int, fold: bool
            ) -> dict[int, int] | None:
    """The content widths of the flexible columns that make ``table`` fit ``width``, or
    ``None`` when it cannot: every one-line column at its widest cell, every wrapping column at
    least at its longest word (a folding one, with ``fold``, at least :data:`FOLD_MIN`), the
    room left shared out among them up to their widest cells."""
    from rich.console import Console

    wide = Console(width=100_000)
    need = table._extra_width
    flex: list[list[int]] = []  # [index, width so far, widest, padding]
    for i, (c, col) in enumerate(zip(columns, table.columns, strict=True)):
        m = table._measure_column(wide, wide.options, col)
        pad = table._get_padding_width(i)
        if c.wrap or (fold and c.fold):
            lo = m.minimum if c.wrap else min(m.maximum, FOLD_MIN + pad)
            flex.append([i, lo, m.maximum, pad])
            need += lo
        else:
            need += m.maximum
    room = width - need
    if room < 0:
        return None
    for f in flex:  # a folding name first gets what it needs to be one line
        if not columns[f[0]].wrap:
            grow = min(room, f[2] - f[1])
            f[1], room = f[1] + grow, room - grow
    for _ in range(room):  # then one column at a time to the one furthest from its widest
        f = max(flex, key=lambda f: f[2] - f[1], default=None)
        if f is None or f[1] >= f[2]:
            break
        f[1] += 1
    return {i: w - pad for i, w, _, pad in flex}


def fit_table(columns: Sequence[Column], rows: Sequence[Sequence[Any]], width: int | None,
              steps: Sequence[str] = (SHORT, COMPACT), **table_kw: Any) -> Fitted:
    """The table of ``rows`` (one cell per column, text or rich renderables) that fits
    ``width`` columns.

    Args:
        columns: the columns, in order.
        rows: the cells.
        width: the console's columns (``None``: no limit, the table as declared).
        steps: applied one at a time, cumulatively, until the table fits: :data:`SHORT`,
            :data:`COMPACT`, or a column ``key`` to leave out. Past the last, the ``fold``
            columns fold.
        table_kw: passed to ``rich.table.Table`` (title, caption, ...).
    """
    keep = {c.key for c in columns}
    short = compact = False
    dropped: list[str] = []
    if width is None:
        return Fitted(_build(columns, rows, keep, short, compact, False, table_kw), dropped)
    header = {c.key: c.header for c in columns}
    for fold, step in [*((False, s) for s in (None, *steps)), (True, None)]:
        if step == SHORT:
            short = True
        elif step == COMPACT:
            compact = True
        elif step is not None and step in keep:
            keep.discard(step)
            dropped.append(header[step])
        table = _build(columns, rows, keep, short, compact, fold, table_kw)
        used = [c for c in columns if c.key in keep]
        widths = _layout(used, table, width, fold)
        if widths is not None:
            for i, w in widths.items():
                table.columns[i].width = w
            return Fitted(table, dropped, fold)
    for col in table.columns:  # a very narrow console: every cell folds, none is cut
        col.no_wrap = False
    return Fitted(table, dropped, True)


def left_out_line(dropped: Sequence[str], width: int, more: str) -> str:
    """The note under a fitted table naming the columns it left out (``""``: none)."""
    if not dropped:
        return ""
    return f"left out at {width} columns: {', '.join(dropped)} ({more})"
