"""Errors raised by the provider layer. Every message names the model (and the variable)."""

from __future__ import annotations


class ProviderError(RuntimeError):
    """Base class of the provider layer's errors."""


class RegistryError(ProviderError, ValueError):
    """The model registry file is invalid, or a selector names an unknown model."""


class MissingAPIKeyError(ProviderError):
    """The environment variable holding a model's API key is unset or empty."""

    def __init__(self, model: str, env_var: str) -> None:
        super().__init__(
            f"model {model!r}: API key missing - set the environment variable {env_var} "
            "(see scenarios/models.yaml, field api_key_env)"
        )
        self.model = model
        self.env_var = env_var


class ProviderAuthError(ProviderError):
    """The provider rejected the credentials (401/403). Never retried."""


class ProviderBadRequestError(ProviderError):
    """The provider rejected the request itself (400/404/422). Never retried."""


class ProviderCallError(ProviderError):
    """A call failed after all retries (rate limits, 5xx, timeouts, dropped connections)."""


class CassetteMiss(ProviderError, LookupError):
    """Replay-only mode and the request is not in the cassette."""
