"""The field checks of the model registry (:mod:`.registry`): litellm ids, URLs, headers, params.

Each raises :class:`ValueError` with the problem in a few words; pydantic's validators turn it
into the registry's one-line refusal naming the file, the line and the field.
"""

from __future__ import annotations

import difflib
import math
import urllib.parse
from typing import Any

#: Characters a header value may not hold (RFC 9110 5.5: no CR, LF, NUL or other control
#: character but horizontal tab): the HTTP clients refuse them before sending.
_FORBIDDEN = frozenset(chr(c) for c in range(32) if c != 9) | {chr(127)}


def header_value_problem(value: str) -> str | None:
    """What is wrong with a header value (``None``: nothing); never quotes the value."""
    bad = sorted({f"U+{ord(c):04X}" for c in value if c in _FORBIDDEN})
    if bad:
        return f"holds the control character(s) {', '.join(bad)}"
    return None


def header_fingerprint(h: Any) -> str | None:
    """A header's value as a hash (the first 16 hex digits of its SHA-256), never the value:
    a literal's, or ``prefix + $env + suffix`` read now; ``None`` for an unset variable."""
    import hashlib
    import os

    if isinstance(h, str):
        value = h
    else:
        env = os.environ.get(h.env)
        if not env:
            return None
        value = h.prefix + env + h.suffix
    return hashlib.sha256(value.encode("utf-8", "surrogatepass")).hexdigest()[:16]


def check_header_value(name: str, value: str) -> None:
    """Raise ValueError when a header value cannot be sent (names the header, not the value)."""
    problem = header_value_problem(value)
    if problem is not None:
        raise ValueError(f"header {name}: the value {problem}")


def provider_model(v: str) -> str:
    if "/" not in v or v.startswith("/") or any(c.isspace() for c in v):
        raise ValueError("must be '<provider>/<model>' (e.g. 'openai/gpt-5.4-mini')")
    return v


def check_url(v: str | None) -> str | None:
    if v is None:
        return v
    u = urllib.parse.urlsplit(v)
    try:
        port = u.port
    except ValueError:
        port = -1
    if (u.scheme not in ("http", "https") or not u.hostname or any(c.isspace() for c in v)
            or port == -1):
        raise ValueError(f"must be an http(s) URL such as 'http://127.0.0.1:8000/v1', not {v!r}")
    if u.username or u.password:
        raise ValueError("must not hold credentials; use api_key_env or headers")
    return v


def check_header_names(v: dict[str, Any]) -> dict[str, Any]:
    """Header names are ASCII tokens; literal values (and an env value's prefix and suffix)
    can be sent."""
    for k, h in v.items():
        if not k or any(c.isspace() or c == ":" or c in _FORBIDDEN for c in k) or not k.isascii():
            raise ValueError(f"invalid header name {k!r}")
        parts = [h] if isinstance(h, str) else [getattr(h, "prefix", ""), getattr(h, "suffix", "")]
        for part in parts:
            check_header_value(k, part)
    return v


def check_json(v: Any, where: str, depth: int = 0) -> None:
    """Params must be plain JSON with finite numbers (they are hashed into the request key)."""
    if depth > 20:
        raise ValueError(f"{where}: nested too deeply")
    if isinstance(v, dict):
        for k, x in v.items():
            if not isinstance(k, str):
                raise ValueError(f"{where}: key {k!r} is not a string")
            check_json(x, f"{where}.{k}", depth + 1)
    elif isinstance(v, list):
        for i, x in enumerate(v):
            check_json(x, f"{where}[{i}]", depth + 1)
    elif isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"{where}: {v} is not a finite number")
    elif v is not None and not isinstance(v, str | int | bool):
        raise ValueError(f"{where}: {type(v).__name__} is not a JSON value")


def error_location(err: dict[str, Any], data: Any) -> str:
    """Human-readable location of a pydantic error: ``models[2] (gpt-5.4-mini).concurrency``."""
    parts: list[str] = []
    node = data
    for i, p in enumerate(err.get("loc", ())):
        if isinstance(p, int):
            label = f"[{p}]"
            try:
                node = node[p]
                if i == 1 and isinstance(node, dict) and "name" in node:
                    label += f" ({node['name']})"
            except (IndexError, KeyError, TypeError):
                node = None
            parts.append(label)
        else:
            node = node.get(p) if isinstance(node, dict) else None
            parts.append(("." if parts else "") + str(p))
    return "".join(parts) or "<root>"


def suggest(name: str, known: list[str]) -> str:
    """``" (did you mean 'x'?)"`` for the closest known names, or ``""``."""
    folded = {k.casefold(): k for k in known}
    close = difflib.get_close_matches(name.casefold(), list(folded), n=3, cutoff=0.6)
    if not close:
        return ""
    return " (did you mean " + " or ".join(repr(folded[c]) for c in close) + "?)"
