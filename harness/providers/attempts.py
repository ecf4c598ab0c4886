"""The live layer: a model's limits and the retries, between the replay layer and a backend.

:class:`LiveCaller` turns one request into attempts of a :class:`~harness.providers.backend.
Backend`, each holding a slot of the model's limits (:mod:`.limits`: concurrency, rpm / tpm,
a 429's cool-down), retried through `tenacity <https://tenacity.readthedocs.io>`_ by the rules
of :mod:`.retry`: exponential backoff with jitter, the server's Retry-After honoured (and
cooling the whole model down), at most ``max_attempts`` attempts and ``max_wait_s`` of waiting
per call, a deadline over a call's attempts (``deadline_timeouts`` x ``timeout_s``), a per-run
:class:`~harness.providers.retry.RetryBudget`, and a short bounded retry of a refused
connection. A model whose first attempts all time out (``stall_attempts`` of them, no answer
yet) is refused as stalled (:class:`~harness.providers.errors.EndpointStalledError`), every
later call of it at once. A failure that ends a call becomes a harness error
(:func:`failure`), naming the model with the provider's message scrubbed.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from typing import Any

from tenacity import AsyncRetrying, RetryCallState

from harness.providers.backend import Answer, Backend
from harness.providers.errors import (
    ContextLengthError,
    EndpointStalledError,
    EndpointUnreachableError,
    ModelNotFoundError,
    ProviderAuthError,
    ProviderBadRequestError,
    ProviderCallError,
    ProviderConfigError,
    ProviderError,
    ProviderResponseError,
)
from harness.providers.limits import Limits, ModelLimits
from harness.providers.registry import ModelSpec
from harness.providers.response import litellm_failure_reason
from harness.providers.retry import (
    RETRIED_KINDS,
    RetryBudget,
    RetryPolicy,
    classify,
    retry_after_s,
    status_of,
)
from harness.providers.secrets import scrub

#: Longest provider message kept in an error (characters).
DETAIL_CHARS = 600

Gate = Callable[[str], None]
Meter = Callable[[str, float | None], None]
Observe = Callable[[Exception, int], None]


class _Gated(Exception):
    """What the client's gate raised, carried past the retry rules."""

    def __init__(self, error: Exception) -> None:
        super().__init__(str(error))
        self.error = error


class _CallRetries:
    """tenacity's ``retry`` / ``wait`` / ``stop`` of one call, and why it stopped."""

    def __init__(self, policy: RetryPolicy, budget: RetryBudget,
                 deadline_s: float = float("inf")) -> None:
        self.policy, self.budget = policy, budget
        self.refused = 0  # refused connections so far
        self.why: str | None = None
        self.deadline_s = deadline_s
        self.attempt_s = 0.0  # time spent in attempts so far

    def retry(self, rs: RetryCallState) -> bool:
        exc = rs.outcome.exception() if rs.outcome is not None else None
        return (isinstance(exc, Exception) and not isinstance(exc, _Gated | ProviderError)
                and classify(exc) in RETRIED_KINDS)

    def wait(self, rs: RetryCallState) -> float:
        exc = rs.outcome.exception() if rs.outcome is not None else None
        if exc is not None and classify(exc) == "unreachable":
            self.refused += 1
            return self.policy.refused_backoff_s(self.refused)
        return self.policy.backoff_s(rs.attempt_number, exc)

    def stop(self, rs: RetryCallState) -> bool:
        p, n, budget = self.policy, rs.attempt_number, self.budget
        if self.refused >= p.max_refused_attempts:
            self.why = f"{n} attempt(s), {self.refused} refused, the per-call maximum"
        elif n >= p.max_attempts:
            self.why = f"{n} attempt(s), the per-call maximum"
        elif self.attempt_s >= self.deadline_s:
            self.why = (f"{n} attempt(s) in {self.attempt_s:.0f} s, the per-call deadline "
                        f"({p.deadline_timeouts:g} x timeout_s)")
        elif rs.idle_for + (rs.upcoming_sleep or 0.0) > p.max_wait_s:
            self.why = f"{n} attempt(s) and {rs.idle_for:.0f} s of backoff, the per-call cap"
        elif not budget.try_spend():
            self.why = (f"{n} attempt(s); the run's retry budget is spent "
                        f"({budget.retries} retries for {budget.calls} calls)")
        return self.why is not None


class LiveCaller:
    """Live calls of a client: limits and retries around a backend's attempts.

    Args:
        backend: sends one attempt (:class:`~harness.providers.backend.LiteLLMBackend`).
        limits: where each model's concurrency and rate limits are held.
        policy: the per-call retry rule.
        budget: the per-run retry budget (one per client).
        sleep: the backoff's sleep (tests may count or shorten it).
    """

    def __init__(self, backend: Backend, limits: Limits, policy: RetryPolicy,
                 budget: RetryBudget, *,
                 sleep: Callable[[float], Awaitable[None]] = asyncio.sleep) -> None:
        self.backend, self.limits = backend, limits
        self.policy, self.budget = policy, budget
        self.sleep = sleep
        #: models that answered at least once; model -> timed-out attempts before that
        self._answered: set[str] = set()
        self._timeouts: dict[str, int] = {}
        self._stalled: dict[str, str] = {}  # model -> why it was refused

    def _stall(self, spec: ModelSpec, exc: BaseException) -> None:
        """Count a timed-out attempt of a model that never answered; refuse the model once
        ``stall_attempts`` of them are seen."""
        from harness.providers.retry import failure_kind

        if spec.name in self._answered or failure_kind(exc) != "timeout":
            return
        n = self._timeouts[spec.name] = self._timeouts.get(spec.name, 0) + 1
        if n >= self.policy.stall_attempts and spec.name not in self._stalled:
            where = f"model {spec.name!r} ({spec.litellm_model}"
            where += f" at {scrub(spec.api_base)})" if spec.api_base else ")"
            self._stalled[spec.name] = (
                f"{where}: stalled: none of its first {n} attempts answered within "
                f"timeout_s = {spec.timeout_s:g} s (the endpoint accepts connections but "
                "does not answer); refused. Check the server, or raise timeout_s in the "
                "registry if the model is that slow")

    async def call(self, spec: ModelSpec, messages: list[dict[str, Any]],
                   params: dict[str, Any], *, gate: Gate | None = None,
                   meter: Meter | None = None,
                   observe: Observe | None = None) -> dict[str, Any]:
        """Answer one request live: attempts until one succeeds or the retry rules stop.

        ``gate(model)`` runs when an attempt holds its slot, right before it is sent; what it
        raises ends the call unchanged. ``meter(model, usd)`` gets a live answer's cost while
        its attempt still holds its slot. ``observe(exc, attempt)`` is told of every failed
        attempt (retried or the last), as the backend raised it.

        Returns:
            The backend's answer with ``latency_s``, ``retries`` and ``failed_cost_usd``.

        Raises:
            ProviderError: the mapped failure (:func:`failure`); what ``gate`` raised.
        """
        if spec.name in self._stalled:  # refused: no attempt any more
            raise EndpointStalledError(self._stalled[spec.name], model=spec.name)
        limiter = self.limits.for_model(spec)
        self.budget.started()
        rules = _CallRetries(self.policy, self.budget, self.policy.deadline_s(spec.timeout_s))
        retrying = AsyncRetrying(retry=rules.retry, wait=rules.wait, stop=rules.stop,
                                 sleep=self.sleep, reraise=True)
        t0 = time.perf_counter()
        attempts = 0
        try:
            async for attempt in retrying:
                with attempt:
                    attempts = attempt.retry_state.attempt_number
                    if spec.name in self._stalled:
                        raise EndpointStalledError(self._stalled[spec.name], model=spec.name,
                                                   attempts=attempts - 1)
                    answer = await self._attempt(spec, limiter, messages, params, gate,
                                                 meter, rules)
                    self._answered.add(spec.name)
                outcome = attempt.retry_state.outcome
                if outcome is not None and outcome.failed:
                    exc = outcome.exception()
                    if isinstance(exc, Exception) and not isinstance(exc, _Gated
                                                                      | EndpointStalledError):
                        if not isinstance(exc, ProviderError):
                            self._stall(spec, exc)
                        if observe is not None:
                            observe(exc, attempts)
                    if spec.name in self._stalled:
                        raise EndpointStalledError(self._stalled[spec.name], model=spec.name,
                                                   attempts=attempts)
        except (asyncio.CancelledError, KeyboardInterrupt):
            raise
        except _Gated as g:
            raise g.error from None
        except Exception as exc:  # noqa: BLE001 - every failure is classified
            raise failure(spec, classify(exc), exc, attempts, why=rules.why) from None
        latency = time.perf_counter() - t0
        u = answer["usage"]
        limiter.add_tokens(u["prompt_tokens"] + u["completion_tokens"])
        out: dict[str, Any] = dict(answer)
        out.update(latency_s=latency, retries=attempts - 1, failed_cost_usd=0.0)
        return out

    async def _attempt(self, spec: ModelSpec, limiter: ModelLimits, messages: list[dict[str, Any]],
                       params: dict[str, Any], gate: Gate | None, meter: Meter | None,
                       rules: _CallRetries | None = None) -> Answer:
        try:
            async with limiter.slot():
                if gate is not None:
                    try:
                        gate(spec.name)
                    except Exception as exc:  # noqa: BLE001 - not a provider failure
                        raise _Gated(exc) from None
                if spec.name in self._stalled:  # refused while this attempt was queued
                    raise EndpointStalledError(self._stalled[spec.name], model=spec.name)
                t0 = time.perf_counter()  # the deadline counts time on the wire, not queued
                try:
                    answer = await self.backend.generate(spec, messages, params)
                finally:
                    if rules is not None:
                        rules.attempt_s += time.perf_counter() - t0
                if meter is not None:
                    meter(spec.name, answer.get("cost_usd"))
                return answer
        except _Gated:
            raise
        except Exception as exc:
            ra = retry_after_s(exc)
            if ra is not None and status_of(exc) == 429:  # no attempt of the model before it
                limiter.cool_down(min(ra, self.policy.max_retry_after_s))
            raise


def failure(spec: ModelSpec, kind: str, exc: BaseException, attempts: int, *,
            why: str | None = None) -> ProviderError:
    """The harness error for a failed call (names the model; the provider's message scrubbed).
    A harness error (a missing key, a bad header value, a backend's own) passes unchanged."""
    if isinstance(exc, ProviderError) and not isinstance(exc, ProviderResponseError):
        return exc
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
            f"api_base, headers and params in the registry. Not retried. {detail}", model=m)
    if kind == "unreachable":
        return EndpointUnreachableError(
            f"{where}: endpoint unreachable (connection refused or unknown host) after "
            f"{why or f'{attempts} attempt(s)'}; is the server running? (harness models check "
            f"{spec.name})", model=m, attempts=attempts)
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


__all__ = ["DETAIL_CHARS", "LiveCaller", "failure"]
