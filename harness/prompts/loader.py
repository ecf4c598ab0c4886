"""Finding and reading template files, confined to the template directories (docs/prompts.md).

User template directories are untrusted. A partial name is a relative ``/``-separated path
ending in ``.md.j2`` (no ``..``, no leading ``/``, no ``\\``); the file it names, symlinks
resolved, must lie inside the directory it was found in; a file is at most
:data:`MAX_FILE_BYTES` and UTF-8. Anything else is a :class:`~harness.prompts.errors.TemplateError`
-- never a read outside the directories.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import jinja2

from harness.prompts.errors import TemplateError
from harness.prompts.header import TEMPLATE_SUFFIX, strip_front_matter

#: Largest template or partial file, bytes (a file larger than the largest prompt is refused).
MAX_FILE_BYTES = 256 * 1024


class UnsafeName(ValueError):
    """A partial name that could leave the template directories (message says why)."""


def check_name(name: str) -> tuple[str, ...]:
    """The path parts of a partial name, or :class:`UnsafeName`."""
    if not isinstance(name, str):
        raise UnsafeName(f"partial name must be text, got {type(name).__name__}")
    parts = tuple(name.split("/"))
    if name.startswith("/") or "\\" in name or "\x00" in name or any(p in ("", ".", "..") for p in parts):
        raise UnsafeName(
            f"unsafe partial name {name!r}: use a relative path inside the templates directory "
            "(no '..', no leading '/')"
        )
    if not name.endswith(TEMPLATE_SUFFIX):
        raise UnsafeName(f"partial name {name!r} must end in {TEMPLATE_SUFFIX}")
    return parts


def confined(path: Path, directory: Path) -> Path:
    """``path`` if it (symlinks resolved) lies inside ``directory`` (resolved), else UnsafeName."""
    real = path.resolve()
    if not real.is_relative_to(directory):
        raise UnsafeName(f"{path.name} resolves to {real}, outside the templates directory {directory}")
    return path


def read_source(path: Path, directory: Path, max_bytes: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of a template file inside ``directory``, checked for size and UTF-8.

    Raises:
        TemplateError: outside the directory, unreadable, larger than ``max_bytes`` or not UTF-8
            (at the line of the first bad byte).
    """
    try:
        confined(path, directory)
    except UnsafeName as exc:
        raise TemplateError(path, 0, str(exc)) from None
    try:
        with path.open("rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise TemplateError(path, 0, f"cannot read: {exc.strerror or exc}") from None
    if len(data) > max_bytes:
        raise TemplateError(path, 0, f"file larger than {max_bytes} bytes")
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise TemplateError(path, line, f"not UTF-8 text (byte 0x{data[exc.start]:02x})") from None
    return data


class DirsLoader(jinja2.BaseLoader):
    """Loads ``name`` from the first directory that has it; strips front matter.

    ``sources`` (name -> (path, bytes)) is filled by the registry with the exact bytes it
    hashed; a name found there is served from it, so the compiled text is the hashed text.
    Any other name is looked up, confined and read like the registry does.
    """

    def __init__(self, dirs: Sequence[Path], max_bytes: int = MAX_FILE_BYTES):
        self.dirs = tuple(dirs)
        self.max_bytes = max_bytes
        self.sources: dict[str, tuple[Path, bytes]] = {}

    def find(self, name: str) -> tuple[Path, Path] | None:
        """(file, its directory) of the first directory holding ``name``; None if none does.

        Raises:
            UnsafeName: the name, or the file it names (a symlink), could leave the directories.
        """
        parts = check_name(name)
        for d in self.dirs:
            p = d.joinpath(*parts)
            if p.is_file():
                return confined(p, d), d
        return None

    def read(self, name: str) -> tuple[Path, bytes] | None:
        """(file, bytes) of ``name`` (see :meth:`find`, :func:`read_source`); None if missing."""
        found = self.find(name)
        if found is None:
            return None
        path, directory = found
        return path, read_source(path, directory, self.max_bytes)

    def get_source(self, environment: jinja2.Environment, template: str) -> tuple[str, str, Callable[[], bool]]:
        known = self.sources.get(template)
        if known is None:
            try:
                known = self.read(template)
            except UnsafeName as exc:
                raise jinja2.TemplateNotFound(str(exc)) from None
            if known is None:
                raise jinja2.TemplateNotFound(template)
        path, data = known
        return strip_front_matter(data.decode("utf-8")), str(path), lambda: True
