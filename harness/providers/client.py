"""The provider client's replay layer: cassette -> cache -> in-flight sharing -> live call.

The provider layer is three layers (docs/providers.md, "Layers"): this replay layer (cassettes,
the response cache, identical requests in flight sharing one call, secrets scrubbing,
write-ahead), in front of the live layer (:mod:`.attempts`: limits and retries through
tenacity), in front of a backend (:mod:`.backend`: one attempt; litellm by default).

Lookup order per request: cassette (unless mode ``all``) -> cache (unless mode ``all``) ->
live call (unless replay-only). A live answer is written to the cassette (fsync'd) and the
cache the moment it arrives, before the caller sees it, so a kill -9 repeats at most the calls
truly in flight. Failed calls raise (:mod:`.errors`) and are never stored as answers. Every
record and message is scrubbed of secrets (:mod:`.secrets`).
"""

from __future__ import annotations

import asyncio
import os
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from harness.providers.attempts import LiveCaller
from harness.providers.backend import Backend
from harness.providers.backend import api_key as _api_key
from harness.providers.cache import ResponseCache, request_key
from harness.providers.cassette import (
    CASSETTE_VERSION,
    Cassette,
    cassette_path,
    default_cassette_dir,
    normalize_mode,
)
from harness.providers.errors import CassetteMiss
from harness.providers.limits import CassetteStore, Limits, LocalCassettes, LocalLimits
from harness.providers.registry import ModelRegistry, ModelSpec
from harness.providers.retry import RetryBudget, RetryPolicy
from harness.providers.secrets import Scrubber, install_log_scrubber
from harness.types import Completion, RenderedPrompt, Usage

__all__ = ["ProviderClient", "RetryBudget", "RetryPolicy"]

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
            ``$HARNESS_CASSETTE_DIR`` or the user's cassettes (the shipped ones are read
            beside them: :func:`~harness.providers.cassette.seed_cassettes`).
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
        backend: what sends one attempt (default :class:`~harness.providers.backends.
            ModelBackends`: each model's backend by the name its entry gives, ``litellm`` by
            default); ``router`` configures the default one only.

    Attributes:
        gate: ``gate(model)`` is called when an attempt holds its slot, right before it
            is sent; what it raises (a budget reached) ends the call unchanged, unretried.
        meter: ``meter(model, usd)`` is called with a live answer's cost while its attempt
            still holds its slot, so a budget that ``gate`` checks counts every finished
            attempt before the next one starts.
        on_attempt_failure: ``on_attempt_failure(model, meta, exc, attempt)`` is told of
            every failed live attempt (retried or not) with the request's ``meta``
            (the run records each in events.jsonl).
    """

    def __init__(self, registry: ModelRegistry, *, cassette_dir: str | os.PathLike[str] | None = None,
                 record_mode: str = "new_episodes", cache_dir: str | os.PathLike[str] | None = None,
                 use_cache: bool = True, offline: bool = False, retry: RetryPolicy | None = None,
                 retry_budget: RetryBudget | None = None, fsync: bool = True,
                 limits: Limits | None = None, cassettes: CassetteStore | None = None,
                 router: bool = True, backend: Backend | None = None) -> None:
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
        if backend is None:  # each model's backend by the name its entry gives (litellm)
            from harness.providers.backends import ModelBackends

            backend = ModelBackends(router=router)
        self.backend: Backend = backend
        self.live = LiveCaller(self.backend, self.limits, self.retry, self.retry_budget)
        self.gate: Any = None
        self.meter: Any = None
        self.on_attempt_failure: Any = None
        self._scrubbers: dict[str, Scrubber] = {}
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
        return _api_key(spec)

    def check_credentials(self, model_names: list[str]) -> None:
        """Raise MissingAPIKeyError for the first model whose key or header variable is unset
        (a backend without ``check_credentials`` needs none)."""
        check = getattr(self.backend, "check_credentials", None)
        for n in model_names:
            if check is not None:
                check(self.registry.get(n))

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
                    answer = await self._live(spec, messages, params, meta)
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
                    params: dict[str, Any], meta: Mapping[str, Any] | None = None
                    ) -> dict[str, Any]:
        """One live answer through the live layer (limits, retries, the backend), scrubbed:
        the caller, the cassette and the cache all see the same answer (an echoed key part
        never reaches decisions.jsonl either), so a replay equals the live run."""
        hook = self.on_attempt_failure
        observe = None if hook is None else (
            lambda exc, attempt: hook(spec.name, dict(meta or {}), exc, attempt))
        answer = await self.live.call(spec, messages, params, gate=self.gate, meter=self.meter,
                                      observe=observe)
        return self._scrubber(spec).scrub_obj(answer)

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
