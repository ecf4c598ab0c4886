"""One registry: every agent is a :class:`~harness.types.Policy` resolved by name.

The same names work everywhere (``harness run --references``, ``match``, ``tournament``,
``humanai``, ``play``):

| name | policy |
|---|---|
| ``hold`` | keeps its current speed |
| ``human`` | the recording, replayed (open loop only) |
| ``robot-aggressive`` / ``robot-neutral`` / ``robot-yielding`` | the rule-based robot (Supp. Note 1.5) |
| ``proxy:<participant id>`` | a synthetic participant of the default population (e.g. ``proxy:H01-1``) |
| ``llm:<model>/<strategy>`` | a registry model prompted with a strategy template (also written ``<model>/<strategy>``, the open loop's name of the condition) |
| ``student:<name or dir>`` | a distilled student (Supp. Note 5) |
| ``rl:<dir>`` | a PPO agent (Supp. Note 7) |

The registry is open: :func:`register_policy` adds a name (``@register_policy("my-policy")``
on a class or a factory), :func:`register_kind` a prefix (``prefix:<rest>``). Kinds are found
without a list of them here: a module registers what it defines when it is imported; a prefix
not registered yet is looked for as an installed plug-in (the entry points of group
:data:`ENTRY_POINT_GROUP`, named by prefix) and as this stage's module of that name
(``student:`` imports :mod:`harness.policies.student`). Unknown names fail with the closest
known names. docs/policies.md shows a new policy in one class and one registration.
"""

from __future__ import annotations

import difflib
import importlib
import inspect
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from harness.game import DEFAULT_CONFIG, GameConfig
from harness.policies.reference import DECISION_INTERVAL
from harness.types import Policy

#: The open loop's built-in reference agents (``--references all``).
REFERENCE_NAMES: tuple[str, ...] = (
    "human", "hold", "robot-aggressive", "robot-neutral", "robot-yielding",
)
#: The prefix of LLM policies; ``<model>/<strategy>`` without it names the same policy.
LLM_PREFIX = "llm:"
#: Entry-point group of installed plug-ins: ``name = "package.module"`` (imported when a name
#: of prefix ``name`` is first resolved; the module registers its kind) or
#: ``name = "package.module:Factory"`` (registered as the bare name ``name``).
ENTRY_POINT_GROUP = "harness.policies"


class UnknownPolicy(KeyError, ValueError):
    """A policy name that no kind of the registry resolves."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


@dataclass
class PolicyContext:
    """What resolving a name may need; every field is optional.

    Attributes:
        config: game constants.
        dataset: the recorded games (``human`` replays them).
        llm: an object with ``llm_policy(model, strategy) -> Policy`` (the run's templates,
            provider client and accounting; see :class:`harness.policies.llm.LLMPolicy`).
        population_seed: seed of the population the ``proxy:`` participants come from.
        decision_interval: frames between decisions of the policies that decide on the
            LLMs' clock (``hold``; Methods 4.2: 10).
        extra: anything a registered kind wants (e.g. the outcome model for RL policies).
    """

    config: GameConfig = DEFAULT_CONFIG
    dataset: Any = None
    llm: Any = None
    population_seed: int = 0
    decision_interval: int = DECISION_INTERVAL
    extra: dict[str, Any] = field(default_factory=dict)


Factory = Callable[[PolicyContext], Policy]
KindFactory = Callable[[str, PolicyContext], Policy]


@dataclass(frozen=True)
class Entry:
    """A registered name or prefix: what builds it and where it comes from."""

    name: str
    kind: str  # "name" | "prefix"
    source: str  # the module that registered it
    description: str = ""


_NAMES: dict[str, Factory] = {}
_KINDS: dict[str, tuple[KindFactory, Callable[[PolicyContext], list[str]]]] = {}
_ENTRIES: dict[tuple[str, str], Entry] = {}


def _as_factory(obj: Any) -> Factory:
    """A class whose constructor takes the context (or nothing), or a factory function."""
    try:
        params = [p for p in inspect.signature(obj).parameters.values()
                  if p.default is inspect.Parameter.empty
                  and p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    except (TypeError, ValueError):
        params = [None]
    return obj if params else (lambda ctx: obj())


def register_policy(name: str, factory: Any = None, *, description: str = ""):
    """Register a bare policy name: ``register_policy("hold", factory)``, or as a decorator
    on a :class:`~harness.types.Policy` class (constructed with the
    :class:`PolicyContext`, or with no argument) or a ``factory(context) -> Policy``.

    Raises:
        ValueError: the name is empty, holds a ``:`` (a prefix: :func:`register_kind`), or is
            registered already by another module.
    """
    key = name.strip().lower()
    if not key or ":" in key:
        raise ValueError(f"policy name {name!r}: expected a bare name such as 'my-policy' "
                         "(prefix kinds register with register_kind)")

    def add(obj: Any) -> Any:
        source = getattr(obj, "__module__", "?")
        prev = _ENTRIES.get((key, "name"))
        if prev is not None and prev.source != source:
            raise ValueError(f"policy {key!r} is registered already (by {prev.source})")
        _NAMES[key] = _as_factory(obj)
        doc = description or (inspect.getdoc(obj) or "").split("\n")[0]
        _ENTRIES[(key, "name")] = Entry(key, "name", source, doc)
        return obj

    return add if factory is None else add(factory)


def register_kind(prefix: str, factory: KindFactory | None = None,
                  lister: Callable[[PolicyContext], list[str]] | None = None, *,
                  description: str = ""):
    """Register ``prefix:<rest>`` names (``register_kind("student", factory, lister)``, or as
    a decorator on ``factory(rest, context) -> Policy``); ``lister`` gives example names."""
    key = prefix.strip().lower()

    def add(fn: KindFactory) -> KindFactory:
        _KINDS[key] = (fn, lister or (lambda ctx: []))
        doc = description or (inspect.getdoc(fn) or "").split("\n")[0]
        _ENTRIES[(key, "prefix")] = Entry(key, "prefix", getattr(fn, "__module__", "?"), doc)
        return fn

    return add if factory is None else add(factory)


# -- the built-in names ----------------------------------------------------------------------

@register_policy("hold", description="keeps its current speed (decides on the LLMs' clock)")
def _hold(ctx: PolicyContext) -> Policy:
    from harness.policies.reference import HoldPolicy

    return HoldPolicy(ctx.decision_interval)


@register_policy("human", description="the recording, replayed (open loop only)")
def _human(ctx: PolicyContext) -> Policy:
    from harness.policies.reference import ReplayPolicy

    if ctx.dataset is None:
        raise ValueError("policy 'human' replays recorded games: it plays only in the "
                         "open loop (harness run), where a data set is given")
    return ReplayPolicy(ctx.dataset, ctx.config)


def _robot(kind: str) -> Factory:
    def make(ctx: PolicyContext) -> Policy:
        from harness.population.robot import RobotPolicy

        return RobotPolicy(kind, ctx.config)

    make.__module__ = __name__
    return make


for _kind in ("aggressive", "neutral", "yielding"):  # Supp. Note 1.5 (population.robot)
    register_policy(f"robot-{_kind}", _robot(_kind),
                    description=f"the rule-based robot, {_kind} type (Supp. Note 1.5)")


@register_kind("proxy", lister=lambda ctx: ["proxy:H01-1", "proxy:H02-3"],
               description="a synthetic participant of the default population")
def _proxy(rest: str, ctx: PolicyContext) -> Policy:
    from harness.population import ProxyPolicy

    pids, traits = _population(ctx.population_seed)
    hits = [i for i, p in enumerate(pids) if p.lower() == rest.lower()]
    if not hits:
        close = difflib.get_close_matches(rest, list(pids), n=3)
        hint = f"; did you mean {', '.join('proxy:' + c for c in close)}?" if close else ""
        raise UnknownPolicy(f"no participant {rest!r} in the synthetic population (seed "
                            f"{ctx.population_seed}; ids H01-1 .. {pids[-1]}){hint}")
    return ProxyPolicy(str(pids[hits[0]]), traits.take([hits[0]]), config=ctx.config)


_POP_CACHE: dict[int, Any] = {}


def _population(seed: int):
    if seed not in _POP_CACHE:
        from harness.population import population_traits

        _POP_CACHE[seed] = population_traits(seed)
    return _POP_CACHE[seed]


@register_kind("llm", lister=lambda ctx: ["llm:<model>/<strategy>"],
               description="a registry model prompted with a strategy template")
def _llm(rest: str, ctx: PolicyContext) -> Policy:
    model, sep, strategy = rest.partition("/")
    if not sep or not model or not strategy:
        raise UnknownPolicy(f"llm policy {'llm:' + rest!r}: expected llm:<model>/<strategy>, "
                            "e.g. llm:deepseek-v4-flash/hsn")
    if ctx.llm is None:
        raise ValueError(f"policy 'llm:{rest}' needs the model registry and the templates; "
                         "this command was not given them")
    templates = getattr(ctx.llm, "templates", None)
    if templates is not None:  # strategy ids are case-insensitive (llm:model/HSN)
        from harness.prompts.selectors import canonical_id

        strategy = canonical_id(strategy, templates.ids())
    return ctx.llm.llm_policy(model, strategy)


# -- finding kinds ---------------------------------------------------------------------------

_PLUGINS_LOADED = False


def _entry_points() -> list[Any]:
    from importlib.metadata import entry_points

    try:
        return list(entry_points(group=ENTRY_POINT_GROUP))
    except Exception:  # noqa: BLE001 - broken metadata of another package: no plug-ins
        return []


def load_plugins() -> None:
    """Import every installed plug-in (entry points of :data:`ENTRY_POINT_GROUP`) and this
    stage's modules that register kinds, once (for listings: :func:`entries`)."""
    global _PLUGINS_LOADED
    if _PLUGINS_LOADED:
        return
    _PLUGINS_LOADED = True
    for ep in _entry_points():
        _load_entry_point(ep)
    import pkgutil
    from pathlib import Path

    for mod in pkgutil.iter_modules([str(Path(__file__).resolve().parent)]):  # this stage's
        _import_kind_module(mod.name)


def _load_entry_point(ep) -> None:
    if ":" in ep.value:  # a factory or class for a bare name
        register_policy(ep.name, ep.load())
    else:  # a module that registers its kind on import
        importlib.import_module(ep.value)


def _import_kind_module(prefix: str) -> None:
    """This stage's module named ``prefix`` (it registers its kind on import), if any."""
    if not prefix.isidentifier():
        return
    name = f"{__package__}.{prefix}"
    try:
        importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name != name:  # the module exists but lacks something it needs: say so
            raise


def _find_kind(prefix: str) -> None:
    """Make prefix ``prefix`` known if a plug-in or a module of this stage provides it."""
    for ep in _entry_points():
        if ep.name.lower() == prefix:
            _load_entry_point(ep)
    if prefix not in _KINDS:
        _import_kind_module(prefix)


def entries() -> list[Entry]:
    """Every registered name and prefix (plug-ins loaded), sorted by name."""
    load_plugins()
    return sorted(_ENTRIES.values(), key=lambda e: (e.name, e.kind))


def known_names(ctx: PolicyContext | None = None) -> list[str]:
    """Names and name patterns the registry resolves (for help and suggestions)."""
    ctx = ctx or PolicyContext()
    load_plugins()
    out = [*REFERENCE_NAMES, *(n for n in _NAMES if n not in REFERENCE_NAMES)]
    for _prefix, (_f, lister) in sorted(_KINDS.items()):
        out += lister(ctx)
    return out


def _unknown(name: str, ctx: PolicyContext) -> UnknownPolicy:
    names = known_names(ctx)
    close = difflib.get_close_matches(name.lower(), [n.lower() for n in names], n=3,
                                      cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    return UnknownPolicy(f"unknown policy {name!r}{hint} (known: {', '.join(names)})")


def policy_name(name: str) -> str:
    """The one name of an agent in every command, as the closed loop writes it: the open
    loop's ``<model>/<strategy>`` (its leaderboards and decision logs) is ``llm:<model>/<strategy>``;
    every other name is returned stripped. A name with a ``:`` prefix or registered as a bare
    name is never rewritten."""
    n = name.strip()
    if ":" not in n and "/" in n and n.lower() not in _NAMES:
        return LLM_PREFIX + n
    return n


def agent_name(name: str) -> str:
    """The open loop's name of an agent (a leaderboard row, ``distill from-run --agent``):
    ``llm:<model>/<strategy>`` is ``<model>/<strategy>``; other names unchanged."""
    n = name.strip()
    return n[len(LLM_PREFIX):] if n.lower().startswith(LLM_PREFIX) else n


def path_name(name: str) -> str:
    """A filesystem-safe, reversible spelling of a policy name for directory names:
    ``:`` is written ``~``, ``/`` is ``+``; every other character outside letters, digits,
    ``.``, ``_`` and ``-`` (and a ``~``, ``+`` or ``%`` of the name itself) is ``%XX``, as is a
    ``-`` next to another or at either end (``--`` separates the two players of a match
    directory).
    ``student:hum`` -> ``student~hum``, ``llm:fake-mini/hsn`` -> ``llm~fake-mini+hsn``;
    :func:`name_from_path` reverses it (docs/closedloop.md "Match directories")."""
    out = []
    for i, ch in enumerate(name):
        if ch == ":":
            out.append("~")
        elif ch == "/":
            out.append("+")
        elif ch == "-" and (i in (0, len(name) - 1) or "-" in name[i - 1:i] + name[i + 1:i + 2]):
            out.append("%2D")
        elif ch.isascii() and (ch.isalnum() or ch in "._-"):
            out.append(ch)
        else:
            out.append("".join(f"%{b:02X}" for b in ch.encode("utf-8")))
    return "".join(out) or "%00"


def name_from_path(text: str) -> str:
    """The policy name :func:`path_name` spelt as ``text``."""
    import urllib.parse

    return urllib.parse.unquote(text.replace("~", ":").replace("+", "/"))


def validate_name(name: str) -> str:
    """``name`` as the registry writes it (bare names lower-case), checked to be a registered
    name or of a registered prefix, without building the policy.

    ``<model>/<strategy>`` is ``llm:<model>/<strategy>`` (:func:`policy_name`).

    Raises:
        UnknownPolicy: no kind resolves it (the closest names suggested).
    """
    name = policy_name(name)
    if name.lower() in _NAMES:
        return name.lower()
    prefix, sep, rest = name.partition(":")
    if sep:  # an empty rest is the kind's to explain ("expected rl:<agent directory>")
        key = prefix.lower()
        if key not in _KINDS:
            _find_kind(key)
        if key in _KINDS:
            return f"{key}:{rest}"
    else:
        load_plugins()  # a plug-in may register bare names
        if name.lower() in _NAMES:
            return name.lower()
    raise _unknown(name, PolicyContext())


def resolve(name: str, ctx: PolicyContext | None = None) -> Policy:
    """The policy a name stands for.

    Raises:
        UnknownPolicy: no kind resolves the name (the message lists the closest names).
        ValueError: the name is known but cannot play here (e.g. ``human`` without data).
    """
    ctx = ctx or PolicyContext()
    canonical = validate_name(name)
    if canonical in _NAMES:
        return _NAMES[canonical](ctx)
    prefix, _, rest = canonical.partition(":")
    return _KINDS[prefix][0](rest, ctx)


def resolve_all(names, ctx: PolicyContext | None = None) -> list[Policy]:
    """:func:`resolve` for several names (comma-separated strings accepted)."""
    out: list[Policy] = []
    for n in names:
        for part in str(n).split(","):
            if part.strip():
                out.append(resolve(part, ctx))
    return out
