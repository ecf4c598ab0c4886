"""harness.providers: model registry, the client (replay layer -> live layer -> backend), cache,
cassettes, retries (docs/providers.md). The fake server is in :mod:`harness.testing`.

Nothing here imports litellm at import time. Errors come in two families
(:mod:`harness.providers.errors`): :class:`ProviderFatalError` stops a model's conditions,
:class:`ProviderCallError` fails one call (record a failed decision).
"""

from harness.providers.backend import Backend, LiteLLMBackend
from harness.providers.cache import ResponseCache, request_key
from harness.providers.cassette import (
    RECORD_MODES,
    Cassette,
    cassette_coverage,
    compress_cassettes,
    read_cassette,
)
from harness.providers.check import endpoint_up
from harness.providers.client import ProviderClient
from harness.providers.errors import (
    FATAL_ERRORS,
    PER_CALL_ERRORS,
    CassetteDamagedError,
    CassetteMiss,
    ContextLengthError,
    EndpointUnreachableError,
    MissingAPIKeyError,
    ModelNotFoundError,
    ProviderAuthError,
    ProviderBadRequestError,
    ProviderCallError,
    ProviderConfigError,
    ProviderError,
    ProviderFatalError,
    ProviderResponseError,
    RegistryError,
)
from harness.providers.registry import ModelRegistry, ModelSpec, load_registry, select_models
from harness.providers.retry import RetryBudget, RetryPolicy
from harness.providers.secrets import scrub

__all__ = [
    "FATAL_ERRORS", "PER_CALL_ERRORS", "RECORD_MODES", "Backend", "Cassette",
    "CassetteDamagedError", "CassetteMiss", "ContextLengthError", "EndpointUnreachableError",
    "LiteLLMBackend", "MissingAPIKeyError", "ModelNotFoundError", "ModelRegistry", "ModelSpec",
    "ProviderAuthError", "ProviderBadRequestError", "ProviderCallError", "ProviderClient",
    "ProviderConfigError", "ProviderError", "ProviderFatalError", "ProviderResponseError",
    "RegistryError", "ResponseCache", "RetryBudget", "RetryPolicy", "cassette_coverage",
    "compress_cassettes", "endpoint_up", "load_registry", "read_cassette", "request_key", "scrub",
    "select_models",
]
