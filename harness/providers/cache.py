"""Request keys and the on-disk response cache (diskcache).

The key of a request is the sha256 of a canonical JSON of everything that determines the answer:
the litellm model id, the api_base, the messages, the request parameters and the prompt
template's hash. Only successful answers are stored; errors never are. No key or header is part
of a key, and cached values are scrubbed of secrets by the client before they are stored. Old
records without ``finish_reason`` / ``tool_call`` read as ``None`` / ``False``.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

#: Environment variable overriding the cache directory.
CACHE_ENV = "HARNESS_CACHE_DIR"


def request_key(litellm_model: str, api_base: str | None, messages: Sequence[Mapping[str, Any]],
                params: Mapping[str, Any], template_hash: str) -> str:
    """sha256 (hex) of the canonical JSON of a request."""
    blob = json.dumps(
        {"model": litellm_model, "api_base": api_base, "messages": list(messages),
         "params": dict(params), "template_hash": template_hash},
        sort_keys=True, separators=(",", ":"), ensure_ascii=False, default=str,
    )
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


def default_cache_dir() -> Path:
    """``$HARNESS_CACHE_DIR``, else platformdirs' user cache dir for ``harness`` / responses."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    from platformdirs import user_cache_dir

    return Path(user_cache_dir("harness")) / "responses"


class ResponseCache:
    """A thin wrapper over ``diskcache.Cache`` storing answer records by request key."""

    def __init__(self, directory: str | os.PathLike[str] | None = None) -> None:
        import diskcache

        self.directory = Path(directory) if directory is not None else default_cache_dir()
        self.directory.mkdir(parents=True, exist_ok=True)
        self._cache = diskcache.Cache(str(self.directory))

    def get(self, key: str) -> dict[str, Any] | None:
        """The stored record of ``key`` or ``None``."""
        v = self._cache.get(key)
        return v if isinstance(v, dict) else None

    def set(self, key: str, record: Mapping[str, Any]) -> None:
        """Store a successful answer record."""
        self._cache.set(key, dict(record))

    def __contains__(self, key: str) -> bool:
        return key in self._cache

    def __len__(self) -> int:
        return len(self._cache)

    def clear(self) -> None:
        self._cache.clear()

    def close(self) -> None:
        self._cache.close()
