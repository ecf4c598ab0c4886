"""Model registry: ``scenarios/models.yaml``, validated with pydantic.

Each entry names one model the harness can evaluate (the paper evaluates five, Supp. Note 3),
how litellm reaches it, its sampling parameters, prices and concurrency limits.
"""

from __future__ import annotations

import fnmatch
import os
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from harness.providers.errors import RegistryError

#: Environment variable overriding the registry path.
REGISTRY_ENV = "HARNESS_MODELS"
#: Default registry: the repository's scenarios/models.yaml.
DEFAULT_REGISTRY_PATH = Path(__file__).resolve().parents[2] / "scenarios" / "models.yaml"


class Prices(BaseModel):
    """Price override, USD per 1M tokens (replaces litellm's price map when given)."""

    model_config = ConfigDict(extra="forbid")

    input: float = Field(ge=0)
    output: float = Field(ge=0)


class ModelSpec(BaseModel):
    """One model of the registry.

    Attributes:
        name: the harness's name of the model (used in cassette file names and reports).
        litellm_model: litellm model id, ``<provider>/<model>``.
        api_base: endpoint URL; ``None`` means the provider's default.
        api_key_env: environment variable holding the key; ``None`` for keyless local servers.
        params: request parameters passed to litellm (temperature, max_tokens, reasoning_effort...).
        prices: optional price override in USD per 1M input / output tokens.
        concurrency: maximum requests in flight for this model.
        rpm, tpm: optional requests / tokens per minute limits.
        timeout_s: per-attempt request timeout in seconds.
        mock: served by the local fake server; excluded from the selector ``all``.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
    litellm_model: str = Field(min_length=3)
    api_base: str | None = None
    api_key_env: str | None = None
    params: dict[str, Any] = Field(default_factory=dict)
    prices: Prices | None = None
    concurrency: int = Field(default=32, ge=1)
    rpm: int | None = Field(default=None, ge=1)
    tpm: int | None = Field(default=None, ge=1)
    timeout_s: float = Field(default=60.0, gt=0)
    mock: bool = False
    description: str | None = None

    @field_validator("litellm_model")
    @classmethod
    def _has_provider(cls, v: str) -> str:
        if "/" not in v:
            raise ValueError("must be '<provider>/<model>' (e.g. 'openai/gpt-5.4-mini')")
        return v

    @field_validator("params")
    @classmethod
    def _no_secrets_in_params(cls, v: dict[str, Any]) -> dict[str, Any]:
        bad = {"api_key", "api_base", "model", "messages"} & set(v)
        if bad:
            raise ValueError(
                f"params may not contain {sorted(bad)}: keys go in api_key_env, the URL in api_base"
            )
        return v

    @property
    def provider(self) -> str:
        """litellm provider prefix (``openai``, ``deepseek``...)."""
        return self.litellm_model.split("/", 1)[0]


class ModelRegistry(BaseModel):
    """The whole registry: an ordered list of models, unique names."""

    model_config = ConfigDict(extra="forbid")

    models: list[ModelSpec]
    source: str | None = Field(default=None, exclude=True)

    @model_validator(mode="after")
    def _unique_names(self) -> ModelRegistry:
        seen: set[str] = set()
        for m in self.models:
            if m.name in seen:
                raise ValueError(f"duplicate model name {m.name!r}")
            seen.add(m.name)
        return self

    def names(self) -> list[str]:
        """All model names, in file order."""
        return [m.name for m in self.models]

    def get(self, name: str) -> ModelSpec:
        """The model called ``name``; raises :class:`RegistryError` listing the known names."""
        for m in self.models:
            if m.name == name:
                return m
        raise RegistryError(
            f"unknown model {name!r} in {self.source or 'registry'}; known: {', '.join(self.names())}"
        )


def _loc(err: dict[str, Any], data: Any) -> str:
    """Human-readable location of a pydantic error: ``models[2] (gpt-5.4-mini).concurrency``."""
    parts: list[str] = []
    loc = list(err.get("loc", ()))
    node = data
    for i, p in enumerate(loc):
        if isinstance(p, int):
            label = f"[{p}]"
            try:
                node = node[p]
                if i == 1 and isinstance(node, dict) and "name" in node:
                    label += f" ({node['name']})"
            except (IndexError, KeyError, TypeError):
                node = None
            parts.append(label)
        else:
            try:
                node = node[p] if isinstance(node, dict) else None
            except (KeyError, TypeError):
                node = None
            parts.append(("." if parts else "") + str(p))
    return "".join(parts) or "<root>"


def registry_from_dict(data: Any, source: str = "<dict>") -> ModelRegistry:
    """Validate a parsed registry document; errors name the file and the field."""
    if isinstance(data, list):
        data = {"models": data}
    if not isinstance(data, dict):
        raise RegistryError(f"{source}: expected a mapping with a 'models' list")
    try:
        reg = ModelRegistry.model_validate(data)
    except ValidationError as exc:
        lines = [f"{source}: invalid model registry:"]
        for e in exc.errors():
            lines.append(f"  {_loc(e, data)}: {e['msg']}")
        raise RegistryError("\n".join(lines)) from None
    reg.source = source
    return reg


def load_registry(path: str | os.PathLike[str] | None = None) -> ModelRegistry:
    """Load and validate the model registry.

    Args:
        path: YAML file; default ``$HARNESS_MODELS`` or the repository's scenarios/models.yaml.

    Raises:
        RegistryError: unreadable file, bad YAML or invalid entries (message names file, field).
    """
    p = Path(path or os.environ.get(REGISTRY_ENV) or DEFAULT_REGISTRY_PATH)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise RegistryError(f"{p}: cannot read model registry: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise RegistryError(f"{p}:{where} invalid YAML: {exc}") from None
    return registry_from_dict(data, source=str(p))


def select_models(registry: ModelRegistry, spec: str) -> list[ModelSpec]:
    """Models matching a selector.

    Args:
        registry: the registry.
        spec: ``all`` (every non-mock model), or comma-separated names and fnmatch globs
            (``gpt-*,mock-*``). Order follows the registry; duplicates removed.

    Raises:
        RegistryError: a name or glob matches nothing; the message lists the known names.
    """
    wanted: list[str] = []
    for tok in (t.strip() for t in spec.split(",")):
        if not tok:
            continue
        if tok == "all":
            hits = [m.name for m in registry.models if not m.mock]
        else:
            hits = [m.name for m in registry.models if fnmatch.fnmatchcase(m.name, tok)]
        if not hits:
            raise RegistryError(
                f"no model matches {tok!r} in {registry.source or 'registry'}; "
                f"known: {', '.join(registry.names())}"
            )
        wanted.extend(hits)
    if not wanted:
        raise RegistryError(f"empty model selector; known: {', '.join(registry.names())}")
    chosen = set(wanted)
    return [m for m in registry.models if m.name in chosen]
