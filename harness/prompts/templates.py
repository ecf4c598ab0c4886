"""Versioned prompt templates: discovery, headers, rendering, hashing, validation (Supp. Note 3).

A strategy is one file ``<id>.md.j2`` at the top of a templates directory: YAML front matter
(``id``, ``version``, ``description``, ``snapshot``) between ``---`` lines, then a Jinja2 body
rendered in a :class:`jinja2.sandbox.SandboxedEnvironment` with :class:`jinja2.StrictUndefined`.
Shared text (Figs. S2-S8) lives in ``partials/*.md.j2``. Directories are searched in priority
order (user directories first, the repository's ``prompt_templates/`` last), for strategies and
partials alike, so a user directory may add strategies or override any file.

The rendered text is split into chat messages at lines ``<|message:system|>`` /
``<|message:user|>``; every strategy shares ``partials/layout.md.j2`` (system = task context,
Figs. S2-S4; user = snapshot, decision task, output specification, Figs. S5-S8). See
docs/prompts.md.
"""

from __future__ import annotations

import hashlib
import os
import re
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jinja2
import yaml
from jinja2 import nodes
from jinja2.loaders import split_template_path
from jinja2.sandbox import SandboxedEnvironment

from harness.types import PromptContext, RenderedPrompt, Role, other_role

#: File name ending of templates and partials.
TEMPLATE_SUFFIX = ".md.j2"
#: Sub-directory of a templates directory that holds partials (never strategies).
PARTIALS_DIR = "partials"
#: Environment variable naming user template directories (os.pathsep-separated).
ENV_VAR = "HARNESS_TEMPLATES"
#: Augmented snapshot fields a template may ask for (Fig. S5 bottom).
AUGMENTED_FIELDS: tuple[str, ...] = ("svo", "cum_entropy", "svo_sum")
#: SnapshotFrame attributes behind each augmented field.
FIELD_FRAME_ATTRS: dict[str, tuple[str, ...]] = {
    "svo": ("svo_ped", "svo_veh"),
    "cum_entropy": ("cum_entropy",),
    "svo_sum": ("svo_sum",),
}
#: Header keys.
HEADER_REQUIRED = ("id", "version", "description", "snapshot")
ROLE_NAMES: dict[str, str] = {"ped": "pedestrian", "veh": "vehicle"}

#: Strategy groups for :func:`resolve_strategies`.
PAPER_STRATEGIES: tuple[str, ...] = ("base", "scot", "ra", "hsn")
#: Fig. 5a order: Base -> +A/+V/+P -> +AV/+AP/+PV -> HSN (ids: va = +AV, pa = +AP, pv = +PV).
ABLATION_STRATEGIES: tuple[str, ...] = ("base", "a", "v", "p", "va", "pa", "pv", "hsn")

_ID_RE = re.compile(r"^[a-z0-9][a-z0-9_\-]*$")
# no leading ``^`` (it defeats the regex engine's literal-prefix search); line start checked in code
_MESSAGE_RE = re.compile(r"<\|message:(system|user|assistant)\|>[ \t]*$", re.MULTILINE)
_BLANK_RUN_RE = re.compile(r"\n\n\n+")


def repo_templates_dir() -> Path:
    """The repository's ``prompt_templates/`` directory."""
    return Path(__file__).resolve().parents[2] / "prompt_templates"


class TemplateError(Exception):
    """A problem in a template file, located by file and line (1-based; 0 when unknown)."""

    def __init__(self, file: str | Path, line: int, message: str):
        self.file = str(file)
        self.line = int(line or 0)
        self.message = message
        super().__init__(f"{self.file}:{self.line}: {message}")


@dataclass(frozen=True, slots=True)
class TemplateIssue:
    """One finding of :func:`validate`."""

    file: str
    line: int
    message: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.message}"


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
    def snapshot(self) -> str:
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


# --------------------------------------------------------------------------- front matter


def split_front_matter(text: str) -> tuple[str | None, int]:
    """Return (YAML text or None, number of lines the front matter spans incl. both ``---``)."""
    lines = text.split("\n")
    if not lines or lines[0].rstrip() != "---":
        return None, 0
    for i in range(1, len(lines)):
        if lines[i].rstrip() == "---":
            return "\n".join(lines[1:i]), i + 1
    return None, -1  # opened, never closed


def _strip_front_matter(text: str) -> str:
    """Replace the front matter by a Jinja comment spanning as many lines (keeps line numbers)."""
    _, n = split_front_matter(text)
    if n <= 0:
        return text
    body = text.split("\n", n)[n] if text.count("\n") >= n else ""
    return "{#" + "\n" * n + "-#}" + body


def _key_line(text: str, key: str) -> int:
    m = re.search(rf"^{re.escape(key)}\s*:", text, re.MULTILINE)
    return text[: m.start()].count("\n") + 1 if m else 1


def parse_header(path: str | Path, text: str | None = None) -> TemplateInfo:
    """Parse and check a strategy file's YAML header.

    Raises:
        TemplateError: with file and line of a missing, unknown or invalid header field.
    """
    path = Path(path)
    if text is None:
        text = path.read_text(encoding="utf-8")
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
    if not isinstance(data, dict):
        raise TemplateError(path, 2, "YAML header must be a mapping")
    unknown = set(data) - set(HEADER_REQUIRED)
    if unknown:
        key = sorted(unknown)[0]
        raise TemplateError(path, _key_line(text, key), f"unknown header field {key!r}; allowed: {list(HEADER_REQUIRED)}")
    for key in HEADER_REQUIRED:
        if key not in data or data[key] is None or data[key] == "":
            raise TemplateError(path, 1, f"missing header field {key!r}")
    expected_id = path.name[: -len(TEMPLATE_SUFFIX)] if path.name.endswith(TEMPLATE_SUFFIX) else path.stem
    tid = data["id"]
    if not isinstance(tid, str) or not _ID_RE.match(tid):
        raise TemplateError(path, _key_line(text, "id"), f"invalid id {tid!r}: use lowercase letters, digits, '_' or '-'")
    if tid != expected_id:
        raise TemplateError(path, _key_line(text, "id"), f"id {tid!r} must equal the file name's stem {expected_id!r}")
    version = data["version"]
    if not isinstance(version, str | int | float) or isinstance(version, bool):
        raise TemplateError(path, _key_line(text, "version"), f"invalid version {version!r}: use a string")
    if not isinstance(data["description"], str):
        raise TemplateError(path, _key_line(text, "description"), "description must be a string")
    snap = data["snapshot"]
    if snap == "standard":
        fields: frozenset[str] = frozenset()
    elif snap == "augmented":
        fields = frozenset(AUGMENTED_FIELDS)
    elif isinstance(snap, list) and all(isinstance(s, str) for s in snap):
        bad = [s for s in snap if s not in AUGMENTED_FIELDS]
        if bad:
            raise TemplateError(
                path, _key_line(text, "snapshot"), f"unknown snapshot field(s) {bad}; allowed: {list(AUGMENTED_FIELDS)}"
            )
        fields = frozenset(snap)
    else:
        raise TemplateError(
            path,
            _key_line(text, "snapshot"),
            f"snapshot must be 'standard', 'augmented' or a list of {list(AUGMENTED_FIELDS)}, got {snap!r}",
        )
    return TemplateInfo(
        id=tid,
        version=str(version),
        description=data["description"].strip(),
        snapshot_fields=fields,
        path=path,
        directory=path.parent,
    )


# --------------------------------------------------------------------------- jinja plumbing


class _DirsLoader(jinja2.BaseLoader):
    """Loads ``name`` from the first directory that has it; strips front matter.

    ``sources`` (name -> (path, bytes)) is filled by the registry with the exact bytes it
    hashed; a name found there is served from it, so the compiled text is the hashed text.
    """

    def __init__(self, dirs: Sequence[Path]):
        self.dirs = tuple(dirs)
        self.sources: dict[str, tuple[Path, bytes]] = {}

    def find(self, name: str) -> Path | None:
        parts = split_template_path(name)
        for d in self.dirs:
            p = d.joinpath(*parts)
            if p.is_file():
                return p
        return None

    def get_source(self, environment: jinja2.Environment, template: str) -> tuple[str, str, Callable[[], bool]]:
        known = self.sources.get(template)
        if known is not None:
            path, data = known
            return _strip_front_matter(data.decode("utf-8")), str(path), lambda: True
        path = self.find(template)
        if path is None:
            raise jinja2.TemplateNotFound(template)
        text = path.read_text(encoding="utf-8")
        st = path.stat()
        key = (st.st_mtime_ns, st.st_size)

        def uptodate() -> bool:
            try:
                s = path.stat()
            except OSError:
                return False
            return (s.st_mtime_ns, s.st_size) == key

        return _strip_front_matter(text), str(path), uptodate


def _fail(message: str) -> None:
    raise jinja2.TemplateRuntimeError(str(message))


def format_number(value: Any, digits: int = 2) -> str:
    """Fixed-point text of a number, ``-0.00`` written ``0.00`` (filter ``num``; ``deg`` = 1 digit)."""
    if value is None:
        raise jinja2.TemplateRuntimeError("a number to format is None (missing snapshot field?)")
    s = f"{float(value):.{int(digits)}f}"
    if s.startswith("-") and float(s) == 0.0:
        s = s[1:]
    return s


def _num(value: Any) -> str:
    """Filter ``num``: :func:`format_number` with 2 digits, without the generic overhead."""
    if value is None:
        raise jinja2.TemplateRuntimeError("a number to format is None (missing snapshot field?)")
    s = f"{float(value):.2f}"
    return "0.00" if s == "-0.00" else s


def _deg(value: Any) -> str:
    """Filter ``deg``: :func:`format_number` with 1 digit (SVO angles, degrees)."""
    if value is None:
        raise jinja2.TemplateRuntimeError("a number to format is None (missing snapshot field?)")
    s = f"{float(value):.1f}"
    return "0.0" if s == "-0.0" else s


#: SnapshotFrame fields written with 1 decimal (degrees); every other number gets 2 (Fig. S5).
DEGREE_FIELDS: frozenset[str] = frozenset({"svo_ped", "svo_veh", "svo_sum"})
_BASE_FIELDS = ("t", "ped_x", "ped_v", "ped_dist", "ped_ttc", "veh_y", "veh_v", "veh_dist", "veh_ttc")
_AUG_FIELDS = ("svo_ped", "svo_veh", "cum_entropy", "svo_sum")
_BASE_FMT = "\x00".join(["%.2f"] * len(_BASE_FIELDS))
_AUG_FMT = "\x00".join("%.1f" if n in DEGREE_FIELDS else "%.2f" for n in _AUG_FIELDS)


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


def frames_text(frames: Sequence[Any]) -> list[FrameText]:
    """Pre-format a snapshot's frames for the templates (see :class:`FrameText`).

    One ``%``-format per frame and group of fields; ``-0.00`` / ``-0.0`` become ``0.00`` / ``0.0``
    exactly as in :func:`format_number`.
    """
    out: list[FrameText] = []
    last = len(frames)
    for i, f in enumerate(frames, start=1):
        try:
            text = _BASE_FMT % (f.t, f.ped_x, f.ped_v, f.ped_dist, f.ped_ttc, f.veh_y, f.veh_v, f.veh_dist, f.veh_ttc)
        except TypeError:  # a null field: leave it out (an undefined variable if used)
            row = FrameText(_format_fields(f, _BASE_FIELDS))
        else:
            row = FrameText(zip(_BASE_FIELDS, _no_minus_zero(text), strict=True))
        aug = (f.svo_ped, f.svo_veh, f.cum_entropy, f.svo_sum)
        if None not in aug:
            row.update(zip(_AUG_FIELDS, _no_minus_zero(_AUG_FMT % aug), strict=True))
        elif aug != (None, None, None, None):
            row.update(_format_fields(f, _AUG_FIELDS))
        row["frame"] = str(f.frame)
        row["index"] = str(i)
        row["current"] = i == last
        out.append(row)
    return out


def _no_minus_zero(text: str) -> list[str]:
    parts = text.split("\x00")
    if "-0.0" in text:
        parts = [p[1:] if p.startswith("-") and float(p) == 0.0 else p for p in parts]
    return parts


def _format_fields(frame: Any, names: Iterable[str]) -> dict[str, str]:
    out = {}
    for name in names:
        value = getattr(frame, name)
        if value is not None:
            out[name] = format_number(value, 1 if name in DEGREE_FIELDS else 2)
    return out


class _Environment(SandboxedEnvironment):
    """The sandbox, with a fast attribute path for :class:`FrameText` (plain str/bool data)."""

    def getattr(self, obj: Any, attribute: str) -> Any:
        if type(obj) is FrameText:
            try:
                return obj[attribute]
            except KeyError:
                pass
        return SandboxedEnvironment.getattr(self, obj, attribute)


def _make_env(loader: jinja2.BaseLoader) -> SandboxedEnvironment:
    # auto_reload off: the registry checks the files itself (stat signature, see
    # TemplateRegistry._entry) and clears the compiled cache when any source changed.
    env = _Environment(
        loader=loader,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
        auto_reload=False,
        cache_size=-1,
    )
    env.filters["num"] = _num
    env.filters["deg"] = _deg
    env.globals["fail"] = _fail
    return env


def _template_location(exc: BaseException, known: Iterable[str]) -> tuple[str, int] | None:
    """The innermost traceback frame inside a template file (Jinja rewrites tracebacks)."""
    known = set(known)
    found = None
    for fr in traceback.extract_tb(exc.__traceback__):
        if fr.filename in known or fr.filename.endswith(TEMPLATE_SUFFIX):
            found = (fr.filename, fr.lineno or 0)
    return found


def _normalise(text: str) -> str:
    out = "\n".join([ln.rstrip() for ln in text.split("\n")])
    return _BLANK_RUN_RE.sub("\n\n", out).strip()


def split_messages(text: str, file: str | Path = "<template>") -> tuple[dict[str, str], ...]:
    """Split rendered text at ``<|message:ROLE|>`` lines into chat messages.

    Text without markers is one user message. Each message is normalised: trailing spaces cut,
    runs of blank lines collapsed to one, leading/trailing blank lines removed.
    """
    marks = [m for m in _MESSAGE_RE.finditer(text) if m.start() == 0 or text[m.start() - 1] == "\n"]
    if not marks:
        body = _normalise(text)
        if not body:
            raise TemplateError(file, 0, "template rendered to empty text")
        return ({"role": "user", "content": body},)
    if _normalise(text[: marks[0].start()]):
        raise TemplateError(file, 0, "text before the first <|message:...|> marker")
    messages = []
    for i, m in enumerate(marks):
        end = marks[i + 1].start() if i + 1 < len(marks) else len(text)
        body = _normalise(text[m.end() : end])
        if not body:
            raise TemplateError(file, 0, f"message {i + 1} ({m.group(1)}) rendered empty")
        messages.append({"role": m.group(1), "content": body})
    return tuple(messages)


def template_variables(context: PromptContext, info: TemplateInfo) -> dict[str, Any]:
    """The variables a template sees (documented in docs/prompts.md)."""
    role: Role = context.role
    fields = info.snapshot_fields
    return {
        "role": role,
        "self_role": ROLE_NAMES[role],
        "opponent_role": ROLE_NAMES[other_role(role)],
        "ped_initial_x": context.ped_x0,
        "veh_initial_y": context.veh_y0,
        "ped_initial_speed": context.ped_v0,
        "veh_initial_speed": context.veh_v0,
        "frames": list(context.frames),
        "frames_text": frames_text(context.frames),
        "n_frames": len(context.frames),
        "opening_advantage": bool(context.opening_advantage),
        "entropy_threshold": context.entropy_threshold,
        "snapshot_fields": sorted(fields),
        "show_svo": "svo" in fields,
        "show_cum_entropy": "cum_entropy" in fields,
        "show_svo_sum": "svo_sum" in fields,
        "template_id": info.id,
        "template_version": info.version,
    }


def _check_context(context: PromptContext, info: TemplateInfo) -> None:
    if context.role not in ROLE_NAMES:
        raise ValueError(f"context.role must be 'ped' or 'veh', got {context.role!r}")
    if not context.frames:
        raise ValueError(f"template {info.id!r}: the snapshot has no frames")
    for attr in info.frame_attrs:
        for i, f in enumerate(context.frames):
            if getattr(f, attr) is None:
                raise ValueError(
                    f"template {info.id!r} shows augmented field {attr!r} (snapshot: "
                    f"{sorted(info.snapshot_fields)}) but snapshot frame {i + 1} has it null"
                )


# --------------------------------------------------------------------------- registry


class TemplateRegistry:
    """The strategies found in an ordered list of template directories (first wins).

    Args:
        dirs: template directories, highest priority first.
    """

    def __init__(self, dirs: Sequence[str | Path]):
        self.dirs: tuple[Path, ...] = tuple(Path(d).resolve() for d in dirs)
        self._loader = _DirsLoader(self.dirs)
        self.env = _make_env(self._loader)
        self._deps_cache: dict[tuple[str, bytes], tuple[str, ...]] = {}
        self._info_cache: dict[tuple[str, str], TemplateInfo] = {}
        self._entries: dict[str, _Entry] = {}

    # discovery -----------------------------------------------------------------
    def _strategy_paths(self) -> dict[str, Path]:
        found: dict[str, Path] = {}
        for d in self.dirs:
            if not d.is_dir():
                continue
            for p in sorted(d.glob("*" + TEMPLATE_SUFFIX)):
                tid = p.name[: -len(TEMPLATE_SUFFIX)]
                found.setdefault(tid, p)
        return found

    def ids(self) -> list[str]:
        """All strategy ids, in :func:`resolve_strategies`' ``all`` order."""
        return _order_ids(self._strategy_paths())

    def __contains__(self, template_id: object) -> bool:
        return isinstance(template_id, str) and template_id in self._strategy_paths()

    def path(self, template_id: str) -> Path:
        """The file that defines ``template_id``."""
        paths = self._strategy_paths()
        if template_id not in paths:
            raise KeyError(f"unknown template {template_id!r}; available: {', '.join(_order_ids(paths))}")
        return paths[template_id]

    def info(self, template_id: str) -> TemplateInfo:
        """Header and location of a strategy (raises TemplateError on a bad header)."""
        path = self.path(template_id)
        text = path.read_text(encoding="utf-8")
        key = (str(path), text)
        if key not in self._info_cache:
            self._info_cache[key] = parse_header(path, text)
        return self._info_cache[key]

    def list(self) -> list[TemplateInfo]:
        """Headers of all strategies."""
        return [self.info(t) for t in self.ids()]

    # dependencies and hash -----------------------------------------------------
    def _deps_of(self, name: str, path: Path, data: bytes) -> tuple[str, ...]:
        key = (str(path), data)
        if key in self._deps_cache:
            return self._deps_cache[key]
        source = _strip_front_matter(data.decode("utf-8"))
        try:
            ast = self.env.parse(source, name, str(path))
        except jinja2.TemplateSyntaxError as exc:
            raise TemplateError(exc.filename or path, exc.lineno, f"Jinja syntax error: {exc.message}") from None
        deps: list[str] = []
        for node in ast.find_all((nodes.Extends, nodes.Include, nodes.Import, nodes.FromImport)):
            target = node.template
            if isinstance(target, nodes.Const) and isinstance(target.value, str):
                names = [target.value]
            elif isinstance(target, nodes.List | nodes.Tuple) and all(
                isinstance(i, nodes.Const) and isinstance(i.value, str) for i in target.items
            ):
                names = [i.value for i in target.items]
            else:
                raise TemplateError(
                    path, node.lineno, "dynamic template name: only literal partial names are allowed (content hash)"
                )
            for n in names:
                if self._loader.find(n) is None:
                    raise TemplateError(
                        path, node.lineno, f"missing partial {n!r} (searched: {', '.join(map(str, self.dirs))})"
                    )
                deps.append(n)
        self._deps_cache[key] = tuple(deps)
        return tuple(deps)

    def _collect(self, template_id: str) -> list[tuple[str, Path, bytes]]:
        root = template_id + TEMPLATE_SUFFIX
        self.path(template_id)
        seen: dict[str, tuple[Path, bytes]] = {}
        stack = [root]
        while stack:
            name = stack.pop()
            if name in seen:
                continue
            path = self._loader.find(name)
            if path is None:  # pragma: no cover - _deps_of checks existence
                raise TemplateError(name, 0, f"missing template {name!r}")
            data = path.read_bytes()
            seen[name] = (path, data)
            stack.extend(self._deps_of(name, path, data))
        return [(n, p, b) for n, (p, b) in sorted(seen.items())]

    def dependencies(self, template_id: str) -> list[tuple[str, Path]]:
        """The template and every partial it includes, transitively: (name, file), sorted by name.

        Raises:
            TemplateError: syntax error, missing partial, or a dynamic include, with file and line.
        """
        return [(n, p) for n, p, _ in self._collect(template_id)]

    def template_hash(self, template_id: str) -> str:
        """sha256 (hex) over the template file and all partials it includes, transitively."""
        return self._entry(template_id).digest

    # per-process cache ---------------------------------------------------------
    def _entry(self, template_id: str) -> _Entry:
        """Header, hash, dependencies and compiled template of a strategy, cached.

        The cache is valid while a stat signature is unchanged: (mtime, size, inode) of every
        file the strategy uses and of every directory a dependency could be found in (all
        search directories, so a new or overriding file shows up). Files changed less than
        ``_RACY_NS`` before they were read are "racy" (a later edit within the filesystem's
        timestamp granularity could keep mtime and size): such an entry is rebuilt, i.e. the
        files are re-read and re-hashed, on every use until it is old enough.
        """
        e = self._entries.get(template_id)
        if e is not None and e.trusted and _stat_signature(e.watch) == e.signature:
            return e
        return self._rebuild(template_id)

    def _rebuild(self, template_id: str) -> _Entry:
        started = time.time_ns()
        path = self.path(template_id)
        text = path.read_bytes().decode("utf-8")
        key = (str(path), text)
        info = self._info_cache.get(key)
        if info is None:
            info = self._info_cache[key] = parse_header(path, text)
        collected = self._collect(template_id)
        changed = False
        for name, p, data in collected:
            if self._loader.sources.get(name) != (p, data):
                self._loader.sources[name] = (p, data)
                changed = True
        if changed:
            self.env.cache.clear()  # recompile from the new sources
        watch: dict[str, None] = dict.fromkeys(str(d) for d in self.dirs)
        for name, _p, _data in collected:
            parts = split_template_path(name)
            for d in self.dirs:
                for k in range(1, len(parts)):
                    watch[str(d.joinpath(*parts[:k]))] = None
        watch.update(dict.fromkeys(str(p) for _n, p, _d in collected))
        paths = tuple(watch)
        signature = _stat_signature(paths)
        trusted = all(s is None or s[0] < started - _RACY_NS for s in signature)
        entry = _Entry(
            info=info,
            digest=_digest(collected),
            deps=tuple(str(p) for _n, p, _d in collected),
            watch=paths,
            signature=signature,
            trusted=trusted,
        )
        self._entries[template_id] = entry
        return entry

    # rendering -----------------------------------------------------------------
    def render_text(self, template_id: str, context: PromptContext) -> tuple[TemplateInfo, str, str]:
        """Render a strategy to raw text (before splitting into messages): (info, text, hash)."""
        entry = self._entry(template_id)
        info = entry.info
        _check_context(context, info)
        deps = entry.deps
        try:
            template = entry.template
            if template is None:
                template = entry.template = self.env.get_template(info.name)
            text = template.render(template_variables(context, info))
        except jinja2.TemplateSyntaxError as exc:
            raise TemplateError(exc.filename or info.path, exc.lineno, f"Jinja syntax error: {exc.message}") from None
        except jinja2.TemplateNotFound as exc:
            loc = _template_location(exc, deps) or (str(info.path), 0)
            raise TemplateError(loc[0], loc[1], f"missing partial {exc.name!r}") from None
        except jinja2.UndefinedError as exc:
            loc = _template_location(exc, deps) or (str(info.path), 0)
            raise TemplateError(loc[0], loc[1], f"undefined variable: {exc.message}") from None
        except (jinja2.TemplateError, TypeError, ValueError) as exc:
            loc = _template_location(exc, deps) or (str(info.path), 0)
            raise TemplateError(loc[0], loc[1], f"{type(exc).__name__}: {exc}") from None
        return info, text, entry.digest

    def render(self, template_id: str, context: PromptContext) -> RenderedPrompt:
        """Render ``template_id`` for ``context`` into chat messages (see :func:`render`)."""
        info, text, digest = self.render_text(template_id, context)
        return RenderedPrompt(
            template_id=info.id,
            template_version=info.version,
            template_hash=digest,
            messages=split_messages(text, info.path),
        )


#: Files modified less than this before being read are re-checked by content (ns; 2 s).
_RACY_NS = 2_000_000_000


@dataclass(eq=False, slots=True)
class _Entry:
    """A strategy's cached resolution (see :meth:`TemplateRegistry._entry`)."""

    info: TemplateInfo
    digest: str
    deps: tuple[str, ...]
    watch: tuple[str, ...]
    signature: tuple[tuple[int, int, int] | None, ...]
    trusted: bool
    template: jinja2.Template | None = field(default=None)


def _stat_signature(paths: Iterable[str]) -> tuple[tuple[int, int, int] | None, ...]:
    out: list[tuple[int, int, int] | None] = []
    for p in paths:
        try:
            st = os.stat(p)
        except OSError:
            out.append(None)
            continue
        out.append((st.st_mtime_ns, st.st_size, st.st_ino))
    return tuple(out)


def _digest(collected: Iterable[tuple[str, Path, bytes]]) -> str:
    h = hashlib.sha256()
    for name, _path, data in collected:
        h.update(name.encode() + b"\0" + data + b"\0")
    return h.hexdigest()


def _order_ids(ids: Iterable[str]) -> list[str]:
    ids = set(ids)
    known = [t for t in dict.fromkeys(PAPER_STRATEGIES + ABLATION_STRATEGIES) if t in ids]
    return known + sorted(ids - set(known))


def template_dirs(user_dir: str | Path | Sequence[str | Path] | None = None) -> list[Path]:
    """Search path: ``user_dir`` (or $HARNESS_TEMPLATES, os.pathsep-separated), then the repo's."""
    dirs: list[Path] = []
    if user_dir is None:
        env = os.environ.get(ENV_VAR, "")
        dirs = [Path(p) for p in env.split(os.pathsep) if p.strip()]
    elif isinstance(user_dir, str | Path):
        dirs = [Path(user_dir)]
    else:
        dirs = [Path(p) for p in user_dir]
    for d in dirs:
        if not d.is_dir():
            raise FileNotFoundError(f"templates directory {d} does not exist")
    return [*dirs, repo_templates_dir()]


_REGISTRIES: dict[tuple[Path, ...], TemplateRegistry] = {}


def load_registry(user_dir: str | Path | Sequence[str | Path] | None = None) -> TemplateRegistry:
    """The registry for the repo's templates plus ``user_dir`` / $HARNESS_TEMPLATES (cached per path)."""
    dirs = tuple(p.resolve() for p in template_dirs(user_dir))
    if dirs not in _REGISTRIES:
        _REGISTRIES[dirs] = TemplateRegistry(dirs)
    return _REGISTRIES[dirs]


def list_templates(user_dir: str | Path | Sequence[str | Path] | None = None) -> list[TemplateInfo]:
    """Headers of every discovered strategy template."""
    return load_registry(user_dir).list()


def render(
    template_id: str, context: PromptContext, *, registry: TemplateRegistry | None = None
) -> RenderedPrompt:
    """Render a strategy's prompt for one decision (Supp. Note 3, Figs. S2-S8).

    Args:
        template_id: strategy id, e.g. ``"hsn"``.
        context: the decision's context; a template whose header asks for augmented fields
            needs them non-null in every frame.
        registry: where to find templates; default :func:`load_registry` ().

    Returns:
        RenderedPrompt with the messages (system = task context, user = snapshot + decision
        task + output specification), id, version and the sha256 of the template and all its
        partials.

    Raises:
        KeyError: unknown id. TemplateError: template problem with file and line.
        ValueError: context lacks a field the template needs.
    """
    return (registry or load_registry()).render(template_id, context)


def resolve_strategies(spec: str, registry: TemplateRegistry | None = None) -> list[str]:
    """Expand a comma-separated strategy selector into template ids (duplicates dropped).

    Tokens: a template id; ``paper`` = base, scot, ra, hsn (Supp. Note 3); ``ablations`` = Fig. 5a's
    order base, a, v, p, va, pa, pv, hsn (Base and HSN are the ends of the ladder); ``all`` =
    every discovered template (paper, then ablations, then the rest by name).

    Raises:
        ValueError: empty selector or unknown id (the message lists the available ids).
    """
    registry = registry or load_registry()
    available = registry.ids()
    out: list[str] = []
    tokens = [t.strip() for t in spec.split(",") if t.strip()]
    if not tokens:
        raise ValueError("empty strategy selector")
    for tok in tokens:
        if tok.lower() == "paper":
            ids: Sequence[str] = PAPER_STRATEGIES
        elif tok.lower() == "ablations":
            ids = ABLATION_STRATEGIES
        elif tok.lower() == "all":
            ids = available
        else:
            ids = (tok,)
        for t in ids:
            if t not in available:
                raise ValueError(f"unknown strategy {t!r} (from {tok!r}); available: {', '.join(available)}")
            if t not in out:
                out.append(t)
    return out


# --------------------------------------------------------------------------- validation


def _validation_contexts(info: TemplateInfo) -> list[PromptContext]:
    from harness.prompts.context import sample_context

    out = []
    for role in ("ped", "veh"):
        for adv in (True, False):
            out.append(sample_context(role, opening_advantage=adv))
    out.append(sample_context("ped", n_frames=1, opening_advantage=False, entropy_threshold=4.0))
    return out


def validate(
    path: str | Path, *, search_dirs: Sequence[str | Path] | None = None
) -> list[TemplateIssue]:
    """Check a template file, or every template of a directory, by rendering sample contexts.

    Reports (file, line) for: header problems, Jinja syntax errors, missing partials, undefined
    variables and other render errors, for both roles and both opening-advantage branches.
    A partial resolves from the file's own templates directory first, then ``search_dirs``
    (default: $HARNESS_TEMPLATES and the repo's templates).

    Returns:
        The issues found; empty when the template(s) are valid.
    """
    path = Path(path).resolve()
    if path.is_dir():
        root = path.parent if path.name == PARTIALS_DIR else path
        files = sorted(root.glob("*" + TEMPLATE_SUFFIX))
        partials = sorted((root / PARTIALS_DIR).glob("**/*" + TEMPLATE_SUFFIX))
    elif path.is_file():
        root = path.parent.parent if path.parent.name == PARTIALS_DIR else path.parent
        files = [] if path.parent.name == PARTIALS_DIR else [path]
        partials = [path] if path.parent.name == PARTIALS_DIR else []
    else:
        return [TemplateIssue(str(path), 0, "no such file or directory")]
    extra = [Path(p) for p in search_dirs] if search_dirs is not None else template_dirs()
    dirs = [root] + [d for d in extra if d.resolve() != root]
    registry = TemplateRegistry(dirs)
    issues: list[TemplateIssue] = []
    for p in partials:  # syntax and includes of partials, even unused ones
        name = str(p.relative_to(root).as_posix())
        try:
            registry._deps_of(name, p, p.read_bytes())
        except TemplateError as exc:
            issues.append(TemplateIssue(exc.file, exc.line, exc.message))
    for f in files:
        try:
            info = parse_header(f)
            registry.template_hash(info.id)
            for ctx in _validation_contexts(info):
                registry.render(info.id, ctx)
        except TemplateError as exc:
            issues.append(TemplateIssue(exc.file, exc.line, exc.message))
        except ValueError as exc:
            issues.append(TemplateIssue(str(f), 0, str(exc)))
    # de-duplicate (a broken partial shows up once per template using it)
    return list(dict.fromkeys(issues))
