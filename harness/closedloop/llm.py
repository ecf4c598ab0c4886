"""LLM policies in closed-loop play (Methods 4.4 with ``llm:<model>/<strategy>`` players): the
provider setup, the preflight, the dry-run estimate and the ``--max-cost`` budget.

The machinery is the open loop's, not a copy: the preflight rows are
:func:`harness.openloop.preflight.preflight_row` (credentials, cassette coverage, mode live /
replay / skip, cost), the estimates :func:`harness.openloop.estimate.complete_estimate` (tokens,
USD range, time), the accounting :class:`harness.openloop.accounting.LLMSetup` (calls, tokens,
live spend into a :class:`~harness.openloop.counters.RunStats`; ``--max-cost`` raises
:class:`~harness.openloop.accounting.BudgetExceeded`).

Closed-loop specifics (docs/closedloop.md "LLM policies"):

* a closed-loop pairing cannot drop a player, so a skipped ``llm:`` policy (no key, no cassette)
  refuses the command (:class:`LLMSkipped`) instead of being left out as ``harness run`` does;
* the planned calls are an **upper bound**: every game an LLM seat plays makes one call per
  decision point (every ``interval`` frames, 0.5 s) up to the game's time limit
  (``GameConfig.max_duration_s``); a game that ends sooner makes fewer.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness.game import DEFAULT_CONFIG, GameConfig
from harness.openloop.estimate import Estimate
from harness.openloop.preflight import PreflightRow
from harness.policies.reference import DECISION_INTERVAL
from harness.runs.llm import LLM_FIELDS, LLMConfig

LLM_PREFIX = "llm:"
#: Initial conditions whose first 20 frames are rendered to count prompt tokens.
SAMPLE_GAMES = 8


class LLMSkipped(ValueError):
    """An ``llm:`` policy can neither call its model nor replay it (no key, no cassette)."""


class LLMOptions(LLMConfig):
    """How ``llm:`` policies reach their models in closed-loop play: the one
    :class:`~harness.runs.llm.LLMConfig` (registry, templates, cassettes, cache, record mode,
    offline, concurrency, rpm/tpm, ``max_cost``, strict protocol, endpoint check, backend),
    with what the closed loop's prompts need besides (ignored when no ``llm:`` policy plays).

    Attributes:
        outcome_model: the outcome model directory (the snapshot's cumulative entropy).
        paper_threshold: render the paper's entropy threshold 5.27.
    """

    outcome_model: Path | None = None
    paper_threshold: bool = False

    def llm_config(self) -> LLMConfig:
        """The :class:`~harness.runs.llm.LLMConfig` part."""
        return LLMConfig(**{k: getattr(self, k) for k in LLM_FIELDS})


def is_llm(name: str) -> bool:
    """Whether a policy name is an ``llm:`` policy (``<model>/<strategy>`` too)."""
    from harness.policies.registry import policy_name

    return policy_name(name).lower().startswith(LLM_PREFIX)


def decisions_per_game(config: GameConfig = DEFAULT_CONFIG,
                       interval: int = DECISION_INTERVAL) -> int:
    """Decision points of one seat in a game that lasts to its time limit (frames 0, 10, ...
    before ``max_frames``): 120 at the paper's 0.5 s cadence and the 60 s cap."""
    return math.ceil(config.max_frames / interval)


def llm_seats(pairs: Sequence[tuple[str, str]], games: int) -> dict[str, int]:
    """Game seats each ``llm:`` policy holds in ``games`` games of every (pedestrian,
    vehicle) pairing (self-play: both seats)."""
    out: dict[str, int] = {}
    for a, b in pairs:
        for p in (a, b):
            if is_llm(p):
                out[p] = out.get(p, 0) + games
    return out


@dataclass
class ClosedLoopPlan:
    """What closed-loop play with ``llm:`` policies will take, before any game.

    Attributes:
        what: ``match``, ``tournament`` or ``humanai``.
        games: games planned (those left to play, for a resumed tournament).
        seats: ``llm:`` policy -> game seats it holds.
        decisions_per_game: calls of one seat in a game that lasts to the time limit.
        preflight: one row per model (planned calls: the upper bound).
        estimates: one per ``llm:`` policy (calls: the upper bound).
        warnings: e.g. ``--max-cost`` cannot bound an unpriced model (``--allow-unpriced``).
    """

    what: str
    games: int
    seats: dict[str, int]
    decisions_per_game: int
    preflight: list[PreflightRow] = field(default_factory=list)
    estimates: list[Estimate] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def planned_calls(self) -> int:
        """LLM calls at most (every game to its time limit)."""
        return sum(e.calls for e in self.estimates)

    def estimate(self) -> list[Estimate]:
        """The per-policy estimates (as :meth:`RunPlan.estimate` of the open loop)."""
        return self.estimates


def parse_llm(name: str, registry: Any, templates: Any) -> tuple[str, str, str]:
    """``(name, registry model, strategy)`` of an ``llm:`` policy name: the name the policy
    gives itself (the model as written, the strategy as its template id), the model as the
    registry spells it.

    Raises:
        ValueError: not ``llm:<model>/<strategy>``, an unknown model or template.
    """
    from harness.policies.registry import policy_name
    from harness.prompts.selectors import canonical_id

    rest = policy_name(name)[len(LLM_PREFIX):]
    model, sep, strategy = rest.partition("/")
    if not sep or not model or not strategy:
        raise ValueError(f"llm policy {name!r}: expected llm:<model>/<strategy>, "
                         "e.g. llm:deepseek-v4-flash/hsn")
    spec = registry.get(model)
    strategy = canonical_id(strategy, templates.ids())
    return f"{LLM_PREFIX}{model}/{strategy}", spec.name, strategy


def canonical_names(names: Sequence[str], opts: LLMOptions | None = None) -> list[str]:
    """The names policies give themselves, without building them (``llm:`` names parsed by
    :func:`parse_llm`, others resolved): a dry run's tournament pairings. An LLM condition is
    one agent under either name: ``M/S`` (the open loop's) is ``llm:M/S``
    (:func:`harness.policies.registry.policy_name`).

    Raises:
        ValueError, KeyError: an unknown policy, model or template; an unknown model or
            strategy of an ``llm:`` name suggests the closest ``llm:<model>/<strategy>``.
    """
    from harness.policies import PolicyContext, resolve

    opts = opts or LLMOptions()
    out = []
    reg = templates = None
    for n in names:
        if is_llm(n):
            if reg is None:
                from harness.prompts import load_registry as load_templates

                reg, templates = opts.load_registry(), load_templates(opts.templates)
            try:
                out.append(parse_llm(n, reg, templates)[0])
            except (ValueError, KeyError) as exc:
                raise ValueError(_llm_hint(n, exc, reg, templates)) from None
        else:
            out.append(resolve(n, PolicyContext()).name)
    return out


def _llm_hint(name: str, exc: BaseException, registry: Any, templates: Any) -> str:
    """The error of an ``llm:`` name that does not parse, with the closest ``llm:M/S`` names
    (over both spellings: difflib on the registry's models x the templates' strategies)."""
    import difflib

    from harness.policies.registry import policy_name

    msg = str(exc.args[0]) if exc.args else str(exc)
    given = policy_name(name)
    model, _, strategy = given[len(LLM_PREFIX):].partition("/")
    models = difflib.get_close_matches(model, registry.names(), n=2, cutoff=0.5) or [model]
    strats = difflib.get_close_matches(strategy.lower(), templates.ids(), n=1, cutoff=0.5) \
        or [strategy]
    close = [f"{LLM_PREFIX}{m}/{s}" for m in models for s in strats
             if m in registry.names() and s in templates.ids() and f"{LLM_PREFIX}{m}/{s}" != given]
    hint = f"; did you mean {' or '.join(close)}?" if close else ""
    return f"policy {name.strip()!r}: {msg}{hint}"


def plan_llm(seats: dict[str, int], games: int, opts: LLMOptions, *, what: str,
             initial: dict[str, np.ndarray] | None = None,
             pairings: dict[str, int] | None = None,
             config: GameConfig = DEFAULT_CONFIG, check: bool = False) -> ClosedLoopPlan:
    """The preflight and the estimates of closed-loop play; no provider is called.

    Args:
        seats: ``llm:`` policy -> game seats (names as :func:`canonical_names` gives them).
        games: games planned.
        opts: how the models are reached.
        what: the command (for messages).
        initial: initial conditions of the games (``initial_conditions``); the first
            :data:`SAMPLE_GAMES` are rendered to count prompt tokens.
        pairings: ``llm:`` policy -> batches it plays, one after the other (default 1 each):
            a decision point waits for its answers, so the time is at least one latency per
            decision point of each.
        config: game constants (the time limit).
        check: check each live model's endpoint and key (``opts.check_endpoints``; as
            ``harness run`` does, :func:`harness.openloop.preflight.check_endpoints`).

    Raises:
        LLMSkipped: a model can neither be called nor replayed (one line: the policy, why, and
            how to enable it).
        PreflightRefused: a live model's endpoint is unreachable or rejects its key.
        ValueError: ``max_cost`` cannot bound a live model whose price is unknown (unless
            ``allow_unpriced``); an unknown model or template.
    """
    from harness.openloop.estimate import complete_estimate, recorded_usage
    from harness.openloop.preflight import preflight_row, price_check
    from harness.prompts import load_registry as load_templates
    from harness.providers.limits import LocalCassettes

    reg, templates = opts.load_registry(), load_templates(opts.templates)
    dpg = decisions_per_game(config)
    plan = ClosedLoopPlan(what, games, dict(seats), dpg)
    parsed = {n: parse_llm(n, reg, templates)[1:] for n in seats}
    models = list(dict.fromkeys(m for m, _ in parsed.values()))
    store = LocalCassettes(opts.cassette_dir())
    try:
        prompts = {s: _sample_prompts(templates, s, initial, config)
                   for s in {s for _, s in parsed.values()}}
        rows = {}
        for m in models:
            mine = [n for n, (mm, _) in parsed.items() if mm == m]
            hashes = {templates.template_hash(parsed[n][1]) for n in mine}
            tokens = max((_chars(prompts[parsed[n][1]]) // 4 for n in mine), default=0)
            rows[m] = preflight_row(reg.get(m), hashes, sum(seats[n] for n in mine) * dpg,
                                    tokens, cassette_dir=opts.cassette_dir(),
                                    offline=opts.offline, cassettes=store)
        plan.preflight = list(rows.values())
        for n, (m, s) in parsed.items():
            r = rows[m]
            if r.mode == "skip":
                raise LLMSkipped(_skip_message(n, r, opts))
            rec = recorded_usage(store, m).get(templates.template_hash(s))
            e = complete_estimate(Estimate(n, m, s, r.mode, calls=seats[n] * dpg), reg.get(m),
                                  rec, prompts[s])
            latency = rec["latency_s"] if rec and rec["latency_s"] else None
            if e.live_calls and latency:  # the decision points of a batch follow one another
                e.time_s = max(e.time_s, (pairings or {}).get(n, 1) * dpg * latency)
            plan.estimates.append(e)
    finally:
        store.close()
    plan.warnings += price_check(opts.max_cost, opts.allow_unpriced,
                                 [reg.get(m) for m in models], plan.preflight)
    if check and opts.check_endpoints and not opts.offline:
        from harness.openloop.preflight import check_endpoints

        check_endpoints(plan.preflight, [reg.get(m) for m in models])
    return plan


def _skip_message(name: str, row: PreflightRow, opts: LLMOptions) -> str:
    """One line: which policy cannot play, why, and how to enable it."""
    if opts.offline:
        how = ("drop --offline to call it live, or give --cassettes a directory holding its "
               "recordings")
    elif row.credentials.startswith("missing "):
        var = row.credentials[len("missing "):]
        how = (f"set {var} in the environment or a .env file (`harness models check` tests "
               "it), or give --cassettes a directory holding its recordings")
    else:
        how = "start its endpoint, or give --cassettes a directory holding its recordings"
    return (f"{name} cannot play: {row.reason} (a closed-loop game cannot leave a player out); "
            f"{how}")


def _chars(prompts: list[list[dict[str, str]]]) -> int:
    if not prompts:
        return 0
    return round(sum(sum(len(x["content"]) for x in m) for m in prompts) / len(prompts))


def _sample_prompts(templates: Any, strategy: str, initial: dict[str, np.ndarray] | None,
                    config: GameConfig) -> list[list[dict[str, str]]]:
    """Rendered prompts of a full 20-frame snapshot (the first 20 frames at the initial speeds)
    of the first :data:`SAMPLE_GAMES` games, once as each role: the length of a mid-game
    prompt. The entropy threshold and v_mean are the paper's (the token count barely depends
    on them; no outcome model is loaded)."""
    from harness.norms.advantage import opening_advantage
    from harness.policies.llm import prompt_context

    if initial is None:
        return []
    n = min(SAMPLE_GAMES, len(initial["ped_x0"]))
    frames = np.arange(20)
    t = frames * config.dt
    out = []
    for i in range(n):
        x0, y0 = float(initial["ped_x0"][i]), float(initial["veh_y0"][i])
        vp, vv = float(initial["ped_v0"][i]), float(initial["veh_v0"][i])
        states = np.stack([x0 + vp * t, np.full(20, vp), y0 + vv * t, np.full(20, vv)], axis=1)
        role = "ped" if i % 2 == 0 else "veh"
        ctx = prompt_context(states, frames, np.zeros(20), role, np.array([x0, y0, vp, vv]),
                             v_mean=config.svo_v_mean, entropy_threshold=5.27,
                             opening_advantage=opening_advantage, config=config)
        out.append(templates.render(strategy, ctx).messages)
    return out


@dataclass
class LLMSession:
    """Resolved policies and what ``llm:`` policies play with.

    Attributes:
        policies: the resolved policies, in the order named.
        predictor: the outcome model's predictor (``None`` without ``llm:`` policies).
        setup: the :class:`~harness.openloop.accounting.LLMSetup` (its ``stats``: calls,
            tokens, USD so far; ``None`` without ``llm:`` policies).
    """

    policies: list
    predictor: Any = None
    setup: Any = None
    record: Any = None  # SpendRecord of the output directory (the budget is the run's)

    @property
    def stats(self):
        """The run's counters (``None`` without ``llm:`` policies)."""
        return None if self.setup is None else self.setup.stats

    def flush_spend(self) -> None:
        """Record the live spend so far in the output directory's events.jsonl (with an
        output directory and ``llm:`` policies; else nothing)."""
        if self.record is not None:
            self.record.flush()


@contextlib.contextmanager
def closed_loop_policies(names: Sequence[str], opts: LLMOptions | None = None,
                         config: GameConfig = DEFAULT_CONFIG, run_dir: Path | None = None
                         ) -> Iterator[LLMSession]:
    """Resolve policy names; set up the provider client, accounting and outcome model only
    when an ``llm:`` policy is named (closed when the block ends).

    With ``run_dir`` (the experiment's output directory) the budget is the directory's, as
    a run directory's (docs/openloop.md "Budget"): what it spent in earlier invocations
    (:func:`~harness.openloop.accounting.spent_in_run`) counts against ``opts.max_cost``,
    and this invocation's live spend is appended to its events.jsonl as it is counted
    (:meth:`LLMSession.flush_spend`) and when the block ends.

    Raises:
        ValueError: a policy that replays a recording (closed-loop games have none), an
            unknown policy, model or template.
    """
    from harness.policies import PolicyContext, resolve

    opts = opts or LLMOptions()
    ctx = PolicyContext(config=config)
    client = None
    session = LLMSession([])
    try:
        if any(is_llm(n) for n in names):
            from harness.norms.outcome_model import load_outcome_model
            from harness.openloop.accounting import LLMSetup
            from harness.openloop.session import make_predictor
            from harness.prompts import load_registry as load_templates

            model = load_outcome_model(opts.outcome_model)
            client = opts.client()
            ctx.llm = session.setup = LLMSetup.for_model(
                load_templates(opts.templates), client, model, config=config,
                paper_threshold=opts.paper_threshold, max_cost=opts.max_cost,
                strict_protocol=opts.strict_protocol)
            session.predictor = make_predictor(model)
            if run_dir is not None:
                from harness.openloop.accounting import SpendRecord, spent_in_run

                spent = spent_in_run(run_dir)
                session.setup.spent_before = session.setup.stats.spent_before = spent
                session.record = SpendRecord.to_file(run_dir, session.setup.stats)
            session.setup.stats.max_cost = opts.max_cost
        session.policies = [resolve(n, ctx) for n in names]
        for p in session.policies:
            if getattr(p, "reproduces_recording", False):
                raise ValueError(f"policy {p.name!r} replays a recording; closed-loop games "
                                 "have none")
        if session.setup is not None:
            session.setup.stats.start_play()
        yield session
    finally:
        session.flush_spend()
        if client is not None:
            client.close()



def preflight_play(pairs: Sequence[tuple[str, str]], games: int, opts: LLMOptions | None, *,
                   what: str, initial: dict[str, np.ndarray] | None, display: Any = None,
                   config: GameConfig = DEFAULT_CONFIG, check: bool = True
                   ) -> ClosedLoopPlan | None:
    """The preflight of closed-loop play, shown on ``display``: ``None`` when no ``llm:``
    policy plays. ``pairs`` (canonical names, :func:`canonical_names`) are the batches played
    one after the other, ``games`` games each.

    Raises:
        LLMSkipped, ValueError: as :func:`plan_llm` (before any game).
    """
    seats = llm_seats(pairs, games)
    if not seats:
        return None
    batches = {n: sum(n in ab for ab in pairs) for n in seats}
    plan = plan_llm(seats, len(pairs) * games, opts or LLMOptions(), what=what,
                    initial=initial, pairings=batches, config=config, check=check)
    if display is not None:
        display.preflight(plan)
        for w in plan.warnings:
            display.warn(w)
    return plan
