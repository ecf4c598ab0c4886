"""harness.providers: model registry, litellm client, cache, cassettes, retries, fake server.

Nothing here imports litellm at import time.
"""

from harness.providers.cache import ResponseCache, request_key
from harness.providers.cassette import RECORD_MODES, Cassette, cassette_coverage, read_cassette
from harness.providers.client import ModelStats, ProviderClient, RetryPolicy
from harness.providers.errors import (
    CassetteMiss,
    MissingAPIKeyError,
    ProviderAuthError,
    ProviderBadRequestError,
    ProviderCallError,
    ProviderError,
    RegistryError,
)
from harness.providers.registry import ModelRegistry, ModelSpec, load_registry, select_models

__all__ = [
    "RECORD_MODES", "Cassette", "CassetteMiss", "MissingAPIKeyError", "ModelRegistry", "ModelSpec",
    "ModelStats", "ProviderAuthError", "ProviderBadRequestError", "ProviderCallError",
    "ProviderClient", "ProviderError", "RegistryError", "ResponseCache", "RetryPolicy",
    "cassette_coverage", "load_registry", "read_cassette", "request_key", "select_models",
]
