"""A strategy template's YAML front matter, validated by a pydantic model (Supp. Note 3).

A strategy file starts with ``---``, the keys ``id``, ``version``, ``description`` and
``snapshot``, and ``---``; see docs/prompts.md "Template format". :func:`parse_header` returns
its :class:`TemplateInfo` or raises :class:`~harness.prompts.errors.TemplateError` at the line
of the offending key.
"""

from __future__ import annotations

import re
import reprlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, ValidationInfo, field_validator

from harness.prompts.errors import TemplateError

#: File name ending of templates and partials.
TEMPLATE_SUFFIX = ".md.j2"
#: Augmented snapshot fields a template may ask for (Fig. S5 bottom).
AUGMENTED_FIELDS: tuple[str, ...] = ("svo", "cum_entropy", "svo_sum")
#: SnapshotFrame attributes behind each augmented field.
FIELD_FRAME_ATTRS: dict[str, tuple[str, ...]] = {
    "svo": ("svo_ped", "svo_veh"),
    "cum_entropy": ("cum_entropy",),
    "svo_sum": ("svo_sum",),
}

_ID_PATTERN = r"^[a-z0-9][a-z0-9_\-]*$"
_REPR = reprlib.Repr()
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxstring, _REPR.maxother = 2, 4, 4, 60, 60


def _short(value: Any) -> str:
    """A bounded repr (a YAML alias bomb must not hang an error message)."""
    return _REPR.repr(value)


class TemplateHeader(BaseModel):
    """The front matter of a strategy file (all four keys required, no others).

    ``snapshot`` is ``standard`` (Fig. S5 top), ``augmented`` (all of :data:`AUGMENTED_FIELDS`)
    or a list of augmented field names. Validation needs ``context={"expected_id": stem}``.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str
    version: str
    description: str
    snapshot: frozenset[str]

    @field_validator("id", mode="before")
    @classmethod
    def _id(cls, value: Any, info: ValidationInfo) -> Any:
        if not isinstance(value, str) or not re.match(_ID_PATTERN, value):
            raise ValueError(f"invalid id {_short(value)}: use lowercase letters, digits, '_' or '-'")
        expected = (info.context or {}).get("expected_id")
        if expected is not None and value != expected:
            raise ValueError(f"id {value!r} must equal the file name's stem {expected!r}")
        return value

    @field_validator("version", mode="before")
    @classmethod
    def _version(cls, value: Any) -> str:
        if isinstance(value, bool) or not isinstance(value, str | int | float):
            raise ValueError(f"invalid version {_short(value)}: use a string")
        return str(value)

    @field_validator("description", mode="before")
    @classmethod
    def _description(cls, value: Any) -> str:
        if not isinstance(value, str):
            raise ValueError("description must be a string")
        return value.strip()

    @field_validator("snapshot", mode="before")
    @classmethod
    def _snapshot(cls, value: Any) -> frozenset[str]:
        if value == "standard":
            return frozenset()
        if value == "augmented":
            return frozenset(AUGMENTED_FIELDS)
        if isinstance(value, list) and all(isinstance(s, str) for s in value):
            bad = [s for s in value if s not in AUGMENTED_FIELDS]
            if bad:
                raise ValueError(f"unknown snapshot field(s) {_short(bad)}; allowed: {list(AUGMENTED_FIELDS)}")
            return frozenset(value)
        raise ValueError(
            f"snapshot must be 'standard', 'augmented' or a list of {list(AUGMENTED_FIELDS)}, got {_short(value)}"
        )


#: Header keys, in the order they are checked and documented.
HEADER_KEYS: tuple[str, ...] = tuple(TemplateHeader.model_fields)


@dataclass(frozen=True, slots=True)
class TemplateInfo:
    """A strategy template's header and location.

    Attributes:
        id: the strategy id (equals the file name without ``.md.j2``).
        version: the template's version string.
        description: one line.
        snapshot_fields: augmented snapshot fields the template shows (subset of
            ``AUGMENTED_FIELDS``); empty for the standard snapshot of Fig. S5 (top).
        path: the file.
        directory: the templates directory it was found in.
    """

    id: str
    version: str
    description: str
    snapshot_fields: frozenset[str]
    path: Path
    directory: Path

    @property
    def snapshot(self) -> Literal["standard", "augmented", "partial"]:
        """``"standard"``, ``"augmented"`` (all three fields) or ``"partial"``."""
        if not self.snapshot_fields:
            return "standard"
        if self.snapshot_fields == frozenset(AUGMENTED_FIELDS):
            return "augmented"
        return "partial"

    @property
    def frame_attrs(self) -> tuple[str, ...]:
        """SnapshotFrame attributes the template needs to be non-null."""
        return tuple(a for f in AUGMENTED_FIELDS if f in self.snapshot_fields for a in FIELD_FRAME_ATTRS[f])

    @property
    def name(self) -> str:
        """Jinja name of the template."""
        return self.id + TEMPLATE_SUFFIX


def split_front_matter(text: str) -> tuple[str | None, int]:
    """Return (YAML text or None, number of lines the front matter spans incl. both ``---``).

    The count is -1 when the front matter is opened but never closed.
    """
    lines = text.split("\n")
    if not lines or lines[0].rstrip() != "---":
        return None, 0
    for i in range(1, len(lines)):
        if lines[i].rstrip() == "---":
            return "\n".join(lines[1:i]), i + 1
    return None, -1


def strip_front_matter(text: str) -> str:
    """Replace the front matter by a Jinja comment spanning as many lines (keeps line numbers)."""
    _, n = split_front_matter(text)
    if n <= 0:
        return text
    body = text.split("\n", n)[n] if text.count("\n") >= n else ""
    return "{#" + "\n" * n + "-#}" + body


def _key_line(text: str, key: str) -> int:
    m = re.search(rf"^{re.escape(key)}\s*:", text, re.MULTILINE)
    return text[: m.start()].count("\n") + 1 if m else 1


def _first_error(exc: ValidationError) -> tuple[str, str]:
    """(key, message) of the error to report: unknown keys first, then missing, then by key."""
    rank = {"extra_forbidden": 0, "missing": 1}
    errors = sorted(
        exc.errors(),
        key=lambda e: (rank.get(e["type"], 2), HEADER_KEYS.index(e["loc"][0]) if e["loc"][0] in HEADER_KEYS else 0),
    )
    e = errors[0]
    key = str(e["loc"][0]) if e["loc"] else ""
    if e["type"] == "extra_forbidden":
        return key, f"unknown header field {key!r}; allowed: {list(HEADER_KEYS)}"
    if e["type"] == "missing":
        return "", f"missing header field {key!r}"
    message = e["msg"].removeprefix("Value error, ")
    return key, message


def parse_header(path: str | Path, text: str) -> TemplateInfo:
    """Parse and check a strategy file's YAML header (``text`` is the whole file).

    Raises:
        TemplateError: with file and line of a missing, unknown or invalid header field.
    """
    path = Path(path)
    header, n = split_front_matter(text)
    if n == -1:
        raise TemplateError(path, 1, "front matter opened with '---' but never closed")
    if header is None:
        raise TemplateError(path, 1, "missing YAML front matter (---, id, version, description, snapshot, ---)")
    try:
        data = yaml.safe_load(header) or {}
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 2 if mark is not None else 1
        raise TemplateError(path, line, f"invalid YAML header: {getattr(exc, 'problem', exc)}") from None
    except RecursionError:
        raise TemplateError(path, 2, "invalid YAML header: nested too deeply") from None
    if not isinstance(data, dict):
        raise TemplateError(path, 2, "YAML header must be a mapping")
    data = {k: v for k, v in data.items() if v is not None and v != ""}  # empty = missing
    stem = path.name[: -len(TEMPLATE_SUFFIX)] if path.name.endswith(TEMPLATE_SUFFIX) else path.stem
    try:
        h = TemplateHeader.model_validate(data, context={"expected_id": stem})
    except ValidationError as exc:
        key, message = _first_error(exc)
        raise TemplateError(path, _key_line(text, key) if key else 1, message) from None
    return TemplateInfo(
        id=h.id,
        version=h.version,
        description=h.description,
        snapshot_fields=h.snapshot,
        path=path,
        directory=path.parent,
    )
