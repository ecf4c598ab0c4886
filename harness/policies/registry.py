"""One registry: every agent is a :class:`~harness.types.Policy` resolved by name.

The same selectors work everywhere (``harness run``, ``match``, ``tournament``, ``humanai``,
``play``):

| name | policy |
|---|---|
| ``hold`` | keeps its current speed |
| ``human`` | the recording, replayed (open loop only) |
| ``robot-aggressive`` / ``robot-neutral`` / ``robot-yielding`` | the rule-based robot (Supp. Note 1.5) |
| ``proxy:<participant id>`` | a synthetic participant of the default population (e.g. ``proxy:H01-1``) |
| ``llm:<model>/<strategy>`` | a registry model prompted with a strategy template |
| ``student:<name or dir>`` | a distilled student (Supp. Note 5) |
| ``rl:<dir>`` | a PPO agent (Supp. Note 7) |

Prefix kinds are registered with :func:`register_kind`, so a stage providing a new kind of
policy plugs in without this module changing. Unknown names fail with the closest known names.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from harness.game import DEFAULT_CONFIG, GameConfig
from harness.policies.reference import DECISION_INTERVAL
from harness.types import Policy

REFERENCE_NAMES: tuple[str, ...] = (
    "human", "hold", "robot-aggressive", "robot-neutral", "robot-yielding",
)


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


#: prefix -> (factory(rest, context) -> Policy, lister(context) -> example names)
_KINDS: dict[str, tuple[Callable[[str, PolicyContext], Policy],
                        Callable[[PolicyContext], list[str]]]] = {}


def register_kind(prefix: str, factory: Callable[[str, PolicyContext], Policy],
                  lister: Callable[[PolicyContext], list[str]] | None = None) -> None:
    """Register ``prefix:<rest>`` names, e.g. ``student``."""
    _KINDS[prefix] = (factory, lister or (lambda ctx: []))


def _builtin(name: str, ctx: PolicyContext) -> Policy | None:
    if name == "hold":
        from harness.policies.reference import HoldPolicy

        return HoldPolicy(ctx.decision_interval)
    if name == "human":
        from harness.policies.reference import ReplayPolicy

        if ctx.dataset is None:
            raise ValueError("policy 'human' replays recorded games: it plays only in the "
                             "open loop (harness run), where a data set is given")
        return ReplayPolicy(ctx.dataset, ctx.config)
    if name.startswith("robot-"):
        from harness.population.robot import ROBOT_TYPES, RobotPolicy

        kind = name.removeprefix("robot-")
        if kind in ROBOT_TYPES:
            return RobotPolicy(kind, ctx.config)
    return None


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


register_kind("proxy", _proxy, lambda ctx: ["proxy:H01-1", "proxy:H02-3"])
register_kind("llm", _llm, lambda ctx: ["llm:<model>/<strategy>"])


def _load_plugins() -> None:
    """Kinds provided by modules of this stage that need heavy imports (torch)."""
    for mod in ("harness.policies.student", "harness.policies.rl"):
        try:
            __import__(mod)
        except ModuleNotFoundError as exc:  # not built (yet) in this checkout
            if exc.name != mod:
                raise


def known_names(ctx: PolicyContext | None = None) -> list[str]:
    """Names and name patterns the registry resolves (for help and suggestions)."""
    ctx = ctx or PolicyContext()
    _load_plugins()
    out = list(REFERENCE_NAMES)
    for _prefix, (_f, lister) in sorted(_KINDS.items()):
        out += lister(ctx)
    return out


def resolve(name: str, ctx: PolicyContext | None = None) -> Policy:
    """The policy a name stands for.

    Raises:
        UnknownPolicy: no kind resolves the name (the message lists the closest names).
        ValueError: the name is known but cannot play here (e.g. ``human`` without data).
    """
    ctx = ctx or PolicyContext()
    name = name.strip()
    low = name.lower()
    pol = _builtin(low, ctx)
    if pol is not None:
        return pol
    prefix, sep, rest = name.partition(":")
    if sep:
        if prefix.lower() not in _KINDS:
            _load_plugins()
        kind = _KINDS.get(prefix.lower())
        if kind is not None:
            return kind[0](rest, ctx)
    names = known_names(ctx)
    close = difflib.get_close_matches(low, [n.lower() for n in names], n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    raise UnknownPolicy(f"unknown policy {name!r}{hint} (known: {', '.join(names)})")


def resolve_all(names, ctx: PolicyContext | None = None) -> list[Policy]:
    """:func:`resolve` for several names (comma-separated strings accepted)."""
    out: list[Policy] = []
    for n in names:
        for part in str(n).split(","):
            if part.strip():
                out.append(resolve(part, ctx))
    return out
