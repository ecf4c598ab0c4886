"""Preflight of the registry's models: credentials present, endpoint reachable (no key sent).

:func:`endpoint_up` is the one definition of the endpoint probe (the open loop's preflight
uses it too).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from harness.providers.registry import ModelSpec
from harness.providers.secrets import scrub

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


def probe_url(base: str, timeout_s: float = 1.0) -> tuple[bool, str]:
    """``GET <base>/models`` without any key: ``(reachable, detail)``.

    Any HTTP answer (even 401 / 404) means the endpoint is reachable. No redirect is followed.
    """
    import httpx

    url = base.rstrip("/") + "/models"
    try:
        r = httpx.get(url, timeout=timeout_s, follow_redirects=False)
        return True, f"HTTP {r.status_code}"
    except (httpx.HTTPError, ValueError) as exc:  # ValueError: a URL httpx cannot parse
        return False, scrub(" ".join(f"{type(exc).__name__}: {exc}".split()))[:200]


def endpoint_up(api_base: str | None, timeout_s: float = 1.0) -> bool:
    """Whether ``api_base`` answers an HTTP request (``False`` when it is ``None``)."""
    if not api_base:
        return False
    return probe_url(api_base, timeout_s)[0]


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
    """Check credentials (key and header variables) and optionally probe the endpoint."""
    missing = [n for n in spec.env_names() if not os.environ.get(n)]
    optional = {h.env for h in spec.headers.values() if not isinstance(h, str) and h.optional}
    missing = [n for n in missing if n not in optional]
    if not spec.env_names():
        key_status = "not needed"
    else:
        key_status = "missing" if missing else "ok"
    key_env = ", ".join(missing) if missing else spec.api_key_env
    base = endpoint_of(spec)
    if not probe:
        return CheckResult(spec.name, key_status, key_env, base, None, "not probed")
    if base is None:
        return CheckResult(spec.name, key_status, key_env, None, None,
                           f"no known endpoint for provider {spec.provider!r}")
    ok, detail = probe_url(base, timeout_s)
    return CheckResult(spec.name, key_status, key_env, base, ok, detail)
