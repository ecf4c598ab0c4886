"""litellm, imported lazily and configured once for the harness.

Importing litellm takes seconds and would download its price map unless
``LITELLM_LOCAL_MODEL_COST_MAP`` is set, which :func:`litellm_module` does first.

**Lean mode** (on unless ``HARNESS_LITELLM_LEAN=0``): the harness keeps its own accounting
(tokens and cost from the registry's prices, :mod:`.accounting`) and registers no litellm
callbacks, so two pieces of litellm's per-call bookkeeping do work nobody reads
(benchmarks/bench_providers.py, docs/providers.md "Performance"):

- the cost stamped into every response's ``_hidden_params`` (litellm's
  ``Logging.response_cost_calculator``, about 0.4 ms of CPU per call here);
- the success-logging task scheduled after every call (``litellm.utils.dispatch_success_logging``:
  it builds litellm's standard logging payload for callbacks, about 0.4 ms).

Both are replaced by wrappers that return at once *while no litellm callback is registered*
and call litellm's own code otherwise, so registering a callback (a user's Langfuse logger,
say) brings litellm's behaviour back unchanged. A litellm release that renames either hook
leaves it as is (nothing breaks, the saving is lost; the benchmark shows it).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable
from typing import Any

log = logging.getLogger(__name__)

#: Environment switch of lean mode (``0`` turns it off).
LEAN_ENV = "HARNESS_LITELLM_LEAN"

_LITELLM: Any = None
_LEAN: dict[str, bool] = {}


def litellm_module() -> Any:
    """Import and configure litellm once (local price map, no telemetry, quiet logs, lean)."""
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
        if os.environ.get(LEAN_ENV, "1") != "0":
            enable_lean_mode()
    return _LITELLM


def warm_up(litellm_models: Iterable[str]) -> None:
    """Run litellm's one-time first-call work now: one ``mock_response`` completion per
    provider (no network, no key, no callback: lean mode registers none).

    litellm's first call of a provider imports and builds its handler's modules and pydantic
    models, about 0.3 s here, in the default executor's thread while the call holds its slot;
    32 first calls at once held 32 slots for 0.3 s each (docs/benchmarks.md, "Throughput").
    Called before the play clock starts and before workers are forked (they inherit it).
    A provider whose mock call fails is skipped (its first real call does the work).
    """
    litellm = litellm_module()
    done: set[str] = set()
    for model in litellm_models:
        provider = model.split("/", 1)[0] if "/" in model else model
        if provider in done:
            continue
        done.add(provider)
        try:
            litellm.completion(model=model, messages=[{"role": "user", "content": "warm-up"}],
                               mock_response="ok", api_key="warm-up", max_retries=0)
        except Exception as exc:  # noqa: BLE001 - only a head start; the real call decides
            log.debug("litellm warm-up of %s failed: %s", model, exc)


def _has_callbacks(litellm: Any) -> bool:
    return any(getattr(litellm, n, None) for n in (
        "callbacks", "success_callback", "_async_success_callback", "failure_callback",
        "_async_failure_callback", "service_callback", "input_callback"))


def enable_lean_mode() -> dict[str, bool]:
    """Switch off litellm's per-call cost stamping and success logging while no litellm
    callback is registered (idempotent). Returns which hooks were replaced."""
    litellm = _LITELLM
    if litellm is None:
        litellm_module()
        return dict(_LEAN)
    if _LEAN:
        return dict(_LEAN)
    try:
        from litellm.litellm_core_utils import litellm_logging

        original_cost = litellm_logging.Logging.response_cost_calculator

        def response_cost_calculator(self: Any, *args: Any, **kwargs: Any) -> float | None:
            if _has_callbacks(litellm):
                return original_cost(self, *args, **kwargs)
            return None

        response_cost_calculator.__wrapped__ = original_cost  # type: ignore[attr-defined]
        litellm_logging.Logging.response_cost_calculator = response_cost_calculator
        _LEAN["response_cost_calculator"] = True
    except (ImportError, AttributeError):
        log.debug("litellm lean mode: no Logging.response_cost_calculator in this release")
        _LEAN["response_cost_calculator"] = False
    try:
        import litellm.utils as litellm_utils

        original_dispatch = litellm_utils.dispatch_success_logging

        def dispatch_success_logging(*args: Any, **kwargs: Any) -> None:
            if _has_callbacks(litellm):
                return original_dispatch(*args, **kwargs)
            return None

        dispatch_success_logging.__wrapped__ = original_dispatch  # type: ignore[attr-defined]
        litellm_utils.dispatch_success_logging = dispatch_success_logging
        _LEAN["dispatch_success_logging"] = True
    except (ImportError, AttributeError):
        log.debug("litellm lean mode: no utils.dispatch_success_logging in this release")
        _LEAN["dispatch_success_logging"] = False
    return dict(_LEAN)


def disable_lean_mode() -> None:
    """Put litellm's own hooks back (benchmarks compare both; ``enable_lean_mode`` re-applies)."""
    if _LITELLM is None:
        litellm_module()  # imports (and enables) first, so that there is something to undo
    if not _LEAN:
        return
    import litellm.utils as litellm_utils
    from litellm.litellm_core_utils import litellm_logging

    for owner, name in ((litellm_logging.Logging, "response_cost_calculator"),
                        (litellm_utils, "dispatch_success_logging")):
        fn = getattr(owner, name, None)
        original = getattr(fn, "__wrapped__", None)
        if original is not None:
            setattr(owner, name, original)
    _LEAN.clear()


def lean_hooks() -> dict[str, bool]:
    """Which litellm hooks lean mode replaced (empty when it is off)."""
    return dict(_LEAN)
