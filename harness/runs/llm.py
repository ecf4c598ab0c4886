"""One LLM configuration for every experiment (issue 30): how LLM policies reach their models.

:class:`LLMConfig` is embedded in every experiment's configuration: ``harness run``
(:class:`~harness.openloop.config.RunConfig`, whose flat fields are its view),
``match``, ``tournament`` and ``humanai`` (:class:`~harness.closedloop.llm.LLMOptions`, which
extends it with the prompts' outcome model). Its :meth:`LLMConfig.client` is the one place a
:class:`~harness.providers.client.ProviderClient` is built, and
:meth:`LLMConfig.load_registry` the one place the run's overrides (concurrency, rate limits,
backend) are applied to the registry. The command-line options are declared once, in
:mod:`harness.commands.llmopts`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

RecordMode = Literal["none", "once", "new_episodes", "all"]


def record_mode_alias(value: Any) -> Any:
    """``new`` is short for ``new_episodes``; every other value as given (the validator of
    every configuration that takes a record mode)."""
    return "new_episodes" if value == "new" else value


class LLMConfig(BaseModel):
    """How LLM policies reach their models (every field has the project's default).

    Attributes:
        registry: the model registry YAML (default: scenarios/models.yaml, ``HARNESS_MODELS``).
        templates: an extra template directory.
        cassettes: the cassette directory (default: the user's, the shipped ones read too).
        record_mode: cassette mode (vcrpy's vocabulary).
        offline: cassettes only: no network call.
        use_cache: use the response cache (``--no-cache``: off).
        concurrency: requests in flight per model (default: the registry's).
        rpm, tpm: requests / tokens per minute per model (default: the registry's).
        max_cost: stop live calls beyond this many USD.
        allow_unpriced: with ``max_cost``, play live models whose price is unknown anyway.
        strict_protocol: read only bare-number answers (Fig. S8's strict protocol).
        check_endpoints: before playing, check each live model's endpoint and key.
        backend: the backend every model is sent through (default: each registry entry's
            ``backend``, ``litellm``; :mod:`harness.providers.backends`).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    registry: Path | None = None
    templates: Path | None = None
    cassettes: Path | None = None
    record_mode: RecordMode = "new_episodes"
    offline: bool = False
    use_cache: bool = True
    concurrency: int | None = Field(None, ge=1, le=10_000)
    rpm: int | None = Field(None, ge=1, le=10_000_000)
    tpm: int | None = Field(None, ge=1, le=10_000_000_000)
    max_cost: float | None = Field(None, ge=0.0, allow_inf_nan=False)
    allow_unpriced: bool = False
    strict_protocol: bool = False
    check_endpoints: bool = True
    backend: str | None = Field(None, min_length=1, max_length=100)

    @field_validator("record_mode", mode="before")
    @classmethod
    def _mode(cls, v: Any) -> Any:
        return record_mode_alias(v)

    def effective_record_mode(self) -> str:
        """``none`` when offline, else the record mode."""
        return "none" if self.offline else self.record_mode

    def cassette_dir(self) -> Path:
        """The cassette directory (the user's by default)."""
        from harness.providers.cassette import default_cassette_dir

        return Path(self.cassettes) if self.cassettes else default_cassette_dir()

    def overrides(self) -> dict[str, Any]:
        """The registry fields this configuration sets on every model."""
        return {k: v for k, v in (("concurrency", self.concurrency), ("rpm", self.rpm),
                                  ("tpm", self.tpm), ("backend", self.backend))
                if v is not None}

    def apply(self, registry: Any) -> Any:
        """``registry`` with this configuration's overrides on every model.

        Raises:
            RegistryError: an override is invalid; UnknownBackend: ``backend`` is unknown.
        """
        if self.backend is not None:
            from harness.providers.backends import backend_factory

            backend_factory(self.backend)  # an unknown name fails before any call
        ov = self.overrides()
        return registry.with_overrides(**ov) if ov else registry

    def load_registry(self) -> Any:
        """The model registry with this configuration's overrides (:meth:`apply`)."""
        from harness.providers.registry import load_registry

        return self.apply(load_registry(self.registry))

    def client(self, registry: Any = None, **kw: Any):
        """The :class:`~harness.providers.client.ProviderClient` of this configuration: the
        one place one is built (``kw``: an executor's limits and cassettes, a test's retry).

        Args:
            registry: the registry to serve (default: :meth:`load_registry`).
        """
        from harness.providers.client import ProviderClient

        return ProviderClient(registry if registry is not None else self.load_registry(),
                              cassette_dir=self.cassette_dir(),
                              record_mode=self.effective_record_mode(), offline=self.offline,
                              use_cache=self.use_cache, **kw)


#: The LLMConfig fields, for the configurations that embed it.
LLM_FIELDS: tuple[str, ...] = tuple(LLMConfig.model_fields)

__all__ = ["LLM_FIELDS", "LLMConfig", "RecordMode", "record_mode_alias"]
