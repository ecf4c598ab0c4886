"""The strategies of an ordered list of template directories, with a per-process cache.

A strategy is one file ``<id>.md.j2`` at the top of a templates directory; shared text lives in
``partials/``. Directories are searched in priority order (user directories first, the
repository's ``prompt_templates/`` last), for strategies and partials alike. The registry
resolves a strategy's header, its partials (transitively), its content hash and its compiled
template, caches them per process and renders it (docs/prompts.md "Rendering speed and caching").
Every template problem is a :class:`~harness.prompts.errors.TemplateError`.
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import jinja2
from jinja2 import nodes

from harness.paths import repo_root
from harness.prompts.environment import BoundedEnvironment, RenderLimits, as_template_error
from harness.prompts.errors import TemplateError, UnknownTemplateError
from harness.prompts.header import TEMPLATE_SUFFIX, TemplateInfo, parse_header, strip_front_matter
from harness.prompts.loader import DirsLoader, UnsafeName, read_source
from harness.prompts.rendering import check_context, split_messages, template_variables
from harness.prompts.strategies import order_ids
from harness.types import PromptContext, RenderedPrompt

#: Environment variable naming user template directories (os.pathsep-separated).
ENV_VAR = "HARNESS_TEMPLATES"
#: Files modified less than this before being read are re-checked by content (ns; 2 s).
_RACY_NS = 2_000_000_000
_INCLUDES = (nodes.Extends, nodes.Include, nodes.Import, nodes.FromImport)


def repo_templates_dir() -> Path:
    """The repository's ``prompt_templates/`` directory."""
    return repo_root() / "prompt_templates"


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


class TemplateRegistry:
    """The strategies found in an ordered list of template directories (first wins).

    Args:
        dirs: template directories, highest priority first.
        limits: render limits (default :class:`RenderLimits` ()).
    """

    def __init__(self, dirs: Sequence[str | Path], limits: RenderLimits | None = None):
        self.dirs: tuple[Path, ...] = tuple(Path(d).resolve() for d in dirs)
        self._loader = DirsLoader(self.dirs)
        self.env = BoundedEnvironment(self._loader, limits)
        self._deps_cache: dict[tuple[str, bytes], tuple[tuple[str, int], ...]] = {}
        self._info_cache: dict[tuple[str, bytes], TemplateInfo] = {}
        self._entries: dict[str, _Entry] = {}

    # discovery -----------------------------------------------------------------
    def _strategy_paths(self) -> dict[str, tuple[Path, Path]]:
        found: dict[str, tuple[Path, Path]] = {}
        for d in self.dirs:
            if not d.is_dir():
                continue
            for p in sorted(d.glob("*" + TEMPLATE_SUFFIX)):
                if p.is_file() or p.is_symlink():
                    found.setdefault(p.name[: -len(TEMPLATE_SUFFIX)], (p, d))
        return found

    def ids(self) -> list[str]:
        """All strategy ids, in :func:`~harness.prompts.selectors.resolve_strategies`' ``all`` order."""
        return order_ids(self._strategy_paths())

    def __contains__(self, template_id: object) -> bool:
        return isinstance(template_id, str) and template_id in self._strategy_paths()

    def path(self, template_id: str) -> Path:
        """The file that defines ``template_id`` (UnknownTemplateError if none)."""
        return self._locate(template_id)[0]

    def _locate(self, template_id: str) -> tuple[Path, Path]:
        paths = self._strategy_paths()
        if template_id not in paths:
            raise UnknownTemplateError(template_id, order_ids(paths))
        return paths[template_id]

    def _read_strategy(self, template_id: str) -> tuple[Path, bytes]:
        path, directory = self._locate(template_id)
        return path, read_source(path, directory)

    def info(self, template_id: str) -> TemplateInfo:
        """Header and location of a strategy.

        Raises:
            UnknownTemplateError: no such id. TemplateError: unreadable file or bad header.
        """
        path, data = self._read_strategy(template_id)
        return self._header(path, data)

    def _header(self, path: Path, data: bytes) -> TemplateInfo:
        key = (str(path), data)
        if key not in self._info_cache:
            self._info_cache[key] = parse_header(path, data.decode("utf-8"))
        return self._info_cache[key]

    def list(self) -> list[TemplateInfo]:
        """Headers of all strategies (the first bad one raises; ``templates list`` asks one by one)."""
        return [self.info(t) for t in self.ids()]

    # dependencies and hash -----------------------------------------------------
    def partial_dependencies(self, name: str, path: Path, data: bytes) -> tuple[tuple[str, int], ...]:
        """(partial name, line) of every include / extends / import of a template file.

        Raises:
            TemplateError: syntax error, dynamic or unsafe name, or missing partial, with file and line.
        """
        key = (str(path), data)
        if key in self._deps_cache:
            return self._deps_cache[key]
        source = strip_front_matter(data.decode("utf-8"))
        try:
            ast = self.env.parse(source, name, str(path))
        except (jinja2.TemplateSyntaxError, RecursionError) as exc:
            raise as_template_error(exc, str(path), (str(path),)) from None
        deps: list[tuple[str, int]] = []
        for node in ast.find_all(_INCLUDES):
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
                try:
                    found = self._loader.find(n)
                except UnsafeName as exc:
                    raise TemplateError(path, node.lineno, str(exc)) from None
                if found is None:
                    raise TemplateError(
                        path, node.lineno, f"missing partial {n!r} (searched: {', '.join(map(str, self.dirs))})"
                    )
                deps.append((n, node.lineno))
        self._deps_cache[key] = tuple(deps)
        return self._deps_cache[key]

    def _collect(self, template_id: str, path: Path, data: bytes) -> list[tuple[str, Path, bytes]]:
        """The strategy file and its partials, transitively, sorted by name; include cycles refused."""
        root = template_id + TEMPLATE_SUFFIX
        seen: dict[str, tuple[Path, bytes]] = {root: (path, data)}
        done: set[str] = set()
        # depth-first, so that the chain of includes is known when one closes a cycle
        stack: list[tuple[str, Iterable[tuple[str, int]]]] = [(root, iter(self.partial_dependencies(root, path, data)))]
        while stack:
            name, children = stack[-1]
            child = next(children, None)
            if child is None:
                done.add(name)
                stack.pop()
                continue
            dep, line = child
            if dep in done:
                continue
            chain = [n for n, _ in stack]
            if dep in chain:
                cycle = " -> ".join([*chain[chain.index(dep) :], dep])
                raise TemplateError(seen[name][0], line, f"include cycle: {cycle}")
            found = self._loader.read(dep)
            if found is None:  # pragma: no cover - partial_dependencies checked it exists
                raise TemplateError(seen[name][0], line, f"missing partial {dep!r}")
            seen[dep] = found
            stack.append((dep, iter(self.partial_dependencies(dep, *found))))
        return [(n, p, b) for n, (p, b) in sorted(seen.items())]

    def dependencies(self, template_id: str) -> list[tuple[str, Path]]:
        """The template and every partial it includes, transitively: (name, file), sorted by name.

        Raises:
            TemplateError: unreadable file, syntax error, missing or unsafe partial, a dynamic
                include or an include cycle, with file and line.
        """
        return [(n, p) for n, p, _ in self._collect(template_id, *self._read_strategy(template_id))]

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
        path, data = self._read_strategy(template_id)
        info = self._header(path, data)
        collected = self._collect(template_id, path, data)
        changed = False
        for name, p, b in collected:
            if self._loader.sources.get(name) != (p, b):
                self._loader.sources[name] = (p, b)
                changed = True
        if changed:
            self.env.cache.clear()  # recompile from the new sources
        watch: dict[str, None] = dict.fromkeys(str(d) for d in self.dirs)
        for name, _p, _b in collected:
            parts = name.split("/")
            for d in self.dirs:
                for k in range(1, len(parts)):
                    watch[str(d.joinpath(*parts[:k]))] = None
        watch.update(dict.fromkeys(str(p) for _n, p, _b in collected))
        paths = tuple(watch)
        signature = _stat_signature(paths)
        trusted = all(s is None or s[0] < started - _RACY_NS for s in signature)
        entry = _Entry(
            info=info,
            digest=_digest(collected),
            deps=tuple(str(p) for _n, p, _b in collected),
            watch=paths,
            signature=signature,
            trusted=trusted,
        )
        self._entries[template_id] = entry
        return entry

    # rendering -----------------------------------------------------------------
    def render_text(self, template_id: str, context: PromptContext) -> tuple[TemplateInfo, str, str]:
        """Render a strategy to raw text (before splitting into messages): (info, text, hash).

        Raises:
            TemplateError: any template problem, with file and line. ValueError: the context
                lacks a field the template shows.
        """
        entry = self._entry(template_id)
        info = entry.info
        check_context(context, info)
        try:
            template = entry.template
            if template is None:
                template = entry.template = self.env.get_template(info.name)
            text = self.env.render(template, template_variables(context, info))
        except Exception as exc:  # a user template can raise anything: always a TemplateError
            raise as_template_error(exc, str(info.path), entry.deps) from exc
        return info, text, entry.digest

    def render(self, template_id: str, context: PromptContext) -> RenderedPrompt:
        """Render ``template_id`` for ``context`` into chat messages (see :func:`harness.prompts.render`)."""
        info, text, digest = self.render_text(template_id, context)
        return RenderedPrompt(
            template_id=info.id,
            template_version=info.version,
            template_hash=digest,
            messages=split_messages(text, info.path),
        )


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


def template_dirs(user_dir: str | Path | Sequence[str | Path] | None = None) -> list[Path]:
    """Search path: ``user_dir`` (or $HARNESS_TEMPLATES, os.pathsep-separated), then the repo's.

    Raises:
        FileNotFoundError: a user directory does not exist.
    """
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
