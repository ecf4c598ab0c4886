"""Retry rules: which failures are retried, how long to wait, and how many retries a call and a
run may spend (docs/providers.md, "Retries"). :mod:`.attempts` applies them through tenacity.

- :func:`classify` sorts an exception from litellm / httpx / the client into a :data:`Kind`.
  ``transient`` kinds are retried (429, 408, 5xx, timeouts, dropped connections, bodies that
  are not JSON); ``unreachable`` (a refused connection, a host name that does not resolve) is
  retried briefly (:attr:`RetryPolicy.max_refused_attempts`), then stops the model; the others
  fail at once. Configuration errors that litellm reports as a "connection error" or an HTTP
  500 (a header with a control character, a port out of range, an invalid IPv6 URL) are found
  in the exception's chain of causes and are ``config``: fatal for the model, never retried.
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
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

#: What a failure is. ``auth``, ``not_found`` and ``config`` are fatal for the model;
#: ``unreachable`` is retried briefly, then fatal; ``context_length``, ``bad_request`` and
#: ``bad_response`` fail the call at once; ``transient`` is retried; ``unexpected`` (anything
#: else) fails the call at once.
Kind = Literal["auth", "not_found", "config", "unreachable", "context_length", "bad_request",
               "bad_response", "transient", "unexpected"]
FATAL_KINDS: frozenset[str] = frozenset({"auth", "not_found", "config", "unreachable"})
#: The kinds the live layer retries.
RETRIED_KINDS: frozenset[str] = frozenset({"transient", "unreachable"})

_CONTEXT_RE = re.compile(r"context[ _-]?(length|window)|maximum context|too many tokens|"
                         r"prompt is too long|input is too long|reduce the length", re.IGNORECASE)
#: litellm's own messages for a 200 answer it could not convert (it reports them as HTTP 500).
_BAD_RESPONSE_RE = re.compile(r"Invalid response object|'choices' that is not a list|"
                              r"response with no 'choices'|Empty or invalid response from LLM endpoint")
_CONFIG_RE = re.compile(r"LLM Provider NOT provided|Unsupported parameter|UnsupportedParamsError|"
                        r"missing an 'http://' or 'https://' protocol|Unknown provider", re.IGNORECASE)
#: What the HTTP clients raise (as a ValueError deep in the chain) for a request that cannot be
#: built: litellm reports them as "Connection error" / HTTP 500, but no request left.
_CONFIG_CAUSE_RE = re.compile(r"control character|header injection|Invalid header|"
                              r"Port out of range|Invalid IPv6 URL|Invalid URL|"
                              r"non-printable ASCII|Invalid non-printable", re.IGNORECASE)
_REFUSED_RE = re.compile(r"Connection refused|Connect call failed|Name or service not known|"
                         r"nodename nor servname|No address associated with hostname",
                         re.IGNORECASE)


def causes(exc: BaseException) -> Iterator[BaseException]:
    """``exc`` and its chain of causes (``__cause__``, else ``__context__``), at most 16 deep."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen and len(seen) < 16:
        seen.add(id(e))
        yield e
        e = e.__cause__ or e.__context__


def _config_cause(exc: BaseException) -> bool:
    """A ValueError in the chain saying the request could not be built (no byte was sent)."""
    return any(isinstance(e, ValueError) and not isinstance(e, json.JSONDecodeError | UnicodeError)
               and _CONFIG_CAUSE_RE.search(str(e)) for e in causes(exc))


def _refused(exc: BaseException) -> bool:
    """Nothing listens at the endpoint: a refused connection or an unknown host name."""
    for e in causes(exc):
        if isinstance(e, ConnectionRefusedError | socket.gaierror):
            return True
    return bool(_REFUSED_RE.search(" ".join(str(e) for e in causes(exc))))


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
    if _config_cause(exc):
        return "config"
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
        return "unreachable" if status in (None, 500) and _refused(exc) else "transient"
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
        max_refused_attempts: attempts of a call whose connection is refused (or whose host
            does not resolve) before the model is stopped (3: a server restarting within a
            second is waited for; a dead port costs about a second, not 10 attempts).
        refused_initial_s: first backoff after a refused connection (s); then doubled.
        deadline_timeouts: the deadline of one call over all its attempts, in the model's
            ``timeout_s`` (3: a call whose attempts time out ends after about three of them,
            whatever ``max_attempts``; time waiting between attempts is ``max_wait_s``'s).
        stall_attempts: timed-out attempts of a model that has not answered once, after
            which the model is refused as stalled (``EndpointStalledError``: its endpoint
            accepts connections but answers nothing; issue 31). With the model's first calls
            in parallel that is about one ``timeout_s`` after the first call.
    """

    max_attempts: int = 10
    initial_s: float = 2.0
    max_s: float = 120.0
    jitter_s: float = 1.0
    max_retry_after_s: float = 300.0
    max_wait_s: float = 900.0
    max_refused_attempts: int = 3
    refused_initial_s: float = 0.5
    deadline_timeouts: float = 3.0
    stall_attempts: int = 3

    def deadline_s(self, timeout_s: float) -> float:
        """Seconds one call's attempts may take in all (``deadline_timeouts`` x
        ``timeout_s``)."""
        return self.deadline_timeouts * timeout_s

    def backoff_s(self, retry: int, exc: BaseException | None = None,
                  rng: random.Random | None = None) -> float:
        """Seconds to wait before retry number ``retry`` (1 = the first retry)."""
        ra = retry_after_s(exc) if exc is not None else None
        if ra is not None:
            return min(ra, self.max_retry_after_s)
        r = rng or random
        cap = min(self.max_s, self.initial_s * 2.0 ** (retry - 1))
        return r.uniform(0.5 * cap, cap) + self.jitter_s * r.random()

    def refused_backoff_s(self, retry: int, rng: random.Random | None = None) -> float:
        """Seconds to wait before retry ``retry`` after a refused connection: U(c/2, c) with
        c = ``refused_initial_s`` * 2**(retry-1) (0.25-0.5 s, then 0.5-1 s)."""
        r = rng or random
        cap = min(self.max_s, self.refused_initial_s * 2.0 ** (retry - 1))
        return r.uniform(0.5 * cap, cap)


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


#: The kinds a failure is counted and recorded as (the progress display, events.jsonl).
FAILURE_KINDS = ("rate_limit", "timeout", "server_error", "connection", "malformed",
                 "unreachable", "auth", "not_found", "bad_request", "context_length", "config",
                 "cassette_miss", "other")


def failure_kind(exc: BaseException) -> str:
    """What a failed attempt or call was, finer than :func:`classify` (which decides
    retries): a :data:`FAILURE_KINDS` entry. ``rate_limit`` (429), ``timeout``,
    ``server_error`` (5xx), ``connection`` (a dropped connection), ``malformed`` (an answer
    that cannot be read), then the fatal and per-call kinds of :func:`classify`."""
    import openai

    from harness.providers.errors import (
        CassetteMiss,
        ContextLengthError,
        EndpointUnreachableError,
        ProviderBadRequestError,
        ProviderCallError,
        ProviderResponseError,
    )

    status = status_of(exc)
    if isinstance(exc, CassetteMiss):
        return "cassette_miss"
    if isinstance(exc, ProviderResponseError) or any(
            isinstance(e, json.JSONDecodeError) for e in causes(exc)):
        return "malformed"
    if isinstance(exc, asyncio.TimeoutError | TimeoutError | openai.APITimeoutError) or \
            status == 408 or (isinstance(exc, ProviderCallError) and "within timeout_s" in str(exc)):
        return "timeout"
    if isinstance(exc, ContextLengthError):
        return "context_length"
    if isinstance(exc, ProviderBadRequestError):
        return "bad_request"
    if isinstance(exc, EndpointUnreachableError):
        return "unreachable"
    if status == 429:
        return "rate_limit"
    if status is not None and status >= 500:
        return "server_error"
    if isinstance(exc, ProviderCallError):  # past its retries, without a status
        return "connection" if exc.attempts else "other"
    kind = classify(exc)
    if kind == "transient":
        return "connection"
    if kind == "bad_response":
        return "malformed"
    return kind if kind in FAILURE_KINDS else "other"
