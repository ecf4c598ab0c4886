"""Retry rules: which failures are retried, how long to wait, and how many retries a call and a
run may spend (docs/providers.md, "Retries").

- :func:`classify` sorts an exception from litellm / httpx / the client into a :data:`Kind`.
  Only ``transient`` kinds are retried (429, 408, 5xx, timeouts, dropped connections, bodies
  that are not JSON); the others fail at once.
- :class:`RetryPolicy` is the per-call rule: exponential backoff with jitter, the server's
  ``Retry-After`` honoured (capped), at most ``max_attempts`` attempts and ``max_wait_s`` of
  waiting per call.
- :class:`RetryBudget` is the per-run rule (one per client): retries may not exceed
  ``min_retries + ratio * calls``. Past it a transient failure fails its call at once, so an
  endpoint that is down ends calls quickly (each a recorded failed decision) instead of every
  call retrying for minutes.
"""

from __future__ import annotations

import asyncio
import email.utils
import json
import random
import re
import time
from dataclasses import dataclass
from typing import Any, Literal

#: What a failure is. ``auth``, ``not_found`` and ``config`` are fatal for the model;
#: ``context_length``, ``bad_request`` and ``bad_response`` fail the call at once;
#: ``transient`` is retried; ``unexpected`` (anything else) fails the call at once.
Kind = Literal["auth", "not_found", "config", "context_length", "bad_request", "bad_response",
               "transient", "unexpected"]
FATAL_KINDS: frozenset[str] = frozenset({"auth", "not_found", "config"})

_CONTEXT_RE = re.compile(r"context[ _-]?(length|window)|maximum context|too many tokens|"
                         r"prompt is too long|input is too long|reduce the length", re.IGNORECASE)
#: litellm's own messages for a 200 answer it could not convert (it reports them as HTTP 500).
_BAD_RESPONSE_RE = re.compile(r"Invalid response object|'choices' that is not a list|"
                              r"response with no 'choices'|Empty or invalid response from LLM endpoint")
_CONFIG_RE = re.compile(r"LLM Provider NOT provided|Unsupported parameter|UnsupportedParamsError|"
                        r"missing an 'http://' or 'https://' protocol|Unknown provider", re.IGNORECASE)


def status_of(exc: BaseException) -> int | None:
    """The HTTP status an exception carries, if any."""
    s = getattr(exc, "status_code", None)
    return s if isinstance(s, int) else None


def classify(exc: BaseException) -> Kind:
    """Sort an exception of a provider call into a :data:`Kind`."""
    import httpx
    import openai

    from harness.providers.errors import ProviderResponseError

    if isinstance(exc, ProviderResponseError):
        return "bad_response"
    if isinstance(exc, asyncio.TimeoutError | TimeoutError | openai.APITimeoutError):
        return "transient"
    text = str(exc)
    try:
        import litellm

        if isinstance(exc, litellm.ContextWindowExceededError):
            return "context_length"
        if isinstance(exc, litellm.UnsupportedParamsError | litellm.LiteLLMUnknownProvider):
            return "config"
    except (ImportError, AttributeError):  # pragma: no cover - litellm always installed
        pass
    status = status_of(exc)
    if isinstance(exc, openai.AuthenticationError | openai.PermissionDeniedError) or status in (401, 402, 403):
        return "auth"
    if isinstance(exc, openai.NotFoundError) or status == 404:
        return "not_found"
    if isinstance(exc, httpx.UnsupportedProtocol | httpx.InvalidURL) or _CONFIG_RE.search(text):
        return "config"
    if _BAD_RESPONSE_RE.search(text):
        return "bad_response"
    if isinstance(exc, openai.BadRequestError | openai.UnprocessableEntityError) or status in (400, 413, 422):
        return "context_length" if _CONTEXT_RE.search(text) else "bad_request"
    if isinstance(exc, openai.RateLimitError | openai.APIConnectionError | openai.InternalServerError
                  | ConnectionError | httpx.TransportError | json.JSONDecodeError):
        return "transient"
    if status is not None:
        return "transient" if status in (408, 409, 425, 429) or status >= 500 else "bad_request"
    return "unexpected"


def retry_after_s(exc: BaseException) -> float | None:
    """Seconds from the ``Retry-After`` (or ``retry-after-ms``) header of an exception's response."""
    headers: Any = None
    resp = getattr(exc, "response", None)
    if resp is not None:
        headers = getattr(resp, "headers", None)
    if not headers:
        headers = getattr(exc, "litellm_response_headers", None)
    if not headers:
        return None
    try:
        ms = headers.get("retry-after-ms")
        if ms is not None:
            return max(0.0, float(ms) / 1000.0)
        v = headers.get("retry-after")
    except (AttributeError, TypeError, ValueError):
        return None
    if v is None:
        return None
    try:
        return max(0.0, float(v))
    except ValueError:
        try:
            dt = email.utils.parsedate_to_datetime(v)
            return max(0.0, dt.timestamp() - time.time())
        except (TypeError, ValueError):
            return None


@dataclass(frozen=True)
class RetryPolicy:
    """The per-call retry rule.

    Attributes:
        max_attempts: attempts per call, the first included (10: at an independent 30 % 429
            rate a call then fails with probability 0.3**10 = 6e-6).
        initial_s: first backoff (s); retry n waits U(c/2, c) + ``jitter_s`` * U(0, 1) with
            c = min(max_s, initial_s * 2**(n-1)), unless the server sent Retry-After.
        max_s: cap of one backoff (s).
        jitter_s: extra uniform jitter (s).
        max_retry_after_s: cap on a server's Retry-After (s).
        max_wait_s: cap on the total waiting of one call (s); past it the call fails.
    """

    max_attempts: int = 10
    initial_s: float = 2.0
    max_s: float = 120.0
    jitter_s: float = 1.0
    max_retry_after_s: float = 300.0
    max_wait_s: float = 900.0

    def backoff_s(self, retry: int, exc: BaseException | None = None,
                  rng: random.Random | None = None) -> float:
        """Seconds to wait before retry number ``retry`` (1 = the first retry)."""
        ra = retry_after_s(exc) if exc is not None else None
        if ra is not None:
            return min(ra, self.max_retry_after_s)
        r = rng or random
        cap = min(self.max_s, self.initial_s * 2.0 ** (retry - 1))
        return r.uniform(0.5 * cap, cap) + self.jitter_s * r.random()


@dataclass
class RetryBudget:
    """The per-run (per-client) retry budget: retries <= ``min_retries + ratio * calls``.

    Attributes:
        min_retries: retries always allowed.
        ratio: further retries allowed per call started (1.0: on average one retry per call,
            more than twice what a 30 % 429 rate needs, 0.43).
    """

    min_retries: int = 500
    ratio: float = 1.0
    calls: int = 0
    retries: int = 0

    def started(self) -> None:
        """Count a call."""
        self.calls += 1

    def allowed(self) -> float:
        """Retries allowed now."""
        return self.min_retries + self.ratio * self.calls

    def try_spend(self) -> bool:
        """Take one retry from the budget; ``False`` when it is spent."""
        if self.retries >= self.allowed():
            return False
        self.retries += 1
        return True
