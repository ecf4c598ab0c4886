"""Models with several deployments, served through litellm's ``Router``.

A registry model that lists ``deployments`` (:class:`~harness.providers.registry.Deployment`)
is one litellm model group named after the model: ``Router(model_list=[...])`` with one entry
per deployment whose key (and header variables) are set. The Router spreads requests over the
deployments (``routing``, ``weight``), leaves a deployment that fails out for ``cooldown_s``
(``allowed_fails=0``) and retries the request on another one; deployments of a higher
``order`` serve only when every lower one failed. Errors that another deployment cannot fix
(a rejected request, a prompt that is too long) are not retried there. Whatever the Router
finally raises goes through the client's own classification and retry rules
(:mod:`harness.providers.retry`), exactly as a single endpoint's errors do.

The Router costs CPU: about 5 ms per call more than a bare ``litellm.acompletion`` here
(docs/benchmarks.md), so models with one endpoint never go through it.
"""

from __future__ import annotations

import os
from typing import Any

from harness.providers.errors import MissingAPIKeyError
from harness.providers.registry import ModelSpec
from harness.providers.secrets import register_secret


def deployment_list(spec: ModelSpec) -> tuple[list[dict[str, Any]], list[str]]:
    """litellm ``model_list`` entries of a model's usable deployments, and why the others are
    left out (a key or header variable unset).

    Raises:
        MissingAPIKeyError: no deployment is usable (names the first missing variable).
    """
    out: list[dict[str, Any]] = []
    skipped: list[str] = []
    first_missing: MissingAPIKeyError | None = None
    for i, d in enumerate(spec.served()):
        try:
            key = None
            if d.api_key_env is not None:
                key = os.environ.get(d.api_key_env)
                if not key:
                    raise MissingAPIKeyError(spec.name, d.api_key_env)
                register_secret(key)
            headers = spec.resolve_headers(d.headers)
        except MissingAPIKeyError as exc:
            first_missing = first_missing or exc
            skipped.append(f"deployment {i + 1}: {exc}")
            continue
        params: dict[str, Any] = {"model": d.litellm_model, "api_key": key or "no-key",
                                  "timeout": spec.timeout_s, "max_retries": 0, "order": d.order,
                                  "weight": d.weight}
        if d.api_base:
            params["api_base"] = d.api_base
        if headers:
            params["extra_headers"] = headers
        for name, value in (("rpm", d.rpm), ("tpm", d.tpm),
                            ("max_parallel_requests", d.max_parallel)):
            if value is not None:
                params[name] = value
        out.append({"model_name": spec.name, "litellm_params": params,
                    "model_info": {"id": f"{spec.name}#{i + 1}"}})
    if not out:
        assert first_missing is not None
        raise first_missing
    return out, skipped


def build_router(spec: ModelSpec) -> Any:
    """A litellm ``Router`` serving ``spec``'s deployments as the model group ``spec.name``."""
    from harness.providers.lite import litellm_module

    litellm_module()  # configured (quiet, local price map, lean) before the Router exists
    from litellm import Router
    from litellm.types.router import RetryPolicy

    model_list, _ = deployment_list(spec)
    others = max(len(model_list) - 1, 0)
    # a failing deployment is retried on another one at once; errors no deployment can fix
    # are not retried by the Router (the client's own rules decide about them)
    policy = RetryPolicy(BadRequestErrorRetries=0, ContentPolicyViolationErrorRetries=0,
                         AuthenticationErrorRetries=others, TimeoutErrorRetries=others,
                         RateLimitErrorRetries=others, InternalServerErrorRetries=others)
    return Router(model_list=model_list, routing_strategy=spec.routing, num_retries=others,
                  retry_policy=policy, allowed_fails=0, cooldown_time=spec.cooldown_s,
                  retry_after=0, timeout=spec.timeout_s, set_verbose=False)


def answered_by(resp: Any) -> str | None:
    """The api_base (or model id) of the deployment that answered a Router response."""
    hidden = getattr(resp, "_hidden_params", None) or {}
    return hidden.get("api_base") or hidden.get("model_id")
