"""The LLM side of a run: the ``llm:<model>/<strategy>`` policies and their accounting.

:class:`LLMSetup` builds the LLM policies of a run (or of closed-loop play) and observes their
calls: calls, retries, violations, tokens and live spend go into a
:class:`~harness.openloop.counters.RunStats`, and ``--max-cost`` stops live calls once the
run's spend (:class:`Spend`, or :class:`SharedSpend` across worker processes) reaches it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from harness.game import DEFAULT_CONFIG, GameConfig
from harness.openloop.counters import RunStats
from harness.openloop.rollout import OpenLoopData
from harness.policies.reference import DECISION_INTERVAL


class BudgetExceeded(RuntimeError):
    """The run reached --max-cost."""


@dataclass
class LLMSetup:
    """The LLM side of a run: templates, provider client and the accounting hooks.

    It builds the ``llm:<model>/<strategy>`` policies (:meth:`llm_policy`) and is their
    :class:`~harness.policies.llm.CallObserver`: it counts calls, retries, violations and live
    spend into the run's :class:`RunStats` and stops live calls at ``--max-cost``. With worker
    processes every worker has one, and ``spend`` is the run's total spend shared by all of
    them (:class:`SharedSpend`), so the budget holds across workers.
    """

    templates: Any  # harness.prompts.TemplateRegistry
    client: Any  # harness.providers.ProviderClient
    entropy_threshold: float
    v_mean: float
    opening_advantage: Any  # (role, ped_x0, veh_y0, ped_v0, veh_v0) -> bool
    config: GameConfig = DEFAULT_CONFIG
    stats: RunStats = field(default_factory=RunStats)
    max_cost: float | None = None
    strict_protocol: bool = False
    spend: Any = None  # Spend: the run's live spend (default: this process's)
    decision_interval: int = DECISION_INTERVAL  # frames between an LLM's decisions

    def __post_init__(self) -> None:
        if self.spend is None:
            self.spend = Spend()
        self._metered = hasattr(self.client, "meter")
        if self._metered:  # spend counted the moment an answer arrives
            self.client.meter = lambda model, usd: self.spend.add(usd or 0.0)  # None: unknown
        if self.max_cost is not None and hasattr(self.client, "gate"):
            # checked again when an attempt holds its slot: calls queued behind the
            # concurrency limit do not start once the budget is spent
            self.client.gate = self._gate

    def _gate(self, model: str) -> None:
        if self.max_cost is not None and self.cost_so_far >= self.max_cost:
            raise BudgetExceeded(f"--max-cost {self.max_cost:.2f} USD reached "
                                 f"({self.cost_so_far:.2f} USD spent)")

    @property
    def cost_so_far(self) -> float:
        """USD spent on live calls so far by the whole run."""
        return self.spend.total()

    @classmethod
    def for_data(cls, templates: Any, client: Any, data: OpenLoopData, **kw: Any) -> LLMSetup:
        """The setup of an open-loop run over ``data`` (its threshold, v_mean and rules)."""
        kw.setdefault("decision_interval", data.cadence.decision_interval)
        return cls(templates, client, data.entropy_threshold, data.v_mean,
                   data.opening_advantage, data.config, **kw)

    @classmethod
    def for_model(cls, templates: Any, client: Any, model: Any, *,
                  paper_threshold: bool = False, config: GameConfig = DEFAULT_CONFIG,
                  **kw: Any) -> LLMSetup:
        """The setup for closed-loop play with an outcome model (threshold, v_mean)."""
        from harness.norms.advantage import opening_advantage

        thr = model.paper_entropy_threshold if paper_threshold else model.entropy_threshold
        return cls(templates, client, thr, model.v_mean, opening_advantage, config, **kw)

    def llm_policy(self, model: str, strategy: str):
        """The policy of one model x strategy condition (``llm:<model>/<strategy>``)."""
        from harness.policies.llm import LLMPolicy

        return LLMPolicy(model, strategy, self.templates, self.client,
                         entropy_threshold=self.entropy_threshold, v_mean=self.v_mean,
                         opening_advantage=self.opening_advantage,
                         strict_protocol=self.strict_protocol, observer=self,
                         config=self.config, interval=self.decision_interval)

    def before_call(self, agent: str) -> None:
        """Refuse further calls once ``--max-cost`` is reached."""
        if self.max_cost is not None and self.cost_so_far >= self.max_cost:
            raise BudgetExceeded(f"--max-cost {self.max_cost:.2f} USD reached "
                                 f"({self.cost_so_far:.2f} USD spent)")

    def after_call(self, agent: str, completion, parsed) -> None:
        """Count the call, run-wide and for its condition; replayed answers carry their
        recorded cost: not spent now."""
        st, u = self.stats, completion.usage
        c = st.agent(agent)
        st.calls += 1
        c.calls += 1
        st.retries += u.retries
        c.retries += u.retries
        st.prompt_tokens += u.prompt_tokens or 0
        c.prompt_tokens += u.prompt_tokens or 0
        st.completion_tokens += u.completion_tokens or 0
        c.completion_tokens += u.completion_tokens or 0
        if completion.source == "live":
            st.live_calls += 1
            c.live_calls += 1
            cost = (u.cost_usd or 0.0) + u.failed_cost_usd
            st.cost_usd += cost
            c.cost_usd += cost
            if not self._metered:
                self.spend.add(cost)
            if u.cost_usd is None:  # the model's price is unknown: so is the total
                st.cost_unknown = c.cost_unknown = True
        if parsed.violation:
            st.violations += 1
            c.violations += 1

    def on_failure(self, agent: str, error: str) -> None:
        """A call that failed for good (recorded as a failed decision)."""
        self.stats.agent(agent)


class Spend:
    """Live spend of one process (USD)."""

    def __init__(self) -> None:
        self._total = 0.0

    def add(self, usd: float) -> None:
        """Count a live call's cost."""
        self._total += usd

    def total(self) -> float:
        """USD spent so far."""
        return self._total


class SharedSpend(Spend):
    """Live spend shared by the worker processes of a run (a double in shared memory).

    Args:
        value: a ``multiprocessing.Value("d")`` created by the parent before the workers.
    """

    def __init__(self, value: Any) -> None:
        self.value = value

    def add(self, usd: float) -> None:
        if usd:
            with self.value.get_lock():
                self.value.value += usd

    def total(self) -> float:
        return float(self.value.value)
