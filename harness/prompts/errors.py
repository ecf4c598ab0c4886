"""The one exception type of the prompts stage for template problems (docs/prompts.md).

Every problem in a template file -- header, Jinja syntax, unsafe or missing partial, unreadable
file, undefined variable, exceeded render limit, any error raised while rendering -- is a
:class:`TemplateError` located by file and line, whichever of ``render``, ``template_hash``,
``info``, ``dependencies`` or ``validate`` finds it. An unknown strategy id is an
:class:`UnknownTemplateError` (also a ``KeyError``, as before).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path


def suggest(word: str, choices: list[str], n: int = 2) -> str:
    """``" (did you mean X?)"`` for the closest ids (case-insensitive), or ``""``."""
    low = {c.lower(): c for c in choices}
    close = difflib.get_close_matches(word.lower(), list(low), n=n, cutoff=0.6)
    return f" (did you mean {' or '.join(low[c] for c in close)}?)" if close else ""


class TemplateError(ValueError):
    """A problem in a template file, located by file and line (1-based; 0 when unknown).

    Attributes:
        file: the template file (absolute path as text), or the id for an unknown template.
        line: 1-based line, 0 when the problem has no line (file too large, unknown id).
        message: one line, without the location.
    """

    def __init__(self, file: str | Path, line: int, message: str):
        self.file = str(file)
        self.line = int(line or 0)
        self.message = " ".join(str(message).split())  # always one line
        super().__init__(f"{self.file}:{self.line}: {self.message}")

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.message}"


class UnknownTemplateError(TemplateError, KeyError):
    """No strategy template has this id (a ``KeyError`` too, for callers that catch that)."""

    def __init__(self, template_id: str, available: list[str]):
        super().__init__(template_id, 0, f"unknown template {template_id!r}{suggest(template_id, list(available))}; "
                         f"available: {', '.join(available)}")

    def __str__(self) -> str:
        return self.message


@dataclass(frozen=True, slots=True)
class TemplateIssue:
    """One finding of :func:`harness.prompts.validate.validate`."""

    file: str
    line: int
    message: str

    @classmethod
    def of(cls, exc: TemplateError) -> TemplateIssue:
        """The issue of a :class:`TemplateError`."""
        return cls(exc.file, exc.line, exc.message)

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.message}"
