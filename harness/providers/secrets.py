"""Secrets: the values to hide, and masking them, whole or in part, in every text we write.

A *secret* is an API key or a header value resolved from the environment. :func:`scrub` masks

- every substring of at least :data:`MIN_PARTIAL` (6) characters of a registered secret, so a
  provider's 401 that echoes the first characters of the key (``sk-PLANT********9c1e``) is
  masked too (secrets of 4-5 characters are masked whole; shorter ones are not secrets);
- known key shapes whoever they belong to (OpenAI / Anthropic / DeepSeek ``sk-...``, Google
  ``AIza...``, ``Bearer <token>``, ``api_key=...``; see :data:`KEY_PATTERNS`).

Secrets are registered process-wide (:func:`register_secret`) by the registry loader (the
values of every key and header variable it names that are set) and by the client (the values
it sends). :func:`install_log_scrubber` makes every log record of every library pass through
:func:`scrub` (a log-record factory), so no log line carries a registered secret.
"""

from __future__ import annotations

import logging
import os
import re
import threading
from collections.abc import Iterable
from typing import Any

#: Substrings of a secret at least this long are masked (and the whole of a 4-5 char secret).
MIN_PARTIAL = 6
#: What a masked span becomes.
MASK = "***"

#: Shapes of keys and tokens masked wherever they appear (for ``name=value`` forms: the value).
KEY_PATTERNS = re.compile(
    r"(?:sk|pk|rk)-[A-Za-z0-9_\-]{12,}"          # OpenAI, Anthropic (sk-ant-), DeepSeek, OpenRouter
    r"|AIza[0-9A-Za-z_\-]{20,}"                   # Google API keys
    r"|(?:gsk|hf|xai|ghp|gho|ghs|github_pat|glpat|r8)_[A-Za-z0-9_\-]{16,}"
    r"|xai-[A-Za-z0-9]{16,}"
    r"|AKIA[0-9A-Z]{16}"                          # AWS access key ids
    r"|(?:[Bb]earer|[Bb]asic) ([A-Za-z0-9._~+/=\-]{8,})"
    r"|(?i:api[_-]?key|[?&]key|access[_-]token|x-api-key)(?:=|: ?|\": ?\"|': ?')([^\s&\"',;]{6,})"
)
#: Cheap pre-check: :data:`KEY_PATTERNS` can only match a text holding one of these (lower-cased).
_TRIGGERS = ("sk-", "pk-", "rk-", "aiza", "_", "xai-", "akia", "earer ", "asic ", "key", "token")
#: Strings at least this long have their scrubbed form memoised (prompts repeat across calls).
_MEMO_MIN = 512
_MEMO_SIZE = 256
#: Environment variables whose values are treated as secrets even when no registry names them.
_SECRET_ENV_NAME = re.compile(r"(?i)(?:^|_)(?:API_?KEY|TOKEN|SECRET|PASSWORD|ACCESS_KEY)$")


class Scrubber:
    """Masks registered secrets (whole or any >= 6-character part) and known key shapes.

    A part of a secret can only appear inside a run of characters that all occur in some
    secret, so :meth:`spans` scans the text's runs of at least 6 such characters (one C-level
    regex pass) and checks each distinct run's 6-character windows against the secrets'
    windows (memoised: the words of a prompt repeat across calls).
    """

    def __init__(self, secrets: Iterable[str] = ()) -> None:
        self._lock = threading.Lock()
        self._secrets: set[str] = set()
        self._grams: frozenset[str] = frozenset()
        self._whole: tuple[str, ...] = ()
        self._runs: re.Pattern[str] | None = None
        self._memo: dict[str, str] = {}
        self._run_hits: dict[str, tuple[tuple[int, int], ...]] = {}
        for s in secrets:
            self.add(s)

    def add(self, secret: str | None) -> None:
        """Register one secret value (``None``, empty and < 4 characters are ignored)."""
        if not secret or len(secret) < 4 or secret in self._secrets:
            return
        with self._lock:
            self._secrets.add(secret)
            longs = [x for x in self._secrets if len(x) >= MIN_PARTIAL]
            self._grams = frozenset(x[i:i + MIN_PARTIAL] for x in longs
                                    for i in range(len(x) - MIN_PARTIAL + 1))
            self._whole = tuple(sorted((x for x in self._secrets if len(x) < MIN_PARTIAL),
                                       key=len, reverse=True))
            alphabet = "".join(sorted({c for x in longs for c in x}))
            self._runs = (re.compile(f"[{re.escape(alphabet)}]{{{MIN_PARTIAL},}}")
                          if alphabet else None)
            self._memo = {}
            self._run_hits = {}

    def __len__(self) -> int:
        return len(self._secrets)

    def _hits(self, run: str) -> tuple[tuple[int, int], ...]:
        got = self._run_hits.get(run)
        if got is None:
            grams, n = self._grams, MIN_PARTIAL
            got = tuple((i, i + n) for i in range(len(run) - n + 1) if run[i:i + n] in grams)
            if len(self._run_hits) >= 65536:
                self._run_hits.clear()
            self._run_hits[run] = got
        return got

    def spans(self, text: str) -> list[tuple[int, int]]:
        """Sorted, merged ``[start, end)`` spans of ``text`` to mask."""
        found: list[tuple[int, int]] = []
        runs = self._runs
        if runs is not None and any(self._hits(r) for r in set(runs.findall(text))):
            for m in runs.finditer(text):
                at = m.start()
                found.extend((at + a, at + b) for a, b in self._hits(m.group()))
        for w in self._whole:
            i = text.find(w)
            while i >= 0:
                found.append((i, i + len(w)))
                i = text.find(w, i + 1)
        low = text.lower() if len(text) >= 8 else ""
        if low and any(t in low for t in _TRIGGERS):
            found.extend(m.span(m.lastindex or 0) for m in KEY_PATTERNS.finditer(text))
        if not found:
            return []
        found.sort()
        merged = [found[0]]
        for a, b in found[1:]:
            if a <= merged[-1][1]:
                if b > merged[-1][1]:
                    merged[-1] = (merged[-1][0], b)
            else:
                merged.append((a, b))
        return merged

    def scrub(self, text: str) -> str:
        """``text`` with every secret span replaced by :data:`MASK`."""
        if len(text) < 4:
            return text
        memo = len(text) >= _MEMO_MIN
        if memo:
            hit = self._memo.get(text)
            if hit is not None:
                return hit
        spans = self.spans(text)
        out = text
        if spans:
            parts, last = [], 0
            for a, b in spans:
                parts.append(text[last:a])
                parts.append(MASK)
                last = b
            parts.append(text[last:])
            out = "".join(parts)
        if memo:
            if len(self._memo) >= _MEMO_SIZE:
                self._memo.clear()
            self._memo[text] = out
        return out

    def scrub_obj(self, obj: Any) -> Any:
        """A copy of a JSON-like object (dict / list / str / scalars) with its string values
        scrubbed (mapping keys are field names and are kept)."""
        if isinstance(obj, str):
            return self.scrub(obj) if len(obj) >= 4 else obj
        if isinstance(obj, dict):
            return {k: self.scrub_obj(v) for k, v in obj.items()}
        if isinstance(obj, list | tuple):
            return [self.scrub_obj(v) for v in obj]
        return obj


#: The process-wide scrubber.
SECRETS = Scrubber()


def register_secret(value: str | None) -> None:
    """Add a value to the process-wide secrets (masked by :func:`scrub` from now on)."""
    SECRETS.add(value)


def register_env_secrets(names: Iterable[str | None] = ()) -> None:
    """Register the values of the named environment variables and of every variable whose name
    looks like a key (``*_API_KEY``, ``*_TOKEN``, ``*_SECRET``, ``*_PASSWORD``; >= 8 chars)."""
    for n in names:
        if n:
            register_secret(os.environ.get(n))
    for n, v in os.environ.items():
        if _SECRET_ENV_NAME.search(n) and v and len(v) >= 8:
            register_secret(v)


def scrub(text: str) -> str:
    """``text`` with every registered secret (whole or partial) and known key shape masked."""
    return SECRETS.scrub(text)


def scrub_obj(obj: Any) -> Any:
    """:meth:`Scrubber.scrub_obj` with the process-wide secrets."""
    return SECRETS.scrub_obj(obj)


_installed = False


def install_log_scrubber() -> None:
    """Scrub every log record of every logger (idempotent).

    A log-record factory formats the message (and any traceback) eagerly and masks it; records
    are only created for enabled levels, so disabled debug logging costs nothing.
    """
    global _installed
    if _installed:
        return
    _installed = True
    previous = logging.getLogRecordFactory()

    def factory(*args: Any, **kwargs: Any) -> logging.LogRecord:
        record = previous(*args, **kwargs)
        try:
            msg = record.getMessage()
        except Exception:  # noqa: BLE001 - a bad format string: leave the record to logging
            return record
        clean = scrub(msg)
        if clean != msg:
            record.msg, record.args = clean, None
        if record.exc_info and not record.exc_text:
            record.exc_text = scrub(logging.Formatter().formatException(record.exc_info))
        return record

    logging.setLogRecordFactory(factory)
