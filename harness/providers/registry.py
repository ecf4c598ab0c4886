"""Model registry: ``scenarios/models.yaml``, validated with pydantic.

Each entry names one model the harness can evaluate (the paper evaluates five, Supp. Note 3),
how litellm reaches it, its sampling parameters, prices and limits. The file is loaded by a
bounded YAML reader (:mod:`.registry_yaml`); every refusal is one line naming the file, the line
and the field. Names are matched case-insensitively, with "did you mean" suggestions.
"""

from __future__ import annotations

import fnmatch
import os
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from harness.paths import repo_root
from harness.providers.errors import MissingAPIKeyError, ProviderConfigError, RegistryError
from harness.providers.registry_checks import (
    check_header_names,
    check_json,
    check_url,
    error_location,
    header_fingerprint,
    header_value_problem,
    provider_model,
    suggest,
)
from harness.providers.secrets import MASK, register_env_secrets, register_secret, scrub, scrub_obj

#: Environment variable overriding the registry path.
REGISTRY_ENV = "HARNESS_MODELS"
#: Default registry: the repository's scenarios/models.yaml.
DEFAULT_REGISTRY_PATH = repo_root() / "scenarios" / "models.yaml"
#: Request parameters the registry may not set in ``params`` (and where they go instead).
RESERVED_PARAMS: dict[str, str] = {
    "api_key": "api_key_env", "api_base": "api_base", "base_url": "api_base", "model": "litellm_model",
    "messages": "(the prompt)", "extra_headers": "headers", "headers": "headers",
    "timeout": "timeout_s", "stream": "(not supported: answers are read whole)",
}
_ENV_NAME = r"^[A-Za-z_][A-Za-z0-9_]*$"


class Prices(BaseModel):
    """Price override, USD per 1M tokens (replaces litellm's price map when given)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    input: float = Field(ge=0, le=1e6)
    output: float = Field(ge=0, le=1e6)


class HeaderFromEnv(BaseModel):
    """A header value read from the environment at call time: ``prefix + $env + suffix``.

    Example: ``Authorization: {env: MY_TOKEN, prefix: "Bearer "}``. ``optional: true`` sends no
    header when the variable is unset; otherwise an unset variable stops the model (like a
    missing API key).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    env: str = Field(pattern=_ENV_NAME)
    prefix: str = ""
    suffix: str = ""
    optional: bool = False


#: litellm Router routing strategies a model with several deployments may name.
ROUTING_STRATEGIES: tuple[str, ...] = ("simple-shuffle", "least-busy", "usage-based-routing",
                                       "latency-based-routing")


class _Endpoint(BaseModel):
    """The checks of an endpoint's fields, shared by :class:`Deployment` and
    :class:`ModelSpec`: a ``provider/model`` id, a URL, header names."""

    @field_validator("litellm_model", check_fields=False)
    @classmethod
    def _has_provider(cls, v: str | None) -> str | None:
        return v if v is None else provider_model(v)

    @field_validator("api_base", check_fields=False)
    @classmethod
    def _url(cls, v: str | None) -> str | None:
        return check_url(v)

    @field_validator("headers", check_fields=False)
    @classmethod
    def _header_names(cls, v: dict[str, Any] | None) -> dict[str, Any] | None:
        return v if v is None else check_header_names(v)


class Deployment(_Endpoint):
    """One place that serves a model (a vLLM server, or the same model at another provider).

    Unset fields take the model's own value (``litellm_model``, ``api_base``,
    ``api_key_env``, ``headers``). A model with deployments is served through litellm's
    Router (:mod:`harness.providers.routing`): requests are spread over the deployments
    (``weight``), and a failing one is cooled down and its requests go to the others;
    deployments of a higher ``order`` are used only when every lower one failed.

    Attributes:
        litellm_model, api_base, api_key_env, headers: as :class:`ModelSpec` (overrides).
        weight: share of requests under ``simple-shuffle`` (relative, default 1).
        order: fallback level (1 = first).
        rpm, tpm: this deployment's own rate limits (litellm's; the model's limits bound
            the total).
        max_parallel: requests in flight at this deployment at most (litellm's
            ``max_parallel_requests``).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    litellm_model: str | None = Field(default=None, min_length=3, max_length=300)
    api_base: str | None = None
    api_key_env: str | None = Field(default=None, pattern=_ENV_NAME)
    headers: dict[str, str | HeaderFromEnv] | None = None
    weight: float = Field(default=1.0, gt=0, le=1e6)
    order: int = Field(default=1, ge=1, le=100)
    rpm: int | None = Field(default=None, ge=1, le=10_000_000)
    tpm: int | None = Field(default=None, ge=1, le=10_000_000_000)
    max_parallel: int | None = Field(default=None, ge=1, le=4096)


class ModelSpec(_Endpoint):
    """One model of the registry.

    Attributes:
        name: the harness's name of the model (used in cassette file names and reports).
        litellm_model: litellm model id, ``<provider>/<model>``.
        api_base: endpoint URL (http or https); ``None`` means the provider's default.
        api_key_env: environment variable holding the key; ``None`` for keyless local servers.
        headers: extra HTTP headers; a value is a literal string or ``{env, prefix, suffix,
            optional}`` (:class:`HeaderFromEnv`). Values are secrets: never written anywhere.
        params: request parameters passed to litellm (temperature, max_tokens, reasoning_effort...).
        prices: optional price override in USD per 1M input / output tokens.
        concurrency: maximum requests in flight for this model (1..4096).
        rpm, tpm: optional requests / tokens per minute limits.
        timeout_s: bound on one whole attempt, connection to last byte (s, finite, <= 3600).
        mock: served by the local fake server; excluded from the selector ``all``.
        deployments: several places serving this model (:class:`Deployment`), load-balanced
            with fallbacks through litellm's Router; empty: the model's own endpoint. The
            model's ``concurrency``, ``rpm`` and ``tpm`` bound all of them together; request
            keys and condition identities do not depend on them (they serve one model).
        routing: the Router's strategy (:data:`ROUTING_STRATEGIES`).
        cooldown_s: how long a failing deployment is left out (s).
        backend: the name of the backend that sends its requests (``litellm``, the default;
            others are registered by name: :mod:`harness.providers.backends`).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    name: str = Field(min_length=1, max_length=100, pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
    litellm_model: str = Field(min_length=3, max_length=300)
    api_base: str | None = None
    api_key_env: str | None = Field(default=None, pattern=_ENV_NAME)
    headers: dict[str, str | HeaderFromEnv] = Field(default_factory=dict)
    params: dict[str, Any] = Field(default_factory=dict)
    prices: Prices | None = None
    concurrency: int = Field(default=32, ge=1, le=4096)
    rpm: int | None = Field(default=None, ge=1, le=10_000_000)
    tpm: int | None = Field(default=None, ge=1, le=10_000_000_000)
    timeout_s: float = Field(default=60.0, gt=0, le=3600)
    mock: bool = False
    description: str | None = None
    deployments: list[Deployment] = Field(default_factory=list, max_length=64)
    routing: str = "simple-shuffle"
    cooldown_s: float = Field(default=30.0, ge=0, le=3600)
    backend: str = Field(default="litellm", min_length=1, max_length=100,
                         pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$")

    @field_validator("routing")
    @classmethod
    def _routing(cls, v: str) -> str:
        if v not in ROUTING_STRATEGIES:
            raise ValueError(f"unknown routing strategy {v!r}; one of "
                             f"{', '.join(ROUTING_STRATEGIES)}")
        return v

    def served(self) -> list[Deployment]:
        """The deployments with the model's values filled in (one, the model's own endpoint,
        when none is listed)."""
        if not self.deployments:
            return [Deployment(litellm_model=self.litellm_model, api_base=self.api_base,
                               api_key_env=self.api_key_env, headers=dict(self.headers))]
        out = []
        own = {"litellm_model": self.litellm_model, "api_base": self.api_base,
               "api_key_env": self.api_key_env, "headers": dict(self.headers)}
        for d in self.deployments:
            fields = d.model_dump()
            for k, v in own.items():
                if fields.get(k) is None:
                    fields[k] = v
            out.append(Deployment(**fields))
        return out

    @field_validator("params")
    @classmethod
    def _params(cls, v: dict[str, Any]) -> dict[str, Any]:
        bad = sorted(set(v) & set(RESERVED_PARAMS))
        if bad:
            where = ", ".join(f"{b} -> {RESERVED_PARAMS[b]}" for b in bad)
            raise ValueError(f"params may not contain {bad} (use: {where})")
        check_json(v, "params")
        return v

    @property
    def provider(self) -> str:
        """litellm provider prefix (``openai``, ``deepseek``...)."""
        return self.litellm_model.split("/", 1)[0]

    def env_names(self) -> list[str]:
        """The environment variables this model reads (keys and header values of the model
        and of its deployments)."""
        names = [self.api_key_env] if self.api_key_env else []
        names += [h.env for h in self.headers.values() if isinstance(h, HeaderFromEnv)]
        for d in self.deployments:
            if d.api_key_env and d.api_key_env not in names:
                names.append(d.api_key_env)
            for h in (d.headers or {}).values():
                if isinstance(h, HeaderFromEnv) and h.env not in names:
                    names.append(h.env)
        return names

    def literal_headers(self) -> list[str]:
        """Literal header values of the model and its deployments (secrets too)."""
        out = [h for h in self.headers.values() if isinstance(h, str)]
        for d in self.deployments:
            out += [h for h in (d.headers or {}).values() if isinstance(h, str)]
        return out

    def resolve_headers(self, headers: dict[str, str | HeaderFromEnv] | None = None
                        ) -> dict[str, str]:
        """The header values to send, read from the environment now (registered as secrets).

        Args:
            headers: a deployment's headers (default: the model's).

        Raises:
            MissingAPIKeyError: a non-optional header variable is unset or empty.
            ProviderConfigError: a variable's value cannot be sent (a control character such
                as a newline: litellm would refuse it as "header injection" on every attempt).
        """
        out: dict[str, str] = {}
        for k, h in (self.headers if headers is None else headers).items():
            if isinstance(h, str):
                value = h
            else:
                env = os.environ.get(h.env)
                if not env:
                    if h.optional:
                        continue
                    raise MissingAPIKeyError(self.name, h.env, what=f"header {k}")
                register_secret(env)  # the secret part, not the prefix ("Bearer ")
                problem = header_value_problem(env)
                if problem is not None:
                    raise ProviderConfigError(
                        f"model {self.name!r}: header {k}: the value of the environment "
                        f"variable {h.env} {problem}; it cannot be sent (fix the variable)",
                        model=self.name)
                value = h.prefix + env + h.suffix
            out[k] = value
        return out

    def identity(self) -> dict[str, Any]:
        """What determines this model's answers, with no secret: the litellm model, the
        endpoint, the request parameters and, when the model sends headers, each header's
        name with a hash of its value (read from the environment now; unset optional ones
        as ``None``), never the value. Condition identities are built from it, so a changed
        or added header is a different condition, not a silent resume.

        Deployments are left out (they serve one model: docs/providers.md).
        """
        d = self.describe()
        out: dict[str, Any] = {"litellm_model": d["litellm_model"], "api_base": d["api_base"],
                               "params": d["params"]}
        if self.headers:
            out["headers"] = {k: header_fingerprint(h) for k, h in sorted(self.headers.items())}
        if self.backend != "litellm":  # another backend answers otherwise (litellm: as before)
            out["backend"] = self.backend
        return out

    def describe(self) -> dict[str, Any]:
        """A redacted, JSON-ready description (for run manifests and ``harness models list``).

        Names the key and header *variables*, never their values; literal header values are
        masked; params and the URL pass through :func:`~harness.providers.secrets.scrub`.
        """
        def masked(hs: dict[str, Any]) -> dict[str, Any]:
            return {k: MASK if isinstance(h, str) else {"env": h.env, "optional": h.optional}
                    for k, h in sorted(hs.items())}

        headers = masked(self.headers)
        out = {
            "name": self.name,
            "litellm_model": self.litellm_model,
            "provider": self.provider,
            "api_base": scrub(self.api_base) if self.api_base else None,
            "api_key_env": self.api_key_env,
            "headers": headers,
            "params": scrub_obj(self.params),
            "prices": None if self.prices is None else {"input": self.prices.input,
                                                        "output": self.prices.output},
            "concurrency": self.concurrency,
            "rpm": self.rpm,
            "tpm": self.tpm,
            "timeout_s": self.timeout_s,
            "mock": self.mock,
            "description": self.description,
        }
        if self.backend != "litellm":
            out["backend"] = self.backend
        if self.deployments:
            out["routing"] = self.routing
            out["deployments"] = [
                {"litellm_model": d.litellm_model,
                 "api_base": scrub(d.api_base) if d.api_base else None,
                 "api_key_env": d.api_key_env,
                 "headers": None if d.headers is None else masked(d.headers),
                 "weight": d.weight, "order": d.order, "rpm": d.rpm, "tpm": d.tpm,
                 "max_parallel": d.max_parallel}
                for d in self.deployments]
        return out


class ModelRegistry(BaseModel):
    """The whole registry: an ordered list of models, unique names (case-insensitive)."""

    model_config = ConfigDict(extra="forbid")

    models: list[ModelSpec]
    source: str | None = Field(default=None, exclude=True)

    @model_validator(mode="after")
    def _unique_names(self) -> ModelRegistry:
        seen: dict[str, str] = {}
        for m in self.models:
            k = m.name.casefold()
            if k in seen:
                raise ValueError(f"duplicate model name {m.name!r}"
                                 + (f" (same as {seen[k]!r} ignoring case)" if seen[k] != m.name else ""))
            seen[k] = m.name
        return self

    def names(self) -> list[str]:
        """All model names, in file order."""
        return [m.name for m in self.models]

    def get(self, name: str) -> ModelSpec:
        """The model called ``name`` (case-insensitive); raises :class:`RegistryError` with
        suggestions and the known names."""
        for m in self.models:
            if m.name == name:
                return m
        for m in self.models:
            if m.name.casefold() == name.casefold():
                return m
        raise RegistryError(f"unknown model {name!r} in {self.source or 'registry'}"
                            f"{suggest(name, self.names())}; known: {', '.join(self.names())}")

    def with_overrides(self, **fields: Any) -> ModelRegistry:
        """A validated copy with ``fields`` (e.g. ``concurrency=8``) set on every model.

        Raises:
            RegistryError: an override is invalid (names the field).
        """
        data = {"models": [{**m.model_dump(), **fields} for m in self.models]}
        return registry_from_dict(data, source=f"{self.source or 'registry'} (overrides)")


def registry_from_dict(data: Any, source: str = "<dict>", lines: Any = None) -> ModelRegistry:
    """Validate a parsed registry document; the message names the file, line and field.

    Args:
        data: the parsed document (a mapping with ``models``, or the list itself).
        source: the file name for messages.
        lines: optional ``loc -> line`` function (the YAML reader's), for line numbers.
    """
    if isinstance(data, list):
        data = {"models": data}
    if not isinstance(data, dict):
        raise RegistryError(f"{source}: expected a mapping with a 'models' list")
    data = {k: v for k, v in data.items() if not (isinstance(k, str) and k.startswith("x-"))}
    try:
        reg = ModelRegistry.model_validate(data)
    except ValidationError as exc:
        errs = exc.errors()
        msgs = []
        for e in errs[:3]:
            line = lines(e.get("loc", ())) if lines is not None else None
            where = f"{source}:{line}" if line else source
            msgs.append(f"{where}: {error_location(e, data)}: {e['msg']}")
        more = f" (and {len(errs) - 3} more)" if len(errs) > 3 else ""
        raise RegistryError("; ".join(msgs) + more) from None
    reg.source = source
    register_env_secrets([n for m in reg.models for n in m.env_names()])
    for m in reg.models:
        for h in m.literal_headers():
            register_secret(h)
    return reg


def load_registry(path: str | os.PathLike[str] | None = None) -> ModelRegistry:
    """Load and validate the model registry.

    Args:
        path: YAML file; default ``$HARNESS_MODELS`` or the repository's scenarios/models.yaml.

    Raises:
        RegistryError: unreadable, binary, oversized or hostile file, bad YAML or invalid
            entries (one line naming the file, line and field).
    """
    from harness.providers.registry_yaml import load_yaml

    p = Path(path or os.environ.get(REGISTRY_ENV) or DEFAULT_REGISTRY_PATH)
    data, lines = load_yaml(p)
    return registry_from_dict(data, source=str(p), lines=lines)


def select_models(registry: ModelRegistry, spec: str, *, base_url: str | None = None,
                  params: dict[str, Any] | None = None) -> list[ModelSpec]:
    """Models matching a selector (case-insensitive).

    Args:
        registry: the registry.
        spec: ``all`` (every non-mock model), or comma-separated names and fnmatch globs
            (``gpt-*,mock-*``), or litellm ids ``<provider>/<model>`` that no registry name
            matches: ad-hoc models (:func:`adhoc_model`), added to ``registry`` so that
            every later step (workers, reports) finds them. Order follows the registry;
            duplicates removed.
        base_url, params: the ad-hoc models' endpoint (``--model-base-url``) and request
            parameters (``-M key=value``).

    Raises:
        RegistryError: a name or glob matches nothing; the message suggests close names and
            lists the known ones.
    """
    from harness.providers.adhoc import is_adhoc

    wanted: list[str] = []
    for tok in (t.strip() for t in spec.split(",")):
        if not tok:
            continue
        if tok.casefold() == "all":
            hits = [m.name for m in registry.models if not m.mock]
        else:
            pat = tok.casefold()
            hits = [m.name for m in registry.models if fnmatch.fnmatchcase(m.name.casefold(), pat)]
        if not hits and is_adhoc(tok):
            hits = [add_adhoc(registry, tok, base_url=base_url, params=params).name]
        if not hits:
            raise RegistryError(
                f"no model matches {tok!r} in {registry.source or 'registry'}"
                f"{suggest(tok, registry.names())}; known: {', '.join(registry.names())} "
                "(or a litellm id <provider>/<model> for a model not in the registry)")
        wanted.extend(hits)
    if not wanted:
        raise RegistryError(f"empty model selector; known: {', '.join(registry.names())}")
    chosen = set(wanted)
    return [m for m in registry.models if m.name in chosen]


def adhoc_model(litellm_id: str, *, base_url: str | None = None,
                params: dict[str, Any] | None = None) -> ModelSpec:
    """The model of a litellm id that no registry entry names (:mod:`.adhoc`: the provider's
    key and base-URL variables, ``--model-base-url``, ``-M`` parameters, litellm's prices).

    Raises:
        RegistryError: an invalid id, URL or parameter (the option named).
    """
    from harness.providers.adhoc import adhoc_error, adhoc_fields

    try:
        return ModelSpec(**adhoc_fields(litellm_id, base_url=base_url, params=params))
    except ValidationError as exc:
        raise RegistryError(adhoc_error(litellm_id, exc)) from None


def add_adhoc(registry: ModelRegistry, litellm_id: str, **how: Any) -> ModelSpec:
    """The ad-hoc model of ``litellm_id`` (:func:`adhoc_model`), added to ``registry`` once.

    Raises:
        RegistryError: the registry names another model so, or the model is invalid.
    """
    m = adhoc_model(litellm_id, **how)
    have = next((x for x in registry.models if x.name.casefold() == m.name.casefold()), None)
    if have is None:
        registry.models.append(m)
        register_env_secrets(m.env_names())
        return m
    if have.litellm_model != m.litellm_model:
        raise RegistryError(f"--models {litellm_id}: its ad-hoc name {m.name!r} is another "
                            f"model in {registry.source or 'the registry'}")
    return have
