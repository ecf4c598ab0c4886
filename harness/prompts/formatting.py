"""Number formatting of the prompts (Fig. S5; docs/prompts.md "Numbers").

Positions, speeds, distances, times, cumulative entropy and the entropy threshold have 2
decimals; SVO angles and their sum (degrees) 1 decimal. A number that rounds to zero is written
without a minus sign (``-0.001`` -> ``0.00``): :func:`drop_negative_zero` is the one place that
rule lives.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

#: SnapshotFrame fields written with 1 decimal (degrees); every other number gets 2 (Fig. S5).
DEGREE_FIELDS: frozenset[str] = frozenset({"svo_ped", "svo_veh", "svo_sum"})
_BASE_FIELDS = ("t", "ped_x", "ped_v", "ped_dist", "ped_ttc", "veh_y", "veh_v", "veh_dist", "veh_ttc")
_AUG_FIELDS = ("svo_ped", "svo_veh", "cum_entropy", "svo_sum")
_SEP = "\x00"
_BASE_FMT = _SEP.join(["%.2f"] * len(_BASE_FIELDS))
_AUG_FMT = _SEP.join("%.1f" if n in DEGREE_FIELDS else "%.2f" for n in _AUG_FIELDS)


def drop_negative_zero(text: str) -> str:
    """``"-0.00"`` -> ``"0.00"``: a fixed-point text that reads as zero loses its minus sign."""
    if text[:1] == "-" and not text.strip("-0."):
        return text[1:]
    return text


def format_number(value: Any, digits: int = 2) -> str:
    """Fixed-point text of a number with ``digits`` decimals, ``-0.00`` written ``0.00``.

    Raises:
        TypeError: ``value`` is None (a missing snapshot field) or not a number.
    """
    if value is None:
        raise TypeError("a number to format is None (missing snapshot field?)")
    return drop_negative_zero(f"{float(value):.{int(digits)}f}")


def num(value: Any) -> str:
    """Filter ``num``: :func:`format_number` with 2 decimals."""
    return format_number(value, 2)


def deg(value: Any) -> str:
    """Filter ``deg``: :func:`format_number` with 1 decimal (SVO angles, degrees)."""
    return format_number(value, 1)


class FrameText(dict):
    """One snapshot frame as already-formatted text (the ``frames_text`` template variable).

    Keys: every :class:`~harness.types.SnapshotFrame` field formatted as the ``num`` / ``deg``
    filters would (2 decimals; SVO fields 1 decimal; ``frame`` as an integer), null augmented
    fields left out (using one is an undefined-variable error), plus ``index`` (1-based
    position in the snapshot, text) and ``current`` (true for the last frame). Only strings
    and bools inside, so the environment reads its keys as attributes without the sandbox's
    per-access checks.
    """

    __slots__ = ()


def _texts(fmt: str, values: tuple) -> list[str]:
    text = fmt % values
    parts = text.split(_SEP)
    if "-0" in text:
        parts = [drop_negative_zero(p) for p in parts]
    return parts


def _format_fields(frame: Any, names: Sequence[str]) -> dict[str, str]:
    return {
        name: format_number(value, 1 if name in DEGREE_FIELDS else 2)
        for name in names
        if (value := getattr(frame, name)) is not None
    }


def frames_text(frames: Sequence[Any]) -> list[FrameText]:
    """Pre-format a snapshot's frames for the templates (see :class:`FrameText`).

    One ``%``-format per frame and group of fields (the same text as :func:`format_number`).
    """
    out: list[FrameText] = []
    last = len(frames)
    for i, f in enumerate(frames, start=1):
        base = (f.t, f.ped_x, f.ped_v, f.ped_dist, f.ped_ttc, f.veh_y, f.veh_v, f.veh_dist, f.veh_ttc)
        if None in base:  # a null field: leave it out (an undefined variable if used)
            row = FrameText(_format_fields(f, _BASE_FIELDS))
        else:
            row = FrameText(zip(_BASE_FIELDS, _texts(_BASE_FMT, base), strict=True))
        aug = (f.svo_ped, f.svo_veh, f.cum_entropy, f.svo_sum)
        if None not in aug:
            row.update(zip(_AUG_FIELDS, _texts(_AUG_FMT, aug), strict=True))
        elif aug != (None, None, None, None):
            row.update(_format_fields(f, _AUG_FIELDS))
        row["frame"] = str(f.frame)
        row["index"] = str(i)
        row["current"] = i == last
        out.append(row)
    return out
