"""The unit of an open-loop run's work and the one player of it.

A run's work is a list of :class:`Unit`: one agent (a reference policy or a
``model/strategy`` condition) on a chunk of consecutive keyframes of the run's order, numbered
by its place in the plan (``seq``). A unit is picklable. A :class:`UnitPlayer`, built from a
picklable :class:`PlayerSpec`, plays units wherever it lives: in the run's process, in a
worker process or in a Ray task (the executors of :mod:`harness.openloop.executors` differ
only in where players run and how limits and cassette writes are coordinated). Whatever plays
a unit, it resolves the same policies with the same context (the run's cadence included) and
gives the same records (the outcome model is batch-invariant,
:func:`~harness.openloop.session.make_predictor`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from harness.openloop.accounting import BudgetExceeded, LLMSetup
from harness.openloop.counters import DeltaCounter, RunStats
from harness.openloop.rollout import OpenLoopData, keyframe_batch, play_keyframes
from harness.openloop.session import make_predictor
from harness.types import DecisionRecord, KeyframeResult, Policy


@dataclass(frozen=True)
class LLMCondition:
    """One model x strategy condition of the run."""

    model: str
    strategy: str
    mode: str  # "live" | "replay"

    @property
    def agent(self) -> str:
        """Agent name in results: ``model/strategy``."""
        return f"{self.model}/{self.strategy}"


@dataclass
class Unit:
    """A chunk of work: one agent on consecutive keyframes of its to-do list.

    Attributes:
        seq: the unit's place in the plan (the run commits units in this order).
        condition: the LLM condition (``None``: a reference policy).
        tries: how often a player died playing it (a worker process or task).
    """

    agent: str
    keyframes: list[dict[str, Any]]
    condition: LLMCondition | None = None
    seq: int = 0
    tries: int = 0


@dataclass
class UnitOutcome:
    """What playing a unit gave.

    Attributes:
        kind: ``done`` (records), ``budget`` (``--max-cost`` reached) or ``error``.
        counters: the player's counter changes since its last outcome
            (:class:`~harness.openloop.counters.DeltaCounter`).
    """

    kind: Literal["done", "budget", "error"]
    results: list[KeyframeResult] = field(default_factory=list)
    decisions: list[DecisionRecord] = field(default_factory=list)
    message: str = ""
    counters: dict[str, dict[str, Any]] = field(default_factory=dict)


def policy_context(data: OpenLoopData, **kw: Any):
    """The one :class:`~harness.policies.PolicyContext` an open-loop run resolves its policies
    with: the run's game, recorded games and decision interval (its cadence)."""
    from harness.policies import PolicyContext

    return PolicyContext(config=data.config, dataset=data.dataset,
                         decision_interval=data.cadence.decision_interval, **kw)


@dataclass
class LLMSpec:
    """How the run's LLM conditions reach their models: the provider client's options.

    Picklable: the template registry is dropped and reloaded from ``templates_dir``.
    """

    registry: Any  # ModelRegistry, with the run's overrides
    templates: Any  # TemplateRegistry
    cassette_dir: Path
    record_mode: str
    offline: bool
    use_cache: bool
    max_cost: float | None
    strict_protocol: bool
    templates_dir: Path | None = None  # the run's extra template directory
    #: USD the run directory spent before this invocation (the budget is the run's:
    #: :func:`harness.openloop.accounting.spent_in_run`)
    spent_before: float = 0.0
    config: Any = None  # the run's LLMConfig (harness.runs.llm): it builds the client

    def __getstate__(self) -> dict[str, Any]:
        return {**self.__dict__, "templates": None}

    def template_registry(self) -> Any:
        """The templates (loaded here when this spec was pickled)."""
        if self.templates is None:
            from harness.prompts import load_registry

            self.templates = load_registry(self.templates_dir)
        return self.templates

    def client(self, **kw: Any):
        """A :class:`~harness.providers.client.ProviderClient` for these options (``kw``:
        the executor's limits and cassettes). The registry is rebuilt here, so that a spawned
        process registers its secrets too."""
        from harness.providers.registry import registry_from_dict
        from harness.runs.llm import LLMConfig

        reg = registry_from_dict({"models": [m.model_dump() for m in self.registry.models]},
                                 source=self.registry.source or "registry")
        cfg = self.config if self.config is not None else LLMConfig(
            offline=self.offline, use_cache=self.use_cache, strict_protocol=self.strict_protocol,
            record_mode="none" if self.offline else self.record_mode)
        # the cassette directory the plan resolved (the config's default is the same one)
        return cfg.model_copy(update={"cassettes": self.cassette_dir}).client(reg, **kw)


@dataclass
class PlayerSpec:
    """Everything a player builds its policies from (inherited by forked workers, else
    pickled)."""

    data: OpenLoopData
    model: Any  # OutcomeModel
    references: list[str]
    llm: LLMSpec | None = None
    #: the outcome-model predictor on (B, 20, 4) windows (default: the model's batch-
    #: invariant one, :func:`~harness.openloop.session.make_predictor`)
    predictor: Callable[[Any], Any] | None = None


class UnitPlayer:
    """Plays units: the reference policies resolved once, the LLM policies on first use.

    Args:
        spec: what it plays with.
        client: ``llm_spec -> ProviderClient`` (the executor's limits and cassettes; default:
            :meth:`LLMSpec.client` with none).
        spend: the run's live spend (:class:`~harness.openloop.accounting.Spend`; default:
            this player's own).
        max_cost: the budget this player may spend (default: the spec's ``max_cost``).
        llm_policy: ``condition -> Policy`` instead of the registry models' LLM policies (a
            stand-in for tests and experiments: it plays in this process only).
    """

    def __init__(self, spec: PlayerSpec, *, client: Callable[[LLMSpec], Any] | None = None,
                 spend: Any = None, max_cost: float | None = None,
                 llm_policy: Callable[[LLMCondition], Policy] | None = None) -> None:
        from harness.policies import resolve

        self.spec = spec
        self.predict = spec.predictor or make_predictor(spec.model)
        ctx = policy_context(spec.data)
        self.references: dict[str, Policy] = {n: resolve(n, ctx) for n in spec.references}
        self._client_factory = client or (lambda llm: llm.client())
        self._spend = spend
        self._max_cost = max_cost if max_cost is not None else (spec.llm and spec.llm.max_cost)
        #: the run's earlier spend counts against the spec's budget (a share given as
        #: ``max_cost`` is this player's own)
        self._spent_before = (spec.llm.spent_before if max_cost is None and spec.llm
                              else 0.0)
        self.stats = RunStats()
        self.counters = DeltaCounter(self.stats)
        self.setup: LLMSetup | None = None
        self.client: Any = None
        self._llm_policies: dict[str, Policy] = {}
        self._llm_policy = llm_policy

    def _llm(self) -> LLMSetup:
        if self.setup is None:
            llm = self.spec.llm
            if llm is None:
                raise RuntimeError("an LLM unit for a player without LLM conditions")
            self.client = self._client_factory(llm)
            self.setup = LLMSetup.for_data(llm.template_registry(), self.client, self.spec.data,
                                           max_cost=self._max_cost,
                                           strict_protocol=llm.strict_protocol,
                                           spend=self._spend, stats=self.stats,
                                           spent_before=self._spent_before)
        return self.setup

    def policy(self, unit: Unit) -> Policy:
        """The policy that plays ``unit``."""
        c = unit.condition
        if c is None:
            return self.references[unit.agent]
        p = self._llm_policies.get(unit.agent)
        if p is None:
            p = (self._llm_policy(c) if self._llm_policy is not None
                 else self._llm().llm_policy(c.model, c.strategy))
            self._llm_policies[unit.agent] = p
        return p

    async def play(self, unit: Unit) -> UnitOutcome:
        """Play one unit; never raises for the unit's own failure (an ``error`` outcome)."""
        c = unit.condition
        try:
            batch = keyframe_batch(unit.keyframes, self.spec.data.dataset.index_of)
            res, dec = await play_keyframes(self.spec.data, batch, self.policy(unit),
                                            self.predict, agent=unit.agent,
                                            model=c and c.model, strategy=c and c.strategy)
        except BudgetExceeded as exc:
            return UnitOutcome("budget", message=str(exc), counters=self.counters())
        except Exception as exc:  # noqa: BLE001 - one condition failing does not stop others
            return UnitOutcome("error", message=f"{type(exc).__name__}: {exc}",
                               counters=self.counters())
        return UnitOutcome("done", res, dec, counters=self.counters())

    def spent(self) -> float:
        """USD this player's LLM calls spent live (its share of the run's spend)."""
        return 0.0 if self.setup is None else self.setup.cost_so_far

    def close(self) -> None:
        """Close the provider client (its cassettes and cache)."""
        if self.client is not None:
            self.client.close()
            self.client = None
