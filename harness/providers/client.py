"""The provider client: cassette -> cache -> litellm, with limits, retries and write-ahead.

Lookup order per request: cassette (unless mode ``all``) -> cache (unless mode ``all``) ->
live call (unless replay-only). A live answer is written to the cassette (fsync'd) and the
cache the moment it arrives, before the caller sees it, so a kill -9 repeats at most the calls
truly in flight. Failed calls raise (:mod:`.errors`) and are never stored as answers. Every
record and message is scrubbed of secrets (:mod:`.secrets`). Retry rules: :mod:`.retry`;
rate limits: :mod:`.ratelimit`; cost: :mod:`.accounting`; reading answers: :mod:`.response`.
"""

from __future__ import annotations

import asyncio
import os
import time
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from harness.providers.accounting import PriceBook, cost_usd
from harness.providers.cache import ResponseCache, request_key
from harness.providers.cassette import (
    CASSETTE_VERSION,
    Cassette,
    cassette_path,
    default_cassette_dir,
    normalize_mode,
)
from harness.providers.errors import (
    CassetteMiss,
    ContextLengthError,
    MissingAPIKeyError,
    ModelNotFoundError,
    ProviderAuthError,
    ProviderBadRequestError,
    ProviderCallError,
    ProviderConfigError,
    ProviderError,
    ProviderResponseError,
)
from harness.providers.limits import CassetteStore, Limits, LocalCassettes, LocalLimits
from harness.providers.lite import litellm_module
from harness.providers.registry import ModelRegistry, ModelSpec
from harness.providers.response import litellm_failure_reason, read_answer
from harness.providers.retry import RetryBudget, RetryPolicy, classify, retry_after_s, status_of
from harness.providers.secrets import Scrubber, install_log_scrubber, register_secret, scrub
from harness.types import Completion, RenderedPrompt, Usage

__all__ = ["ProviderClient", "RetryBudget", "RetryPolicy"]

#: Longest provider message kept in an error (characters).
DETAIL_CHARS = 600


class _Gated(Exception):
    """What the client's gate raised, carried past the retry rules."""

    def __init__(self, error: Exception) -> None:
        super().__init__(str(error))
        self.error = error


class ProviderClient:
    """Answers rendered prompts with the models of a registry.

    Record modes (vcrpy-like): ``none`` replay only from cassettes (a miss raises
    :class:`CassetteMiss`); ``once`` record when the model's cassette did not exist when first
    opened, else replay only; ``new_episodes`` / ``new`` replay hits and record misses; ``all``
    always call live and record. ``offline=True`` forces ``none``. Live and cache answers are
    appended to the cassette in every recording mode.

    Args:
        registry: the model registry.
        cassette_dir: directory of ``<model>.jsonl.gz`` cassettes; default
            ``$HARNESS_CASSETTE_DIR`` or the repository's ``cassettes/``.
        record_mode: one of ``none``, ``once``, ``new_episodes`` (``new``), ``all``.
        cache_dir: response cache directory; default ``$HARNESS_CACHE_DIR`` or the user cache.
        use_cache: consult and fill the diskcache response cache.
        offline: cassettes only, never the cache or the network.
        retry: the per-call retry rule (tests make it tiny).
        retry_budget: the per-run retry budget (one per client).
        fsync: fsync every cassette record (off the event loop).
        limits: where concurrency and rate limits are held (default: this process,
            :class:`~harness.providers.limits.LocalLimits`; a worker of a run passes the
            run's shared limits, :mod:`harness.providers.shared`).
        cassettes: where cassettes are read and written (default: the files of
            ``cassette_dir``, written by this process; a worker passes the run's store,
            whose one writer is the coordinating process).
        router: serve models that list several ``deployments`` through litellm's Router
            (:mod:`harness.providers.routing`); ``False`` calls the first deployment only.

    Attributes:
        gate: ``gate(model)`` is called when an attempt holds its slot, right before it
            is sent; what it raises (a budget reached) ends the call unchanged, unretried.
        meter: ``meter(model, usd)`` is called with a live answer's cost while its attempt
            still holds its slot, so a budget that ``gate`` checks counts every finished
            attempt before the next one starts.
    """

    def __init__(self, registry: ModelRegistry, *, cassette_dir: str | os.PathLike[str] | None = None,
                 record_mode: str = "new_episodes", cache_dir: str | os.PathLike[str] | None = None,
                 use_cache: bool = True, offline: bool = False, retry: RetryPolicy | None = None,
                 retry_budget: RetryBudget | None = None, fsync: bool = True,
                 limits: Limits | None = None, cassettes: CassetteStore | None = None,
                 router: bool = True) -> None:
        self.registry = registry
        self.cassette_dir = Path(cassette_dir) if cassette_dir is not None else default_cassette_dir()
        self.record_mode = "none" if offline else normalize_mode(record_mode)
        self.offline = offline
        self.retry = retry or RetryPolicy()
        self.retry_budget = retry_budget or RetryBudget()
        self.fsync = fsync
        self._cache: ResponseCache | None = None
        self._cache_dir = cache_dir
        self.use_cache = use_cache and not offline
        self.cassettes: CassetteStore = (cassettes if cassettes is not None
                                         else LocalCassettes(self.cassette_dir, fsync=fsync))
        self.limits: Limits = limits if limits is not None else LocalLimits()
        self.use_router = router
        self.gate: Any = None
        self.meter: Any = None
        self._routers: dict[str, Any] = {}
        self._scrubbers: dict[str, Scrubber] = {}
        self._prices = PriceBook()
        self._inflight: dict[str, asyncio.Future[dict[str, Any]]] = {}
        install_log_scrubber()

    # -- helpers --
    @property
    def cache(self) -> ResponseCache | None:
        """The response cache (opened on first use), or ``None`` when off."""
        if self.use_cache and self._cache is None:
            self._cache = ResponseCache(self._cache_dir)
        return self._cache

    def cassette(self, model_name: str) -> Cassette:
        """The (loaded once) cassette of a model (a client with local cassettes only)."""
        if not isinstance(self.cassettes, LocalCassettes):
            raise TypeError("this client's cassettes are written by another process")
        return self.cassettes.cassette(model_name)

    def _recording(self, model_name: str) -> bool:
        mode = self.record_mode
        if mode == "none":
            return False
        if mode == "once":
            return not self.cassettes.existed(model_name)
        return True

    @staticmethod
    def api_key(spec: ModelSpec) -> str | None:
        """The model's key from the environment; raises MissingAPIKeyError if unset."""
        if spec.api_key_env is None:
            return None
        key = os.environ.get(spec.api_key_env)
        if not key:
            raise MissingAPIKeyError(spec.name, spec.api_key_env)
        register_secret(key)
        return key

    def check_credentials(self, model_names: list[str]) -> None:
        """Raise MissingAPIKeyError for the first model whose key or header variable is unset."""
        for n in model_names:
            spec = self.registry.get(n)
            if spec.deployments and self.use_router:
                from harness.providers.routing import deployment_list

                deployment_list(spec)  # raises when no deployment has its variables set
                continue
            self.api_key(spec)
            spec.resolve_headers()

    def _scrubber(self, spec: ModelSpec) -> Scrubber:
        """The secrets one model's records could hold: its key and header values (a record of
        one model cannot hold another model's key, which its endpoint never received)."""
        s = self._scrubbers.get(spec.name)
        if s is None:
            s = self._scrubbers[spec.name] = Scrubber()
            for n in spec.env_names():
                s.add(os.environ.get(n))
            for h in spec.literal_headers():
                s.add(h)
        return s

    # -- the call --
    async def complete(self, model_name: str, prompt: RenderedPrompt, *,
                       meta: Mapping[str, Any] | None = None) -> Completion:
        """Answer one rendered prompt with one model.

        Args:
            model_name: registry name (case-insensitive).
            prompt: the rendered prompt (its template hash is part of the request key).
            meta: free-form context written to the cassette (strategy, keyframe_id,
                decision_index) and named in a CassetteMiss.

        Raises:
            ProviderFatalError: (subclasses) stop this model: ProviderAuthError,
                ModelNotFoundError, MissingAPIKeyError, ProviderConfigError.
            ProviderCallError: (subclasses) this call failed: CassetteMiss,
                ProviderBadRequestError, ContextLengthError, ProviderResponseError, or
                transient failures past the retry budget.
        """
        spec = self.registry.get(model_name)
        meta = dict(meta or {})
        messages = [dict(m) for m in prompt.messages]
        params = dict(spec.params)
        key = request_key(spec.litellm_model, spec.api_base, messages, params, prompt.template_hash)
        mode = self.record_mode

        if mode != "all":
            rec = self.cassettes.get(spec.name, key)
            if rec is not None:
                return self._completion(rec, "cassette", key)
        if not self._recording(spec.name):
            raise CassetteMiss(self._miss_message(spec, prompt, meta, key), model=spec.name)

        cache = self.cache
        if cache is not None and mode != "all":
            hit = cache.get(key)
            if hit is not None:
                hit = self._scrubber(spec).scrub_obj(hit)  # a cache filled by an older release
                await self._persist(spec, prompt, key, messages, params, hit, meta, to_cache=False)
                return self._completion(hit, "cache", key)

        pending = self._inflight.get(key) if mode != "all" else None
        if pending is not None:  # the same request is already on the wire: share its answer
            answer = await asyncio.shield(pending)
            return self._completion(answer, "cache", key)
        fut: asyncio.Future[dict[str, Any]] = asyncio.get_running_loop().create_future()
        self._inflight[key] = fut
        source = "live"
        try:
            # across worker processes: one live call per key, the others share its answer
            shared = await self.cassettes.claim(spec.name, key) if mode != "all" else None
            if shared is not None:
                answer, source = dict(shared), "cache"
            else:
                try:
                    answer = await self._live(spec, messages, params)
                    await self._persist(spec, prompt, key, messages, params, answer, meta,
                                        to_cache=True)
                except BaseException:
                    if mode != "all":
                        self.cassettes.unclaim(spec.name, key)
                    raise
        except BaseException as exc:
            fut.set_exception(exc)
            fut.exception()  # mark retrieved: no "never retrieved" warning without followers
            raise
        finally:
            self._inflight.pop(key, None)
        fut.set_result(answer)
        return self._completion(answer, source, key)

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
        live = source == "live"
        usage = Usage(
            prompt_tokens=int(u.get("prompt_tokens") or 0),
            completion_tokens=int(u.get("completion_tokens") or 0),
            cost_usd=None if rec.get("cost_usd") is None else float(rec["cost_usd"]),  # unknown
            latency_s=float(rec.get("latency_s") or 0.0),
            retries=int(rec.get("retries") or 0) if live else 0,
            failed_cost_usd=float(rec.get("failed_cost_usd") or 0.0) if live else 0.0,
        )
        return Completion(text=str(rec.get("response") or ""), reasoning=rec.get("reasoning"),
                          usage=usage, source=source, request_key=key,  # type: ignore[arg-type]
                          finish_reason=rec.get("finish_reason"),
                          tool_call=bool(rec.get("tool_call", False)))

    async def _persist(self, spec: ModelSpec, prompt: RenderedPrompt, key: str,
                       messages: list[dict[str, Any]], params: dict[str, Any],
                       answer: Mapping[str, Any], meta: Mapping[str, Any], *, to_cache: bool) -> None:
        """Write-ahead: the answer to the cassette (in the OS at once, fsync'd off the loop) and
        the cache, scrubbed, before anyone reads it."""
        s = self._scrubber(spec)
        rec: dict[str, Any] | None = None
        if self._recording(spec.name):
            rec = {  # the answer's fields are scrubbed already (by _live, or on a cache hit)
                "v": CASSETTE_VERSION, "key": key, "model": spec.name,
                "litellm_model": spec.litellm_model,
                "api_base": s.scrub(spec.api_base) if spec.api_base else None,
                "template_id": prompt.template_id, "template_version": prompt.template_version,
                "template_hash": prompt.template_hash, "messages": s.scrub_obj(messages),
                "params": s.scrub_obj(params),
                "response": answer.get("response"), "reasoning": answer.get("reasoning"),
                "finish_reason": answer.get("finish_reason"),
                "tool_call": bool(answer.get("tool_call", False)),
                "tool_calls": answer.get("tool_calls"), "usage": answer.get("usage"),
                "cost_usd": answer.get("cost_usd"), "latency_s": answer.get("latency_s"),
                "timestamp": datetime.now(UTC).isoformat(timespec="milliseconds"),
                "meta": s.scrub_obj(dict(meta)),
            }
            if answer.get("deployment"):
                rec["deployment"] = answer["deployment"]
        cache = self.cache if to_cache else None
        if cache is not None:  # committed (SQLite WAL): survives a kill; scrubbed by _live
            cache.set(key, dict(answer))
        if rec is not None:  # in the file (fsync'd off the event loop) before anyone reads it
            await self.cassettes.append(spec.name, rec)

    async def _live(self, spec: ModelSpec, messages: list[dict[str, Any]],
                    params: dict[str, Any]) -> dict[str, Any]:
        litellm = litellm_module()
        routed = bool(spec.deployments) and self.use_router
        kwargs: dict[str, Any] = dict(params)
        timeout = spec.timeout_s
        if routed:  # one attempt may try every deployment once
            call = self._router(spec).acompletion
            kwargs.update(model=spec.name, messages=messages)
            timeout = spec.timeout_s * len(spec.deployments)
        else:
            key = self.api_key(spec)  # raises before any call
            headers = spec.resolve_headers()
            self._prices.register(spec)
            call = litellm.acompletion
            kwargs.update(model=spec.litellm_model, messages=messages, timeout=spec.timeout_s,
                          max_retries=0, num_retries=0,
                          api_key=key if key is not None else "no-key")
            if spec.api_base:
                kwargs["api_base"] = spec.api_base
            if headers:
                kwargs["extra_headers"] = headers
        limiter = self.limits.for_model(spec)
        policy, budget = self.retry, self.retry_budget
        budget.started()
        attempts, waited = 0, 0.0
        t0 = time.perf_counter()
        while True:
            attempts += 1
            try:
                async with limiter.slot():
                    if self.gate is not None:
                        try:
                            self.gate(spec.name)
                        except Exception as exc:  # noqa: BLE001 - not a provider failure
                            raise _Gated(exc) from None
                    async with asyncio.timeout(timeout):  # the whole attempt, not per read
                        resp = await call(**kwargs)
                    answer = read_answer(resp)
                    u = answer["usage"]
                    cost, known = cost_usd(spec, resp, u["prompt_tokens"], u["completion_tokens"])
                    if self.meter is not None:
                        self.meter(spec.name, cost)
                break
            except (asyncio.CancelledError, KeyboardInterrupt):
                raise
            except _Gated as g:
                raise g.error from None
            except Exception as exc:  # noqa: BLE001 - every failure is classified
                kind = classify(exc)
                if kind != "transient":
                    raise self._error(spec, kind, exc, attempts) from None
                ra = retry_after_s(exc)
                if ra is not None and status_of(exc) == 429:
                    limiter.cool_down(min(ra, policy.max_retry_after_s))
                wait = policy.backoff_s(attempts, exc)
                why = None
                if attempts >= policy.max_attempts:
                    why = f"{attempts} attempt(s), the per-call maximum"
                elif waited + wait > policy.max_wait_s:
                    why = f"{attempts} attempt(s) and {waited:.0f} s of backoff, the per-call cap"
                elif not budget.try_spend():
                    why = (f"{attempts} attempt(s); the run's retry budget is spent "
                           f"({budget.retries} retries for {budget.calls} calls)")
                if why is not None:
                    raise self._error(spec, "transient", exc, attempts, why=why) from None
                waited += wait
                await asyncio.sleep(wait)
        latency = time.perf_counter() - t0
        limiter.add_tokens(u["prompt_tokens"] + u["completion_tokens"])
        answer.update(cost_usd=cost, cost_known=known, latency_s=latency, retries=attempts - 1,
                      failed_cost_usd=0.0)
        if routed:
            from harness.providers.routing import answered_by

            answer["deployment"] = answered_by(resp)
        # the caller, the cassette and the cache all see the same, scrubbed answer (an echoed
        # key part never reaches decisions.jsonl either), so a replay equals the live run
        return self._scrubber(spec).scrub_obj(answer)

    @staticmethod
    def _error(spec: ModelSpec, kind: str, exc: BaseException, attempts: int, *,
               why: str | None = None) -> ProviderError:
        """The harness error for a failed call (names the model; the provider's message scrubbed)."""
        raw = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        if isinstance(exc, TimeoutError):
            raw = f"no complete answer within timeout_s = {spec.timeout_s:g} s"
        detail = " ".join(scrub(raw).split())[:DETAIL_CHARS]
        var = spec.api_key_env or "(none: keyless endpoint)"
        where = f"model {spec.name!r} ({spec.litellm_model}"
        where += f" at {scrub(spec.api_base)})" if spec.api_base else ")"
        status = status_of(exc)
        m = spec.name
        if kind == "auth":
            return ProviderAuthError(
                f"{where}: authentication failed (HTTP {status or 401}); check the API key in the "
                f"environment variable {var} and the registry's headers. Not retried. Provider: "
                f"{detail}", model=m, status=status)
        if kind == "not_found":
            return ModelNotFoundError(
                f"{where}: model or route not found (HTTP {status or 404}); check litellm_model "
                f"and api_base in the registry. Not retried. Provider: {detail}", model=m, status=status)
        if kind == "config":
            return ProviderConfigError(
                f"{where}: invalid configuration, refused before sending; check litellm_model, "
                f"api_base and params in the registry. {detail}", model=m)
        if kind == "context_length":
            return ContextLengthError(
                f"{where}: the prompt does not fit the model's context window (HTTP {status or 400}); "
                f"shorten the template or lower max_tokens. Not retried. Provider: {detail}",
                model=m, attempts=attempts, status=status)
        if kind == "bad_request":
            return ProviderBadRequestError(
                f"{where}: request rejected (HTTP {status or 400}). Not retried. Provider: {detail}",
                model=m, attempts=attempts, status=status)
        if kind == "bad_response":
            reason = str(exc) if isinstance(exc, ProviderResponseError) else litellm_failure_reason(str(exc))
            return ProviderResponseError(f"{where}: unusable answer: {scrub(reason)}. Not retried.",
                                         model=m, attempts=attempts, status=status)
        if kind == "transient":
            return ProviderCallError(f"{where}: failed after {why or f'{attempts} attempt(s)'}: {detail}",
                                     model=m, attempts=attempts, status=status)
        return ProviderCallError(f"{where}: unexpected error (not retried): {detail}",
                                 model=m, attempts=attempts, status=status)

    def _router(self, spec: ModelSpec) -> Any:
        """The litellm Router of a model with deployments (built once per model)."""
        r = self._routers.get(spec.name)
        if r is None:
            from harness.providers.routing import build_router

            r = self._routers[spec.name] = build_router(spec)
        return r

    # -- lifecycle --
    def close(self) -> None:
        """Close cassette files and the cache."""
        self.cassettes.close()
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
