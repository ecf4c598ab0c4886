"""Limits of one template render and the size checks behind them (docs/prompts.md "Limits").

:class:`RenderLimits` are the bounds; a :class:`Budget` is what the running render has used
(one per render, found through a context variable so that includes and macros share it). The
``check_*`` functions estimate the size of a result *before* it is built, for the operations
whose result can be much larger than their inputs.
"""

from __future__ import annotations

import re
import string
import time
from contextvars import ContextVar
from dataclasses import dataclass, field
from typing import Any

from jinja2.sandbox import SecurityError
from jinja2.utils import Namespace


@dataclass(frozen=True, slots=True)
class RenderLimits:
    """Bounds on one render (docs/prompts.md "Limits"); far above what a real prompt needs.

    Attributes:
        timeout_s: wall-clock budget of one render, s.
        max_prompt_bytes: largest rendered prompt, UTF-8 bytes (256 KiB).
        max_text: longest text (characters) or largest list (items, nested ones counted) a
            template may build or write at once.
        max_work: all text one render may produce, buffers and discarded text included, chars.
        max_range: most items of one ``range(...)``.
        max_iterations: most loop iterations of one render, all loops together.
        max_int_bits: largest integer a ``*`` or ``**`` may produce, bits.
        max_depth: most nested calls (macro recursion).
    """

    timeout_s: float = 2.0
    max_prompt_bytes: int = 256 * 1024
    max_text: int = 256 * 1024
    max_work: int = 4 * 1024 * 1024
    max_range: int = 10_000
    max_iterations: int = 100_000
    max_int_bits: int = 4096
    max_depth: int = 64


class RenderLimitError(SecurityError):
    """A render exceeded one of its :class:`RenderLimits` (raised inside the template)."""


@dataclass(slots=True)
class Budget:
    """What one render has used so far."""

    limits: RenderLimits
    deadline: float
    iterations: int = 0
    work: int = 0
    depth: int = 0
    max_text: int = field(init=False)  # the limits the hot paths compare with, copied
    max_work: int = field(init=False)

    def __post_init__(self) -> None:
        self.max_text = self.limits.max_text
        self.max_work = self.limits.max_work

    def tick(self) -> None:
        """RenderLimitError once the deadline has passed."""
        if time.monotonic() > self.deadline:
            raise RenderLimitError(f"render time limit of {self.limits.timeout_s:g} s exceeded")

    def iterate(self, n: int) -> None:
        """Count ``n`` loop iterations (and check the clock)."""
        self.iterations += n
        if self.iterations > self.limits.max_iterations:
            raise RenderLimitError(f"more than {self.limits.max_iterations} loop iterations in one render")
        self.tick()

    def produce(self, n: int) -> None:
        """Count ``n`` characters of produced text."""
        self.work += n
        if self.work > self.limits.max_work:
            raise RenderLimitError(f"render produced more than {self.limits.max_work} characters of text")


#: The budget of the render running in this thread / task (None outside a render).
CURRENT_BUDGET: ContextVar[Budget | None] = ContextVar("harness_render_budget", default=None)

_PRINTF_SPEC = re.compile(r"%(?:\([^)]*\))?[#0\- +]*(\*|\d+)?(?:\.(\*|\d+))?")
_NUMBER = re.compile(r"\d+")


def size_of(obj: Any, limit: int) -> int:
    """Length of ``obj``'s text (``str``), estimated from above for containers and numbers.

    Nested containers are expanded (a list of the same list twice counts twice), each element
    counts its repr plus a separator, and every visited element counts at least 1, so the walk
    itself costs at most ``limit`` steps. RenderLimitError past ``limit``.
    """
    if isinstance(obj, str):
        if len(obj) > limit:
            raise RenderLimitError(f"text longer than {limit} characters")
        return len(obj)
    total = 0
    stack = [obj]
    while stack:
        o = stack.pop()
        if isinstance(o, str | bytes):
            total += len(o) + 4  # quotes and separator
        elif isinstance(o, bool) or o is None:
            total += 7
        elif isinstance(o, int):
            total += o.bit_length() // 3 + 4  # decimal digits, sign and separator
        elif isinstance(o, float):
            total += 26
        elif isinstance(o, list | tuple | set | frozenset):
            total += 2 + 2 * len(o)
            stack.extend(o)
        elif isinstance(o, dict):
            total += 2 + 4 * len(o)
            stack.extend(o.keys())
            stack.extend(o.values())
        elif isinstance(o, Namespace):
            total += 13
            stack.append(dict(object.__getattribute__(o, "_Namespace__attrs")))
        elif isinstance(o, range):
            total += 30
        else:  # objects print as their repr (a SnapshotFrame: about 300 characters)
            total += 400
        if total > limit:
            raise RenderLimitError(f"value too large: its text would exceed {limit} characters")
    return total


def safe_len(obj: Any) -> int | None:
    """``len(obj)``, or None for objects without a (representable) length."""
    try:
        return len(obj)
    except (TypeError, OverflowError):
        return None


def is_int(x: Any) -> bool:
    """An int that is not a bool."""
    return isinstance(x, int) and not isinstance(x, bool)


def check_printf(fmt: str, limit: int) -> None:
    """``fmt % args``: no ``*`` width and no width or precision above ``limit``."""
    for m in _PRINTF_SPEC.finditer(fmt):
        for g in m.groups():
            if g is not None and (g == "*" or int(g) > limit):
                raise RenderLimitError(f"format width or precision {g} larger than {limit}")


def check_format(fmt: str, limit: int) -> None:
    """``fmt.format(...)``: no nested fields in a spec and no number above ``limit`` in one."""
    try:
        fields = list(string.Formatter().parse(fmt))
    except ValueError as exc:
        raise RenderLimitError(f"bad format string: {exc}") from None
    for _literal, _name, spec, _conv in fields:
        if spec and "{" in spec:
            raise RenderLimitError("nested replacement fields in a format spec are not allowed")
        for g in _NUMBER.findall(spec or ""):
            if int(g) > limit:
                raise RenderLimitError(f"format width or precision {g} larger than {limit}")


def check_replace(s: str, old: str, new: str, count: Any, limit: int) -> None:
    """``s.replace(old, new, count)``: the result's length, before it is built."""
    occurrences = len(s) + 1 if old == "" else s.count(old)
    if is_int(count) and count >= 0:
        occurrences = min(occurrences, count)
    if len(s) + occurrences * (len(new) - len(old)) > limit:
        raise RenderLimitError(f"text longer than {limit} characters (replace)")


def check_join(sep: str, items: Any, limit: int) -> None:
    """``sep.join(items)``: the result's size, before it is built (sized ``items`` only)."""
    n = safe_len(items)
    if n is None:
        return
    if size_of(items, limit) + len(sep) * max(n - 1, 0) > limit:
        raise RenderLimitError(f"text longer than {limit} characters (join)")


def check_filter_growth(name: str, s: str, rest: tuple, kwargs: dict, limit: int) -> None:
    """Filters whose result can be much longer than their input: estimate it first."""
    if name == "replace" and len(rest) >= 2:
        check_replace(s, str(rest[0]), str(rest[1]), rest[2] if len(rest) > 2 else kwargs.get("count"), limit)
    elif name == "indent":
        width = rest[0] if rest else kwargs.get("width", 4)
        w = len(width) if isinstance(width, str) else int(width)
        if len(s) + (s.count("\n") + 1) * max(w, 0) > limit:
            raise RenderLimitError(f"text longer than {limit} characters (indent)")
    elif name == "wordwrap":
        width = rest[0] if rest else kwargs.get("width", 79)
        wrap = rest[2] if len(rest) > 2 else kwargs.get("wrapstring") or "\n"
        if len(s) + (len(s) // max(int(width), 1) + 1) * len(str(wrap)) > limit:
            raise RenderLimitError(f"text longer than {limit} characters (wordwrap)")
    elif name == "format":
        check_printf(s, limit)
    elif name == "join":
        check_join(str(rest[0]) if rest else str(kwargs.get("d", "")), s, limit)


