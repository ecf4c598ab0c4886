"""The LLM side of a run: the ``llm:<model>/<strategy>`` policies and their accounting.

:class:`LLMSetup` builds the LLM policies of a run (or of closed-loop play) and observes their
calls: calls, retries, violations, tokens and live spend go into a
:class:`~harness.openloop.counters.RunStats`, and ``--max-cost`` stops live calls once the
run's spend (:class:`Spend`, or :class:`SharedSpend` across worker processes) reaches it.

The budget belongs to the run, not to one invocation (docs/openloop.md "Budget"): what a run
directory has spent is read from its own records (:func:`spent_in_run`: the ``spend`` events
the ledger appends to ``events.jsonl`` as calls are counted), so a second invocation, a
resume after Ctrl-C or kill -9, starts from what was already spent, and :func:`budget_check`
says whether a budget is reached. Both are free of open-loop specifics (any run directory
with an ``events.jsonl``: the closed loop's too).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from harness.game import DEFAULT_CONFIG, GameConfig
from harness.openloop.counters import RunStats
from harness.openloop.rollout import OpenLoopData
from harness.policies.reference import DECISION_INTERVAL


class BudgetExceeded(RuntimeError):
    """The run reached --max-cost."""


#: The ``event`` of an ``events.jsonl`` line that records live spend (``usd``, ``live_calls``).
SPEND_EVENT = "spend"
#: What a budget stop tells the user to do.
BUDGET_FIX = "raise --max-cost to continue (the budget is the run's, over every invocation)"


def format_usd(usd: float) -> str:
    """USD as every budget figure prints it (one rounding: 4 decimals)."""
    return f"{usd:.4f}"


def spent_of_budget(spent: float, max_cost: float | None) -> str:
    """The run's spend against its budget, as the progress and the summary print it:
    ``run: 0.0213 / 0.02 USD`` (``run: 0.0213 USD`` without a budget)."""
    return (f"run: {format_usd(spent)} USD" if max_cost is None
            else f"run: {format_usd(spent)} / {max_cost:g} USD")


def budget_reach(estimates: list[Any], max_cost: float | None, spent: float = 0.0, *,
                 per_keyframe: int = 1, unit: str = "keyframes") -> str | None:
    """Before the first live call: ``None`` unless the estimate's lower bound for the live
    calls left exceeds what the budget has left (``max_cost - spent``); then the one line
    that says how far the budget goes: its share of the estimate, the live calls, and the
    ``unit`` (keyframes: ``calls / per_keyframe``) of each live condition it covers
    (conditions are played side by side, so each gets about that share).

    ``estimates``: :class:`~harness.openloop.estimate.Estimate` rows (``mode``,
    ``live_calls``, ``cost_usd``, ``calls``, ``done``: the open loop's or the closed loop's).
    Unknown prices are left out (``--max-cost`` refuses them unless ``--allow-unpriced``)."""
    if max_cost is None:
        return None
    live = [e for e in estimates if e.mode == "live" and e.live_calls and e.cost_usd]
    lo = sum(e.cost_usd[0] for e in live)
    hi = sum(e.cost_usd[1] for e in live)
    left = max(0.0, max_cost - spent)
    if lo <= left:
        return None
    share = left / lo
    calls = sum(e.live_calls for e in live)
    todo = max((e.calls - e.done) // max(per_keyframe, 1) for e in live)
    est = f"{lo:,.2f}" if lo == hi else f"{lo:,.2f}-{hi:,.2f}"
    return (f"--max-cost {max_cost:g} USD ({format_usd(left)} USD left) is below the "
            f"estimate of the live calls left ({est} USD for {calls:,} calls): it goes about "
            f"{100 * share:.0f}% of the way (~{int(share * calls):,} live calls, ~"
            f"{int(share * todo):,} of {todo:,} {unit} of each of {len(live)} live "
            "condition(s)), then the run stops (exit 3; a larger --max-cost continues)")


def spend_event(usd: float, live_calls: int) -> dict[str, Any]:
    """An ``events.jsonl`` line recording ``usd`` spent on ``live_calls`` live calls (failed
    attempts' cost included)."""
    import time

    return {"time": time.time(), "event": SPEND_EVENT, "usd": usd, "live_calls": live_calls}


def spent_in_run(run_dir: str | Path) -> float:
    """USD spent on live calls in the run directory ``run_dir``, over all its invocations.

    The sum of the ``spend`` events of ``run_dir/events.jsonl`` (:func:`spend_event`, appended
    and fsync'd by the run's one writer as each unit's counters arrive, whether the unit's
    results were committed or not: a budget stop's, a failed one's). A directory written before
    spend events existed counts its committed live decisions' ``cost_usd`` instead. Unknown
    prices count 0 (``--max-cost`` refuses them unless ``--allow-unpriced``). A line a kill
    cut short is ignored. No directory: 0.
    """
    path = Path(run_dir)
    total, seen = 0.0, False
    events = path / "events.jsonl"
    if events.exists():
        with events.open("rb") as f:
            for line in f:
                if b'"spend"' not in line:
                    continue
                try:
                    ev = json.loads(line)
                except ValueError:  # a line cut short by a kill
                    continue
                if isinstance(ev, dict) and ev.get("event") == SPEND_EVENT:
                    seen = True
                    usd = ev.get("usd")
                    total += float(usd) if isinstance(usd, int | float) else 0.0
    if seen or not (path / "decisions.jsonl").exists():
        return total
    return _committed_live_cost(path / "decisions.jsonl")


def _committed_live_cost(path: Path) -> float:
    """USD of the live decisions of a decisions.jsonl (an older run directory's spend)."""
    total = 0.0
    with path.open("rb") as f:
        for line in f:
            try:
                d = json.loads(line)
            except ValueError:
                continue
            if isinstance(d, dict) and d.get("source") == "live":
                total += d.get("cost_usd") or 0.0
    return total


class SpendRecord:
    """The ``spend`` events of a run: :meth:`flush` appends what ``stats`` (a
    :class:`~harness.openloop.counters.RunStats`) spent live since the last flush, one
    :func:`spend_event`, through ``append`` (a list of events -> the directory's
    events.jsonl, flushed and fsync'd), so :func:`spent_in_run` reads it back in the next
    invocation, after a budget stop, Ctrl-C or kill -9 (what a kill cuts short is at most the
    calls since the last flush). The open loop's ledger appends through its run directory;
    closed-loop play (``match --out``, ``tournament``, ``humanai --out``) through
    :meth:`to_file`."""

    def __init__(self, stats: RunStats, append: Any) -> None:
        self.stats = stats
        self.append = append
        self._recorded = (stats.cost_usd, stats.live_calls)

    @classmethod
    def to_file(cls, run_dir: str | Path, stats: RunStats) -> SpendRecord:
        """A record appending to ``run_dir/events.jsonl`` (opened per flush)."""
        path = Path(run_dir) / "events.jsonl"

        def append(events: list[dict[str, Any]]) -> None:
            from harness.openloop.jsonl import JsonlWriter

            w = JsonlWriter(path)
            try:
                w.write_many(events)
            finally:
                w.close()

        return cls(stats, append)

    def flush(self) -> None:
        """Append the spend counted since the last flush (nothing when there is none)."""
        usd, calls = self._recorded
        d_usd, d_calls = self.stats.cost_usd - usd, self.stats.live_calls - calls
        if d_usd <= 0 and d_calls <= 0:
            return
        self.append([spend_event(d_usd, d_calls)])
        self._recorded = (self.stats.cost_usd, self.stats.live_calls)


def budget_check(spent: float, max_cost: float | None) -> str | None:
    """``None`` while ``spent`` (USD, the run's total: :func:`spent_in_run` plus this
    invocation's) is under ``max_cost`` (``None``: no budget); else the one line that says the
    budget is reached, with the run's spend and the remedy."""
    if max_cost is None or spent < max_cost:
        return None
    return (f"--max-cost {max_cost:g} USD reached: {format_usd(spent)} USD spent in this run; "
            f"{BUDGET_FIX}")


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
    spent_before: float = 0.0  # USD the run spent before this invocation (spent_in_run)

    def __post_init__(self) -> None:
        if self.spend is None:
            self.spend = Spend()
        self._metered = hasattr(self.client, "meter")
        if self._metered:  # spend counted the moment an answer arrives
            self.client.meter = lambda model, usd: self.spend.add(usd or 0.0)  # None: unknown
        if hasattr(self.client, "on_attempt_failure"):  # every failed attempt, for events.jsonl
            self.client.on_attempt_failure = self._attempt_failed
        if self.max_cost is not None and hasattr(self.client, "gate"):
            # checked again when an attempt holds its slot: calls queued behind the
            # concurrency limit do not start once the budget is spent
            self.client.gate = self._gate

    def _gate(self, model: str) -> None:
        why = budget_check(self.cost_so_far, self.max_cost)
        if why:
            raise BudgetExceeded(why)

    @property
    def cost_so_far(self) -> float:
        """USD spent on live calls so far by the whole run (earlier invocations included)."""
        return self.spent_before + self.spend.total()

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
        self._gate(agent)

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

    def _attempt_failed(self, model: str, meta: dict[str, Any], exc: Exception,
                        attempt: int) -> None:
        """A failed live attempt (retried or not): counted by kind and kept as an
        ``attempt_failed`` event."""
        self.stats.failure(f"{model}/{meta.get('strategy')}",
                           failure_event("attempt_failed", model, meta, exc, attempt=attempt))

    def on_failure(self, agent: str, error: str, exc: Exception | None = None,
                   meta: dict[str, Any] | None = None) -> None:
        """A call that failed for good (recorded as a failed decision): its retries are
        counted, and it is a ``decision_failed`` event; a call that made no attempt (a
        cassette miss) is counted by its kind too (a failed attempt was counted already)."""
        c = self.stats.agent(agent)
        if exc is None:
            return
        retried = max(int(getattr(exc, "attempts", 0) or 0) - 1, 0)
        self.stats.retries += retried
        c.retries += retried
        model = agent.split("/", 1)[0]
        ev = failure_event("decision_failed", model, meta or {}, exc, message=error)
        self.stats.failure(agent, ev, count=not getattr(exc, "attempts", 0))


def failure_event(event: str, model: str, meta: dict[str, Any], exc: Exception, *,
                  attempt: int | None = None, message: str | None = None) -> dict[str, Any]:
    """An events.jsonl line of a failure: its kind (:func:`harness.providers.retry.
    failure_kind`), model, keyframe and decision, HTTP status and scrubbed message."""
    import time

    from harness.providers.retry import failure_kind, status_of
    from harness.providers.secrets import scrub

    text = message if message is not None else (
        f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__)
    ev: dict[str, Any] = {"time": time.time(), "event": event, "kind": failure_kind(exc),
                          "model": model, "keyframe_id": meta.get("keyframe_id"),
                          "decision_index": meta.get("decision_index")}
    if attempt is not None:
        ev["attempt"] = attempt
    status = status_of(exc) if status_of(exc) is not None else getattr(exc, "status", None)
    if status is not None:
        ev["status"] = status
    ev["message"] = " ".join(scrub(text).split())[:300]
    return ev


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
