"""What a planned run will take, per condition, before any call: ``harness run --dry-run``.

For each model x strategy:

* **calls**: keyframes x the cadence's decisions per keyframe (Methods 4.2: 4), the calls
  made when no simulated game ends inside a keyframe's window (an early end makes fewer);
* **done**: the calls of keyframes the run directory already holds (a resume plays the rest);
* **from the cassette**: at most the exchanges recorded for the model and template (a replay
  pays nothing);
* **prompt tokens** per call: the recorded usage of the model and template where the cassette
  has answers, else counted on the rendered prompts of a sample of keyframes with the model's
  tokenizer (litellm's ``token_counter``), else about four characters a token;
* **completion tokens** per call: the recorded mean where there are answers, else from one
  token (a bare number) to ``max_tokens`` (a model configured with reasoning may use all of it);
* **USD** as a range over those completion tokens, at the registry's prices or litellm's price
  map (``None``: the price is unknown);
* **time**: the live calls at the model's concurrency (recorded latency, else
  :data:`DEFAULT_LATENCY_S`), and its ``rpm`` / ``tpm`` limits.

No provider is called: the estimate reads the plan, the cassettes and the run directory.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

#: Seconds per call assumed when the cassette has no recorded latency for the model.
DEFAULT_LATENCY_S = 2.0
#: Completion tokens assumed as the upper bound when the registry sets no ``max_tokens``.
DEFAULT_MAX_TOKENS = 1024
#: Keyframes whose first prompt is rendered to count prompt tokens.
SAMPLE_KEYFRAMES = 8


@dataclass
class Estimate:
    """What one condition (model x strategy) is expected to take.

    Attributes:
        calls: decisions planned (keyframes x the cadence's decisions per keyframe).
        done: of those, the calls of keyframes already in the run directory.
        replayed: of the rest, at most the exchanges the cassette holds (no cost).
        live_calls: the calls left to make live (``0`` for a replayed condition).
        prompt_tokens: per call; ``prompt_source``: ``recorded``, ``tokenizer`` or
            ``characters``.
        completion_tokens: per call, ``(low, high)``.
        cost_usd: ``(low, high)`` USD of the live calls, ``None`` when the price is unknown.
        time_s: seconds the live calls take at the model's limits.
        unmatched: cassette records of the model and template this run never asks (another
            endpoint, parameters or prompts): not replayed.
    """

    agent: str
    model: str
    strategy: str
    mode: str
    calls: int
    done: int = 0
    replayed: int = 0
    live_calls: int = 0
    prompt_tokens: int = 0
    prompt_source: str = "characters"
    completion_tokens: tuple[int, int] = (1, DEFAULT_MAX_TOKENS)
    cost_usd: tuple[float, float] | None = (0.0, 0.0)
    time_s: float = 0.0
    unmatched: int = 0


def estimates(plan: Any) -> list[Estimate]:
    """The :class:`Estimate` of every condition of ``plan``
    (:class:`~harness.openloop.plan.RunPlan`).

    Keyframes the run directory holds count zero. For a live condition, a call counts as
    replayed only if the cassette holds its exact request key: the keyframes still to do are
    played offline against the cassette (:func:`harness.openloop.probe.probe_replay`, the
    run's own replay code) when the cassette has any answer of the model and template, and
    each keyframe's live calls are the decisions it can still reach
    (:func:`~harness.openloop.probe.reachable_decisions`) from its first miss on. Records of
    the model and template that the run never asks (another endpoint, other parameters, a
    foreign cassette) are counted in :attr:`Estimate.unmatched` and named in the preflight
    row's reason.
    """
    from harness.openloop.probe import probe_replay, reachable_counts

    done, asked = _done_keyframes(plan)
    by_name = {s.name: s for s in plan.specs}
    prompts: dict[str, list] = {}  # strategy -> the sample's rendered prompts (every model's)
    conditions = [*plan.conditions, *_key_missing(plan)]
    recorded = {m: recorded_usage(plan.cassettes, m) for m in {c.model for c in conditions}}
    reach: dict[str, int] = {}  # keyframe id -> decisions it can reach
    out = []
    for c in conditions:
        spec = by_name[c.model]
        mine = plan.keyframes_of(c.agent)
        n = plan.cadence.n_decisions
        e = Estimate(c.agent, c.model, c.strategy, c.mode, calls=len(mine) * n)
        have = done.get(c.agent, set())
        todo = [k for k in mine if k["keyframe_id"] not in have]
        e.done = (len(mine) - len(todo)) * n
        th = plan.templates.template_hash(c.strategy)
        rec = recorded[c.model].get(th)
        if c.strategy not in prompts and not (rec and rec["prompt_tokens"]):
            prompts[c.strategy] = _sample_prompts(plan, c.strategy)
        replayed = live = None
        if c.mode == "live":
            if rec:
                probe = probe_replay(plan, c, todo)
                replayed, live = probe.replayed, probe.live
                e.unmatched = len(_keys_of(plan, c.model, th) - probe.asked - asked)
            else:
                if not reach:
                    reach.update(reachable_counts(plan, plan.keyframes))
                replayed, live = 0, sum(reach[k["keyframe_id"]] for k in todo)
        out.append(complete_estimate(e, spec, rec, prompts.get(c.strategy, []),
                                     replayed=replayed, live=live))
        if getattr(c, "key_missing", False):
            e.mode = KEY_MISSING
    _flag_unmatched(plan, out)
    return out


#: The mode column of a condition whose model has no key: estimated as if live.
KEY_MISSING = "key missing"


@dataclass(frozen=True)
class _KeyMissing:
    """A condition of a model skipped for its missing key, estimated as if live."""

    model: str
    strategy: str
    mode: str = "live"
    key_missing: bool = True

    @property
    def agent(self) -> str:
        return f"{self.model}/{self.strategy}"


def _key_missing(plan: Any) -> list[_KeyMissing]:
    """The conditions of the models the preflight skips for a missing key: a dry run without
    keys still shows what going live would take (calls, tokens, USD), never a silent $0."""
    return [_KeyMissing(r.model, s) for r in plan.preflight
            if r.mode == "skip" and r.credentials.startswith("missing")
            for s in _strategies(plan)]


def _strategies(plan: Any) -> list[str]:
    """The plan's strategies (the plan keeps none when no model plays)."""
    if plan.strategies:
        return list(plan.strategies)
    from harness.prompts import resolve_strategies

    return list(resolve_strategies(plan.config.strategies, plan.templates))


def _keys_of(plan: Any, model: str, template_hash: str) -> set[str]:
    """The request keys of ``model``'s cassette recorded with ``template_hash``."""
    return {k for k, r in plan.cassettes.cassette(model).index.items()
            if (r.get("template_hash") or "") == template_hash}


def _flag_unmatched(plan: Any, estimates_: list[Estimate]) -> None:
    """Name, in the preflight row of each live model, the cassette records the run will not
    replay (recorded through another endpoint, with other parameters or prompts: a foreign
    or mismatched cassette)."""
    per_model: dict[str, int] = {}
    for e in estimates_:
        if e.unmatched:
            per_model[e.model] = per_model.get(e.model, 0) + e.unmatched
    for r in plan.preflight:
        n = per_model.get(r.model)
        if n and "not replayed" not in r.reason:
            note = (f"cassette: {n:,} record(s) match no request of this run (another "
                    "endpoint, parameters or prompts): not replayed")
            r.reason = f"{r.reason}; {note}" if r.reason else note


def complete_estimate(e: Estimate, spec: Any, rec: dict[str, float] | None,
                      prompts: list[list[dict[str, str]]], *, replayed: int | None = None,
                      live: int | None = None) -> Estimate:
    """Fill in what ``e`` (its calls and done set) will take: replayed and live calls, tokens,
    USD and time, from the recorded answers ``rec`` of its model and template
    (:func:`recorded_usage`) or the rendered sample ``prompts``. ``replayed`` and ``live``,
    when given, are the calls counted by request key (:func:`estimates`); else at most the
    recorded answers replay. Shared by the open loop and the closed loop
    (:mod:`harness.closedloop.llm`)."""
    left = e.calls - e.done
    e.replayed = replayed if replayed is not None else (min(left, rec["n"]) if rec else 0)
    if live is not None:
        e.live_calls = live if e.mode == "live" else 0
    else:
        e.live_calls = left - e.replayed if e.mode == "live" else 0
    if rec and rec["prompt_tokens"]:
        e.prompt_tokens, e.prompt_source = rec["prompt_tokens"], "recorded"
    else:
        e.prompt_tokens, e.prompt_source = prompt_tokens_of(spec, prompts)
    max_tokens = int(spec.params.get("max_tokens") or DEFAULT_MAX_TOKENS)
    e.completion_tokens = ((rec["completion_tokens"],) * 2 if rec and rec["n"] >= 10
                           else (1, max_tokens))
    e.cost_usd = _cost(spec, e.live_calls, e.prompt_tokens, e.completion_tokens)
    latency = rec["latency_s"] if rec and rec["latency_s"] else DEFAULT_LATENCY_S
    e.time_s = _time(spec, e.live_calls, latency, e.prompt_tokens + e.completion_tokens[1])
    return e


def _done_keyframes(plan: Any) -> tuple[dict[str, set[str]], set[str]]:
    """``(agent -> keyframe ids the run directory already holds without failed decisions,
    the request keys its decisions asked)`` (a decision's ``prompt_hash`` is its request
    key)."""
    from harness.openloop.rundir import read_run

    if not (plan.run_dir / "results.jsonl").exists():
        return {}, set()
    try:
        rec = read_run(plan.run_dir)
    except (OSError, ValueError):  # another run, or damaged: the run itself will say so
        return {}, set()
    out: dict[str, set[str]] = {}
    for r in rec.results:
        if not r.failed_decisions:
            out.setdefault(r.agent, set()).add(r.keyframe_id)
    return out, {d.prompt_hash for d in rec.decisions if d.prompt_hash}


def recorded_usage(cassettes: Any, model: str) -> dict[str, dict[str, float]]:
    """template hash -> recorded answers of ``model`` in ``cassettes`` (a
    :class:`~harness.providers.limits.LocalCassettes`): their count and mean prompt tokens,
    completion tokens and latency."""
    index = cassettes.cassette(model).index
    sums: dict[str, list[float]] = {}
    for rec in index.values():
        u = rec.get("usage") or {}
        s = sums.setdefault(rec.get("template_hash") or "", [0, 0.0, 0.0, 0.0])
        s[0] += 1
        s[1] += u.get("prompt_tokens") or 0
        s[2] += u.get("completion_tokens") or 0
        s[3] += rec.get("latency_s") or 0.0
    return {h: {"n": int(n), "prompt_tokens": round(p / n), "completion_tokens": round(c / n),
                "latency_s": lat / n} for h, (n, p, c, lat) in sums.items() if n}


def _sample_prompts(plan: Any, strategy: str) -> list[list[dict[str, str]]]:
    """The rendered first prompts (messages) of a sample of the plan's keyframes."""
    from harness.openloop.rollout import keyframe_batch, keyframe_context

    sample = plan.keyframes[:SAMPLE_KEYFRAMES]
    if not sample:
        return []
    batch = keyframe_batch(sample, plan.dataset.index_of)
    return [plan.templates.render(strategy, keyframe_context(plan.data, batch, i)).messages
            for i in range(len(sample))]


def prompt_tokens_of(spec: Any, prompts: list[list[dict[str, str]]]) -> tuple[int, str]:
    """Mean prompt tokens of ``prompts`` with the model's tokenizer (else ~4 characters a
    token)."""
    if not prompts:
        return 0, "characters"
    try:
        from harness.providers.pricemap import count_tokens

        counts = count_tokens(spec.litellm_model, prompts)
        return round(sum(counts) / len(counts)), "tokenizer"
    except Exception:  # noqa: BLE001 - no tokenizer for this model here: characters
        chars = [sum(len(x["content"]) for x in m) for m in prompts]
        return round(sum(chars) / len(chars) / 4), "characters"


def _cost(spec: Any, calls: int, prompt_tokens: int, completion: tuple[int, int]
          ) -> tuple[float, float] | None:
    """USD of ``calls`` calls at the low and high completion tokens (``None``: no price)."""
    if calls == 0:
        return 0.0, 0.0
    from harness.providers.accounting import prices_of

    prices = prices_of(spec)
    if prices is None:
        return None
    p_in, p_out = prices
    return tuple(calls * (prompt_tokens * p_in + ct * p_out) / 1e6 for ct in completion)


def _time(spec: Any, calls: int, latency_s: float, tokens_per_call: int) -> float:
    """Seconds for ``calls`` at the model's concurrency, rpm and tpm."""
    if calls == 0:
        return 0.0
    t = calls * latency_s / spec.concurrency
    if spec.rpm:
        t = max(t, calls / spec.rpm * 60.0)
    if spec.tpm:
        t = max(t, calls * tokens_per_call / spec.tpm * 60.0)
    return t
