"""A bounded YAML reader for the model registry: hostile files are refused, never hang.

- only regular files of at most :data:`MAX_BYTES`; UTF-8 (a BOM is accepted);
- PyYAML's *safe* loader (no Python objects);
- aliases are allowed (``<<: *defaults`` is handy in a registry) but the document's size with
  every alias expanded is capped at :data:`MAX_NODES` nodes, so a "billion laughs" alias bomb is
  refused in microseconds instead of expanding (or being validated) for hours; a recursive alias
  and nesting deeper than :data:`MAX_DEPTH` are refused too;
- every refusal is a :class:`~harness.providers.errors.RegistryError` of one line naming the
  file (and the line when YAML knows it).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from harness.providers.errors import RegistryError

MAX_BYTES = 1 << 20
MAX_NODES = 100_000
MAX_DEPTH = 64


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _read_text(p: Path) -> str:
    try:
        if not p.is_file():
            what = "does not exist" if not p.exists() else "is not a regular file"
            raise RegistryError(f"{p}: cannot read model registry: {what}")
        size = p.stat().st_size
        if size > MAX_BYTES:
            raise RegistryError(f"{p}: model registry too large ({size} bytes; at most {MAX_BYTES})")
        raw = p.read_bytes()
    except OSError as exc:
        raise RegistryError(f"{p}: cannot read model registry: {exc.strerror or exc}") from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise RegistryError(f"{p}:{line}: not a UTF-8 text file (byte 0x{raw[exc.start]:02x} at "
                            f"offset {exc.start}); a model registry is YAML text") from None


def _expanded_size(node: yaml.Node, p: Path) -> int:
    """Nodes of the document with every alias expanded (memoised per node; capped)."""
    sizes: dict[int, int] = {}
    active: set[int] = set()

    def size(n: yaml.Node, depth: int) -> int:
        k = id(n)
        if k in sizes:
            return sizes[k]
        if k in active:
            raise RegistryError(f"{p}:{n.start_mark.line + 1}: recursive YAML alias")
        if depth > MAX_DEPTH:
            raise RegistryError(f"{p}:{n.start_mark.line + 1}: YAML nested deeper than {MAX_DEPTH} levels")
        active.add(k)
        total = 1
        if isinstance(n, yaml.SequenceNode):
            for c in n.value:
                total += size(c, depth + 1)
                if total > MAX_NODES:
                    break
        elif isinstance(n, yaml.MappingNode):
            for kn, vn in n.value:
                total += size(kn, depth + 1) + size(vn, depth + 1)
                if total > MAX_NODES:
                    break
        active.discard(k)
        if total > MAX_NODES:
            raise RegistryError(f"{p}: YAML document expands to more than {MAX_NODES} nodes "
                                "(an alias bomb?); refused")
        sizes[k] = total
        return total

    return size(node, 0)


def _line_finder(root: yaml.Node | None) -> Callable[[Sequence[Any]], int | None]:
    """``loc -> 1-based line`` of the deepest node a pydantic error location reaches."""

    def find(loc: Sequence[Any]) -> int | None:
        node = root
        if node is None:
            return None
        line = node.start_mark.line + 1
        parts = list(loc)
        if isinstance(node, yaml.SequenceNode) and parts and parts[0] == "models":
            parts = parts[1:]  # the document was the list itself
        for part in parts:
            nxt = None
            if isinstance(node, yaml.MappingNode) and isinstance(part, str):
                for kn, vn in node.value:
                    if getattr(kn, "value", None) == part:
                        nxt = vn
                        break
                if nxt is None:  # an unknown field: point at the mapping itself
                    break
            elif isinstance(node, yaml.SequenceNode) and isinstance(part, int):
                if 0 <= part < len(node.value):
                    nxt = node.value[part]
            if nxt is None:
                break
            node = nxt
            line = node.start_mark.line + 1
        return line

    return find


def load_yaml(p: Path) -> tuple[Any, Callable[[Sequence[Any]], int | None]]:
    """Parse the registry file ``p``; returns the document and a ``loc -> line`` function.

    Raises:
        RegistryError: one line naming the file (and line) for any unreadable or hostile input.
    """
    text = _read_text(p)
    try:
        loader = yaml.SafeLoader(text)
    except yaml.YAMLError as exc:  # a control character: the reader checks the text at once
        pos = getattr(exc, "position", None)
        where = f":{text[:pos].count(chr(10)) + 1}" if isinstance(pos, int) else ""
        raise RegistryError(f"{p}{where}: invalid YAML: {_one_line(exc)}") from None
    try:
        try:
            node = loader.get_single_node()
        except yaml.MarkedYAMLError as exc:
            mark = exc.problem_mark or exc.context_mark
            where = f":{mark.line + 1}" if mark is not None else ""
            raise RegistryError(f"{p}{where}: invalid YAML: {_one_line(exc.problem or exc)}") from None
        except yaml.YAMLError as exc:
            raise RegistryError(f"{p}: invalid YAML: {_one_line(exc)}") from None
        except RecursionError:
            raise RegistryError(f"{p}: YAML nested too deeply") from None
        if node is None:
            raise RegistryError(f"{p}: empty model registry (expected a mapping with a 'models' list)")
        _expanded_size(node, p)
        try:
            data = loader.construct_document(node)
        except yaml.MarkedYAMLError as exc:
            mark = exc.problem_mark or exc.context_mark
            where = f":{mark.line + 1}" if mark is not None else ""
            raise RegistryError(f"{p}{where}: invalid YAML: {_one_line(exc.problem or exc)}") from None
        except (yaml.YAMLError, ValueError, TypeError, OverflowError, RecursionError) as exc:
            raise RegistryError(f"{p}: invalid YAML value: {_one_line(exc)}") from None
    finally:
        loader.dispose()
    return data, _line_finder(node)
