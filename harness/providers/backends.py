"""Backends by name: the registry of what sends one attempt (docs/providers.md, "Backends").

A model's registry entry names its backend (``backend: litellm``, the default); the run's LLM
configuration may name one for every model (:class:`harness.runs.llm.LLMConfig.backend`).
A backend is registered like a policy (:mod:`harness.policies.registry`):

* ``@register_backend("my-backend")`` on a class (or a factory) whose instances implement
  :class:`~harness.providers.backend.Backend` (``async generate(spec, messages, params)``;
  optionally ``check_credentials(spec)``), constructed with no argument, or with
  ``router=`` when it accepts it;
* or an installed plug-in: an entry point of group :data:`ENTRY_POINT_GROUP`, ``name =
  "package.module:Factory"``, loaded when the name is first used.

:class:`ModelBackends` is the provider client's default backend: it sends each model's
attempts through the backend its entry names (one instance per name, built on first use).
"""

from __future__ import annotations

import difflib
import inspect
from collections.abc import Callable
from typing import Any

from harness.providers.backend import Answer, Backend, LiteLLMBackend
from harness.providers.registry import ModelSpec

#: Entry-point group of installed backends: ``name = "package.module:Factory"``.
ENTRY_POINT_GROUP = "harness.backends"
#: The backend of a model whose entry names none.
DEFAULT_BACKEND = "litellm"
_FACTORIES: dict[str, Callable[..., Backend]] = {}


class UnknownBackend(KeyError, ValueError):
    """A backend name that is neither registered nor an installed plug-in."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


def register_backend(name: str, factory: Callable[..., Backend] | None = None):
    """Register a backend under ``name``: ``register_backend("echo", EchoBackend)``, or as a
    decorator on the class or factory.

    Raises:
        ValueError: an empty name, or one registered already by another factory.
    """
    key = name.strip().lower()
    if not key:
        raise ValueError("a backend needs a name")

    def add(fn: Callable[..., Backend]) -> Callable[..., Backend]:
        old = _FACTORIES.get(key)
        if old is not None and old is not fn and getattr(old, "__qualname__", None) != \
                getattr(fn, "__qualname__", None):
            raise ValueError(f"backend {name!r} is registered already "
                             f"({getattr(old, '__module__', '?')})")
        _FACTORIES[key] = fn
        return fn

    return add(factory) if factory is not None else add


register_backend(DEFAULT_BACKEND, LiteLLMBackend)


def _entry_point(name: str) -> Callable[..., Backend] | None:
    from importlib.metadata import entry_points

    try:
        eps = list(entry_points(group=ENTRY_POINT_GROUP))
    except Exception:  # noqa: BLE001 - broken metadata of another package: no plug-ins
        return None
    for ep in eps:
        if ep.name.lower() == name:
            return register_backend(name, ep.load())
    return None


def backend_names() -> list[str]:
    """The registered backends' names (installed plug-ins once used)."""
    return sorted(_FACTORIES)


def backend_factory(name: str) -> Callable[..., Backend]:
    """The factory registered as ``name`` (an installed plug-in is loaded here).

    Raises:
        UnknownBackend: naming the closest known names.
    """
    key = name.strip().lower()
    fn = _FACTORIES.get(key) or _entry_point(key)
    if fn is None:
        close = difflib.get_close_matches(key, backend_names(), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise UnknownBackend(f"unknown backend {name!r}{hint} (known: "
                             f"{', '.join(backend_names())}; register one with "
                             "@register_backend or the entry point group "
                             f"{ENTRY_POINT_GROUP!r}: docs/providers.md)")
    return fn


def make_backend(name: str, *, router: bool = True) -> Backend:
    """An instance of the backend ``name`` (``router`` passed where the factory takes it)."""
    fn = backend_factory(name)
    try:
        params = inspect.signature(fn).parameters
    except (TypeError, ValueError):
        params = {}
    return fn(router=router) if "router" in params else fn()


class ModelBackends:
    """Each model's attempts through the backend its registry entry names.

    Args:
        router: passed to the backends that take it (litellm's Router for deployments).
        override: one backend name for every model (the run's ``backend``), else each
            model's own.
    """

    def __init__(self, *, router: bool = True, override: str | None = None) -> None:
        self.router, self.override = router, override
        self._made: dict[str, Backend] = {}
        if override is not None:
            backend_factory(override)  # an unknown name fails before any call

    def name_of(self, spec: ModelSpec) -> str:
        """The backend name that serves ``spec``."""
        return (self.override or spec.backend or DEFAULT_BACKEND).strip().lower()

    def for_spec(self, spec: ModelSpec) -> Backend:
        """The backend instance of ``spec`` (built on first use)."""
        name = self.name_of(spec)
        b = self._made.get(name)
        if b is None:
            b = self._made[name] = make_backend(name, router=self.router)
        return b

    def check_credentials(self, spec: ModelSpec) -> None:
        """The backend's own credential check (none when it has no ``check_credentials``)."""
        check = getattr(self.for_spec(spec), "check_credentials", None)
        if check is not None:
            check(spec)

    async def generate(self, spec: ModelSpec, messages: list[dict[str, Any]],
                       params: dict[str, Any]) -> Answer:
        return await self.for_spec(spec).generate(spec, messages, params)


__all__ = ["DEFAULT_BACKEND", "ENTRY_POINT_GROUP", "ModelBackends", "UnknownBackend",
           "backend_factory", "backend_names", "make_backend", "register_backend"]
