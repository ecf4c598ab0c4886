"""Errors raised by the provider layer, in two families (docs/providers.md, "Errors").

- :class:`ProviderFatalError`: retrying or going on cannot help; **stop every condition of the
  model** (authentication / permission 401, 402, 403; model or route not found 404; API key
  variable unset; invalid configuration, the registry included; an endpoint that refuses
  every connection of a short bounded retry).
- :class:`ProviderCallError`: **this one call failed** (its retry budget spent, or an answer
  that cannot be used); record a failed decision and go on. Never cached, never written to a
  cassette as an answer, so a resumed run asks again.

Every error has ``.model`` (the registry name, or ``None``) and a message that names the model
and carries the provider's own message with every secret masked (:mod:`.secrets`).
"""

from __future__ import annotations

from harness.providers.secrets import scrub


class ProviderError(RuntimeError):
    """Base class of the provider layer's errors.

    Args:
        message: what went wrong (secrets are masked here, whatever the caller passed).
        model: the registry name of the model, if any.
    """

    def __init__(self, message: str, *, model: str | None = None) -> None:
        super().__init__(scrub(message))
        self.model = model

    @property
    def message(self) -> str:
        """The (masked) message."""
        return str(self)


# --------------------------------------------------------------------------------------------
# Fatal: stop the model's conditions


class ProviderFatalError(ProviderError):
    """Going on with this model cannot succeed: stop its conditions (never retried)."""


class ProviderAuthError(ProviderFatalError):
    """The provider rejected the credentials or the account (HTTP 401, 402, 403)."""

    def __init__(self, message: str, *, model: str | None = None, status: int | None = None) -> None:
        super().__init__(message, model=model)
        self.status = status


class ModelNotFoundError(ProviderFatalError):
    """The endpoint does not know the model or the route (HTTP 404)."""

    def __init__(self, message: str, *, model: str | None = None, status: int | None = 404) -> None:
        super().__init__(message, model=model)
        self.status = status


class MissingAPIKeyError(ProviderFatalError):
    """The environment variable holding a model's API key (or a header value) is unset or empty."""

    def __init__(self, model: str, env_var: str, what: str = "API key") -> None:
        where = ("field api_key_env" if what == "API key" else f"field headers ({what})")
        super().__init__(
            f"model {model!r}: {what} missing - set the environment variable {env_var} "
            f"(see the model registry, {where})", model=model)
        self.env_var = env_var


class ProviderConfigError(ProviderFatalError):
    """The model's configuration is invalid (litellm refuses it before sending, bad params...)."""


class EndpointUnreachableError(ProviderFatalError):
    """The model's endpoint refused the connection (or its host name does not resolve) on
    every attempt of a short bounded retry: nothing is listening there (docs/providers.md,
    "Retries"). Stops the model at once instead of failing each decision after minutes."""

    def __init__(self, message: str, *, model: str | None = None, attempts: int = 0) -> None:
        super().__init__(message, model=model)
        self.attempts = attempts


class EndpointStalledError(ProviderFatalError):
    """The model's endpoint accepts connections but answered none of its first attempts
    within ``timeout_s`` (a stalled server, a gateway that holds requests): the model is
    refused at once instead of every call timing out for minutes (docs/providers.md,
    "Retries"; issue 31)."""

    def __init__(self, message: str, *, model: str | None = None, attempts: int = 0) -> None:
        super().__init__(message, model=model)
        self.attempts = attempts


class CassetteDamagedError(ProviderFatalError):
    """A cassette file is damaged in its middle or is not a cassette: refused before any live
    call (going on would pay again for every record it lost, or append to a foreign file).
    ``harness cassettes repair FILE`` keeps its sound records and names the others.

    Attributes:
        path: the file.
        damage: the :class:`~harness.providers.gzscan.Damage` entries found (may be empty for
            a plain file).
    """

    def __init__(self, message: str, *, model: str | None = None, path: object = None,
                 damage: list | None = None) -> None:
        super().__init__(message, model=model)
        self.path = path
        self.damage = list(damage or [])


class RegistryError(ProviderConfigError, ValueError):
    """The model registry file is invalid, or a selector names an unknown model."""


# --------------------------------------------------------------------------------------------
# Per call: record a failed decision


class ProviderCallError(ProviderError):
    """One call failed: transient errors past the retry budget, or an unusable answer.

    Attributes:
        attempts: attempts made (0 when none was sent, e.g. a cassette miss).
        status: the last HTTP status, when there was one.
    """

    def __init__(self, message: str, *, model: str | None = None, attempts: int = 0,
                 status: int | None = None) -> None:
        super().__init__(message, model=model)
        self.attempts = attempts
        self.status = status


class ProviderBadRequestError(ProviderCallError):
    """The provider rejected this request (HTTP 400 / 422). Not retried."""


class ContextLengthError(ProviderBadRequestError):
    """The prompt (plus max_tokens) exceeds the model's context window (HTTP 400). Not retried."""


class ProviderResponseError(ProviderCallError):
    """The provider answered (HTTP 200) but the answer cannot be used: no choices, no message,
    content litellm cannot read (e.g. a list of parts). Not retried."""


class CassetteMiss(ProviderCallError, LookupError):
    """Replay-only mode and the request is not in the cassette."""


#: The classes that stop a model's conditions, and those that fail one decision.
FATAL_ERRORS: tuple[type[ProviderError], ...] = (ProviderFatalError,)
PER_CALL_ERRORS: tuple[type[ProviderError], ...] = (ProviderCallError,)
