"""The provider client: cassette -> cache -> litellm, with concurrency, rate limits, retries
and per-model accounting.

litellm is imported lazily (it takes seconds and would download its price map unless
``LITELLM_LOCAL_MODEL_COST_MAP`` is set, which :func:`_litellm` does first).
"""

from __future__ import annotations

import asyncio
import collections
import email.utils
import logging
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from harness.providers.cache import ResponseCache, request_key
from harness.providers.cassette import (
    Cassette,
    cassette_path,
    default_cassette_dir,
    normalize_mode,
)
from harness.providers.errors import (
    CassetteMiss,
    MissingAPIKeyError,
    ProviderAuthError,
    ProviderBadRequestError,
    ProviderCallError,
)
from harness.providers.registry import ModelRegistry, ModelSpec
from harness.types import Completion, RenderedPrompt, Usage

log = logging.getLogger(__name__)

_LITELLM: Any = None


def _litellm() -> Any:
    """Import and configure litellm once (local price map, no telemetry, quiet logs)."""
    global _LITELLM
    if _LITELLM is None:
        os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
        os.environ.setdefault("LITELLM_LOG", "ERROR")
        import litellm

        litellm.telemetry = False
        litellm.suppress_debug_info = True
        litellm.set_verbose = False
        litellm.num_retries = 0
        for name in ("LiteLLM", "LiteLLM Router", "LiteLLM Proxy", "litellm", "httpx"):
            logging.getLogger(name).setLevel(logging.ERROR)
        _LITELLM = litellm
    return _LITELLM


# --------------------------------------------------------------------------------------------
# Retry policy


@dataclass(frozen=True)
class RetryPolicy:
    """Exponential backoff with jitter (tenacity), honouring Retry-After.

    Attributes:
        max_attempts: attempts in all (first call included).
        initial_s, max_s, jitter_s: ``wait_exponential_jitter`` parameters (s).
        max_retry_after_s: cap on a server's Retry-After (s).
    """

    max_attempts: int = 6
    initial_s: float = 1.0
    max_s: float = 60.0
    jitter_s: float = 1.0
    max_retry_after_s: float = 120.0


_NO_RETRY_STATUS = {400, 401, 403, 404, 422}


def _status(exc: BaseException) -> int | None:
    s = getattr(exc, "status_code", None)
    return s if isinstance(s, int) else None


def _is_auth(exc: BaseException) -> bool:
    import openai

    return isinstance(exc, openai.AuthenticationError | openai.PermissionDeniedError) or _status(exc) in (401, 403)


def _is_bad_request(exc: BaseException) -> bool:
    import openai

    return isinstance(exc, openai.BadRequestError | openai.NotFoundError | openai.UnprocessableEntityError) or (
        _status(exc) in (400, 404, 422))


def is_retryable(exc: BaseException) -> bool:
    """429, 5xx, timeouts, connection errors and malformed bodies: yes; auth / bad request: no."""
    import openai

    if _is_auth(exc) or _is_bad_request(exc):
        return False
    if isinstance(exc, openai.RateLimitError | openai.APITimeoutError | openai.APIConnectionError
                  | openai.InternalServerError | asyncio.TimeoutError | ConnectionError):
        return True
    s = _status(exc)
    if s is not None:
        return s == 408 or s == 429 or s >= 500
    import httpx

    return isinstance(exc, httpx.TransportError)


def retry_after_s(exc: BaseException) -> float | None:
    """Seconds from the Retry-After (or retry-after-ms) header of an exception's response."""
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
    except AttributeError:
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


class _Wait:
    """tenacity wait: Retry-After when the server sent one, else exponential jitter."""

    def __init__(self, policy: RetryPolicy) -> None:
        import tenacity

        self.policy = policy
        # initial * 2**n + U(0, jitter), capped at max (``multiplier`` replaces ``initial`` in 9.x)
        self._exp = tenacity.wait_exponential_jitter(
            multiplier=policy.initial_s, max=policy.max_s, jitter=policy.jitter_s)

    def __call__(self, retry_state: Any) -> float:
        exc = retry_state.outcome.exception() if retry_state.outcome else None
        ra = retry_after_s(exc) if exc is not None else None
        if ra is not None:
            return min(ra, self.policy.max_retry_after_s)
        return float(self._exp(retry_state))


# --------------------------------------------------------------------------------------------
# Limits


class _RateLimiter:
    """Sliding 60 s window over request starts (rpm) and answered tokens (tpm)."""

    def __init__(self, rpm: int | None, tpm: int | None, window_s: float = 60.0) -> None:
        self.rpm, self.tpm, self.window = rpm, tpm, window_s
        self.starts: collections.deque[float] = collections.deque()
        self.tokens: collections.deque[tuple[float, int]] = collections.deque()
        self.token_sum = 0

    def _trim(self, now: float) -> None:
        while self.starts and now - self.starts[0] >= self.window:
            self.starts.popleft()
        while self.tokens and now - self.tokens[0][0] >= self.window:
            self.token_sum -= self.tokens.popleft()[1]

    async def acquire(self) -> None:
        while True:
            now = time.monotonic()
            self._trim(now)
            waits = []
            if self.rpm is not None and len(self.starts) >= self.rpm:
                waits.append(self.starts[0] + self.window - now)
            if self.tpm is not None and self.token_sum >= self.tpm and self.tokens:
                waits.append(self.tokens[0][0] + self.window - now)
            if not waits:
                self.starts.append(now)
                return
            await asyncio.sleep(max(0.001, min(waits)))

    def add_tokens(self, n: int) -> None:
        if self.tpm is not None and n > 0:
            self.tokens.append((time.monotonic(), n))
            self.token_sum += n


# --------------------------------------------------------------------------------------------
# Accounting


@dataclass
class ModelStats:
    """Per-model accounting of one client.

    ``prompt_tokens``, ``completion_tokens`` and ``cost_usd`` count live calls only (what this
    run spent); ``replayed_cost_usd`` is the recorded cost of answers served from the cache or
    a cassette. ``latencies_s`` holds the wall time of each live call, retries included.
    """

    calls: int = 0
    live_calls: int = 0
    cache_hits: int = 0
    cassette_hits: int = 0
    errors: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0
    replayed_cost_usd: float = 0.0
    failed_cost_usd: float = 0.0
    retries: int = 0
    cost_unknown: bool = False
    latencies_s: list[float] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["latencies_s"] = list(self.latencies_s)
        return d


# --------------------------------------------------------------------------------------------
# Client


def _redact(text: str, secrets: list[str]) -> str:
    for s in secrets:
        if s and len(s) >= 4:
            text = text.replace(s, "***")
    return text


class ProviderClient:
    """Answers rendered prompts with the models of a registry.

    Lookup order per request: cassette (unless mode ``all``) -> cache (unless mode ``all``) ->
    live call (unless replay-only). Record modes (vcrpy-like): ``none`` replay only from
    cassettes (a miss raises :class:`CassetteMiss`); ``once`` record when the model's cassette
    file did not exist when first opened, else replay only; ``new_episodes`` / ``new`` replay
    hits and record misses; ``all`` always call live and record. ``offline=True`` forces
    ``none``. Live and cache answers are appended to the cassette in every recording mode.

    Args:
        registry: the model registry.
        cassette_dir: directory of ``<model>.jsonl`` cassettes; default
            ``$HARNESS_CASSETTE_DIR`` or the repository's ``cassettes/``.
        record_mode: one of ``none``, ``once``, ``new_episodes`` (``new``), ``all``.
        cache_dir: response cache directory; default ``$HARNESS_CACHE_DIR`` or the user cache.
        use_cache: consult and fill the diskcache response cache.
        offline: cassettes only, never the cache or the network.
        retry: backoff parameters (tests make them tiny).
        fsync: fsync every cassette line.
    """

    def __init__(self, registry: ModelRegistry, *, cassette_dir: str | os.PathLike[str] | None = None,
                 record_mode: str = "new_episodes", cache_dir: str | os.PathLike[str] | None = None,
                 use_cache: bool = True, offline: bool = False, retry: RetryPolicy | None = None,
                 fsync: bool = True) -> None:
        self.registry = registry
        self.cassette_dir = Path(cassette_dir) if cassette_dir is not None else default_cassette_dir()
        self.record_mode = "none" if offline else normalize_mode(record_mode)
        self.offline = offline
        self.retry = retry or RetryPolicy()
        self.fsync = fsync
        self._cache: ResponseCache | None = None
        self._cache_dir = cache_dir
        self.use_cache = use_cache and not offline
        self._cassettes: dict[str, Cassette] = {}
        self._stats: dict[str, ModelStats] = {}
        self._limits: dict[str, tuple[Any, asyncio.Semaphore, _RateLimiter]] = {}
        self._registered: set[str] = set()
        self._inflight: dict[str, asyncio.Future[dict[str, Any]]] = {}

    # -- helpers --
    @property
    def cache(self) -> ResponseCache | None:
        if self.use_cache and self._cache is None:
            self._cache = ResponseCache(self._cache_dir)
        return self._cache

    def cassette(self, model_name: str) -> Cassette:
        """The (loaded once) cassette of a model."""
        c = self._cassettes.get(model_name)
        if c is None:
            c = Cassette(cassette_path(self.cassette_dir, model_name), fsync=self.fsync)
            self._cassettes[model_name] = c
        return c

    def stats(self, model: str) -> ModelStats:
        """Accounting of one model (created empty on first use)."""
        s = self._stats.get(model)
        if s is None:
            s = self._stats[model] = ModelStats()
        return s

    def all_stats(self) -> dict[str, ModelStats]:
        return dict(self._stats)

    def _limiter(self, spec: ModelSpec) -> tuple[asyncio.Semaphore, _RateLimiter]:
        loop = asyncio.get_running_loop()
        got = self._limits.get(spec.name)
        if got is None or got[0] is not loop:  # asyncio primitives belong to one loop
            got = (loop, asyncio.Semaphore(spec.concurrency), _RateLimiter(spec.rpm, spec.tpm))
            self._limits[spec.name] = got
        return got[1], got[2]

    def _recording(self, model_name: str) -> bool:
        mode = self.record_mode
        if mode == "none":
            return False
        if mode == "once":
            return not self.cassette(model_name).existed
        return True

    @staticmethod
    def api_key(spec: ModelSpec) -> str | None:
        """The model's key from the environment; raises MissingAPIKeyError if unset."""
        if spec.api_key_env is None:
            return None
        key = os.environ.get(spec.api_key_env)
        if not key:
            raise MissingAPIKeyError(spec.name, spec.api_key_env)
        return key

    def check_credentials(self, model_names: list[str]) -> None:
        """Raise MissingAPIKeyError for the first model whose key variable is unset."""
        for n in model_names:
            self.api_key(self.registry.get(n))

    # -- the call --
    async def complete(self, model_name: str, prompt: RenderedPrompt, *,
                       meta: Mapping[str, Any] | None = None) -> Completion:
        """Answer one rendered prompt with one model.

        Args:
            model_name: registry name.
            prompt: the rendered prompt (its template hash is part of the request key).
            meta: free-form context written to the cassette (strategy, keyframe_id,
                decision_index) and named in a CassetteMiss.

        Raises:
            CassetteMiss: replay-only and not recorded.
            MissingAPIKeyError: a live call is needed and the key variable is unset.
            ProviderAuthError, ProviderBadRequestError: rejected (never retried).
            ProviderCallError: still failing after all retries.
        """
        spec = self.registry.get(model_name)
        meta = dict(meta or {})
        messages = [dict(m) for m in prompt.messages]
        params = dict(spec.params)
        key = request_key(spec.litellm_model, spec.api_base, messages, params, prompt.template_hash)
        st = self.stats(model_name)
        st.calls += 1
        mode = self.record_mode

        if mode != "all":
            rec = self.cassette(model_name).get(key)
            if rec is not None:
                st.cassette_hits += 1
                st.replayed_cost_usd += float(rec.get("cost_usd") or 0.0)
                return self._completion(rec, "cassette", key)
        recording = self._recording(model_name)
        if not recording:
            st.calls -= 1
            st.errors += 1
            raise CassetteMiss(self._miss_message(spec, prompt, meta, key))

        cache = self.cache
        if cache is not None and mode != "all":
            hit = cache.get(key)
            if hit is not None:
                st.cache_hits += 1
                st.replayed_cost_usd += float(hit.get("cost_usd") or 0.0)
                await self._record(spec, prompt, key, messages, params, hit, meta)
                return self._completion(hit, "cache", key)

        pending = self._inflight.get(key) if mode != "all" else None
        if pending is not None:  # the same request is already on the wire: share its answer
            answer = await asyncio.shield(pending)
            st.cache_hits += 1
            st.replayed_cost_usd += float(answer.get("cost_usd") or 0.0)
            return self._completion(answer, "cache", key)
        fut: asyncio.Future[dict[str, Any]] = asyncio.get_running_loop().create_future()
        self._inflight[key] = fut
        try:
            answer = await self._live(spec, messages, params)
        except BaseException as exc:
            st.errors += 1
            fut.set_exception(exc)
            fut.exception()  # mark retrieved: no "never retrieved" warning without followers
            raise
        finally:
            self._inflight.pop(key, None)
        fut.set_result(answer)
        if cache is not None:
            cache.set(key, answer)
        await self._record(spec, prompt, key, messages, params, answer, meta)
        return self._completion(answer, "live", key)

    def _miss_message(self, spec: ModelSpec, prompt: RenderedPrompt, meta: Mapping[str, Any],
                      key: str) -> str:
        return (
            f"cassette miss for model {spec.name!r} (strategy {meta.get('strategy', '?')}, "
            f"keyframe {meta.get('keyframe_id', '?')}, decision {meta.get('decision_index', '?')}, "
            f"template {prompt.template_id}@{prompt.template_hash[:12]}, key {key[:12]}) in "
            f"{cassette_path(self.cassette_dir, spec.name)} [record mode {self.record_mode}"
            f"{', offline' if self.offline else ''}]; record it with --record new_episodes"
        )

    @staticmethod
    def _completion(rec: Mapping[str, Any], source: str, key: str) -> Completion:
        u = rec.get("usage") or {}
        usage = Usage(
            prompt_tokens=int(u.get("prompt_tokens") or 0),
            completion_tokens=int(u.get("completion_tokens") or 0),
            cost_usd=float(rec.get("cost_usd") or 0.0),
            latency_s=float(rec.get("latency_s") or 0.0),
            retries=int(rec.get("retries") or 0) if source == "live" else 0,
            failed_cost_usd=float(rec.get("failed_cost_usd") or 0.0) if source == "live" else 0.0,
        )
        return Completion(text=str(rec.get("response") or ""), reasoning=rec.get("reasoning"),
                          usage=usage, source=source, request_key=key)  # type: ignore[arg-type]

    async def _record(self, spec: ModelSpec, prompt: RenderedPrompt, key: str, messages: list[dict[str, Any]],
                params: dict[str, Any], answer: Mapping[str, Any], meta: Mapping[str, Any]) -> None:
        if not self._recording(spec.name):
            return
        rec = {
            "v": 1, "key": key, "model": spec.name, "litellm_model": spec.litellm_model,
            "api_base": spec.api_base, "template_id": prompt.template_id,
            "template_version": prompt.template_version, "template_hash": prompt.template_hash,
            "messages": messages, "params": params, "response": answer.get("response"),
            "reasoning": answer.get("reasoning"), "usage": answer.get("usage"),
            "cost_usd": answer.get("cost_usd"), "latency_s": answer.get("latency_s"),
            "timestamp": datetime.now(UTC).isoformat(timespec="milliseconds"),
            "meta": dict(meta),
        }
        cas = self.cassette(spec.name)
        fd = cas.append(rec, sync=False)  # written (in the OS) before we return
        if fd is not None:  # durable across power loss too, without blocking the event loop
            try:
                await asyncio.to_thread(os.fsync, fd)
            except OSError:  # closed meanwhile: close() flushes
                pass

    def _register_prices(self, spec: ModelSpec) -> None:
        """Tell litellm a model's registry prices once: its own per-call cost lookup then
        succeeds fast instead of failing through the exception path (~3.5 ms CPU per call)."""
        if spec.prices is None or spec.litellm_model in self._registered:
            return
        self._registered.add(spec.litellm_model)
        try:
            _litellm().register_model({spec.litellm_model: {
                "input_cost_per_token": spec.prices.input / 1e6,
                "output_cost_per_token": spec.prices.output / 1e6,
                "litellm_provider": spec.provider, "mode": "chat"}})
        except Exception:  # noqa: BLE001 - only an optimisation
            log.debug("litellm.register_model failed for %s", spec.litellm_model)

    def _cost(self, spec: ModelSpec, resp: Any, pt: int, ct: int) -> float:
        if spec.prices is not None:
            return (pt * spec.prices.input + ct * spec.prices.output) / 1e6
        try:
            return float(_litellm().completion_cost(completion_response=resp) or 0.0)
        except Exception:  # noqa: BLE001 - not in the price map
            self.stats(spec.name).cost_unknown = True
            return 0.0

    async def _live(self, spec: ModelSpec, messages: list[dict[str, Any]],
                    params: dict[str, Any]) -> dict[str, Any]:
        import tenacity

        litellm = _litellm()
        key = self.api_key(spec)  # raises before any call
        self._register_prices(spec)
        st = self.stats(spec.name)
        sem, limiter = self._limiter(spec)
        kwargs: dict[str, Any] = dict(params)
        kwargs.update(model=spec.litellm_model, messages=messages, timeout=spec.timeout_s,
                      max_retries=0, num_retries=0)
        if spec.api_base:
            kwargs["api_base"] = spec.api_base
        kwargs["api_key"] = key if key is not None else "no-key"
        secrets = [key] if key else []
        attempts = 0

        async def attempt() -> Any:
            nonlocal attempts
            attempts += 1
            async with sem:
                await limiter.acquire()
                return await litellm.acompletion(**kwargs)

        t0 = time.perf_counter()
        try:
            retrying = tenacity.AsyncRetrying(
                stop=tenacity.stop_after_attempt(self.retry.max_attempts),
                wait=_Wait(self.retry),
                retry=tenacity.retry_if_exception(is_retryable),
                reraise=True,
            )
            resp = await retrying(attempt)
        except Exception as exc:  # noqa: BLE001
            st.retries += max(0, attempts - 1)
            raise self._wrap(spec, exc, attempts, secrets) from None
        latency = time.perf_counter() - t0
        retries = attempts - 1
        msg = resp.choices[0].message
        text = msg.content or ""
        reasoning = getattr(msg, "reasoning_content", None) or None
        u = getattr(resp, "usage", None)
        pt = int(getattr(u, "prompt_tokens", 0) or 0)
        ct = int(getattr(u, "completion_tokens", 0) or 0)
        limiter.add_tokens(pt + ct)
        cost = self._cost(spec, resp, pt, ct)
        st.live_calls += 1
        st.retries += retries
        st.prompt_tokens += pt
        st.completion_tokens += ct
        st.cost_usd += cost
        st.latencies_s.append(latency)
        return {"response": text, "reasoning": reasoning,
                "usage": {"prompt_tokens": pt, "completion_tokens": ct},
                "cost_usd": cost, "latency_s": latency, "retries": retries, "failed_cost_usd": 0.0}

    @staticmethod
    def _wrap(spec: ModelSpec, exc: BaseException, attempts: int, secrets: list[str]) -> Exception:
        if isinstance(exc, MissingAPIKeyError):
            return exc
        detail = _redact(f"{type(exc).__name__}: {exc}", secrets)[:500]
        var = spec.api_key_env or "(none: keyless endpoint)"
        where = f"model {spec.name!r} ({spec.litellm_model}"
        where += f" at {spec.api_base})" if spec.api_base else ")"
        status = _status(exc)
        if _is_auth(exc):
            return ProviderAuthError(
                f"{where}: authentication failed (HTTP {status or 401}); check the API key in "
                f"the environment variable {var}. Not retried. {detail}")
        if _is_bad_request(exc):
            return ProviderBadRequestError(
                f"{where}: request rejected (HTTP {status or 400}); check the model id and params "
                f"in the registry (key variable {var}). Not retried. {detail}")
        return ProviderCallError(
            f"{where}: failed after {attempts} attempt(s) (key variable {var}): {detail}")

    # -- lifecycle --
    def close(self) -> None:
        """Close cassette files and the cache."""
        for c in self._cassettes.values():
            c.close()
        if self._cache is not None:
            self._cache.close()
            self._cache = None

    def __enter__(self) -> ProviderClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    async def __aenter__(self) -> ProviderClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()
