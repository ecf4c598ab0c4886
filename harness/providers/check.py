"""Preflight of the registry's models: credentials present, endpoint reachable (no key sent)."""

from __future__ import annotations

import os
from dataclasses import dataclass

from harness.providers.registry import ModelSpec

#: Default endpoints of litellm providers, for the reachability probe when api_base is unset.
PROVIDER_BASES: dict[str, str] = {
    "openai": "https://api.openai.com/v1",
    "deepseek": "https://api.deepseek.com",
    "gemini": "https://generativelanguage.googleapis.com/v1beta",
    "together_ai": "https://api.together.xyz/v1",
    "volcengine": "https://ark.cn-beijing.volces.com/api/v3",
    "anthropic": "https://api.anthropic.com/v1",
    "mistral": "https://api.mistral.ai/v1",
    "groq": "https://api.groq.com/openai/v1",
    "openrouter": "https://openrouter.ai/api/v1",
    "ollama": "http://127.0.0.1:11434",
    "ollama_chat": "http://127.0.0.1:11434",
}


@dataclass(frozen=True)
class CheckResult:
    """Outcome of checking one model. ``key_status``: ``ok``, ``missing`` or ``not needed``."""

    name: str
    key_status: str
    key_env: str | None
    endpoint: str | None
    reachable: bool | None
    detail: str

    @property
    def ok(self) -> bool:
        return self.key_status != "missing" and self.reachable is not False


def endpoint_of(spec: ModelSpec) -> str | None:
    """The model's api_base or its provider's default endpoint (``None`` if unknown)."""
    return spec.api_base or PROVIDER_BASES.get(spec.provider)


def check_model(spec: ModelSpec, *, probe: bool = True, timeout_s: float = 3.0) -> CheckResult:
    """Check credentials and (optionally) probe ``GET <endpoint>/models`` without any key.

    Any HTTP answer (even 401/404) means the endpoint is reachable; the key is never sent.
    """
    if spec.api_key_env is None:
        key_status = "not needed"
    else:
        key_status = "ok" if os.environ.get(spec.api_key_env) else "missing"
    base = endpoint_of(spec)
    if not probe:
        return CheckResult(spec.name, key_status, spec.api_key_env, base, None, "not probed")
    if base is None:
        return CheckResult(spec.name, key_status, spec.api_key_env, None, None,
                           f"no known endpoint for provider {spec.provider!r}")
    import httpx

    url = base.rstrip("/") + "/models"
    try:
        r = httpx.get(url, timeout=timeout_s, follow_redirects=False)
        return CheckResult(spec.name, key_status, spec.api_key_env, base, True, f"HTTP {r.status_code}")
    except httpx.HTTPError as exc:
        return CheckResult(spec.name, key_status, spec.api_key_env, base, False,
                           f"{type(exc).__name__}: {exc}"[:200])
