"""The preflight of a run: per model, its credentials, cassette coverage, mode (live, replay
or skip), planned calls and estimated cost, and for each live model the check of its endpoint
and key (:func:`check_endpoints`), before any keyframe is played."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from harness.openloop.config import ConfigError
from harness.openloop.rollout import PAPER_CADENCE, Cadence


@dataclass
class PreflightRow:
    """One model's line in the preflight table."""

    model: str
    credentials: str  # "present", "not needed" or "missing VAR"
    coverage: int  # cassette exchanges recorded for this model and the selected templates
    mode: str  # live | replay | skip
    planned_calls: int
    estimated_cost_usd: float | None
    reason: str = ""
    prompt_tokens: int = 0  # estimated per call (rendered sample prompt, ~4 characters a token)
    check: str = ""  # the live check: "checked: GET /models (HTTP 200)" ("": not checked)


class PreflightRefused(ConfigError):
    """Live models that cannot play: an endpoint that cannot be reached, a key it rejects
    (issue 23). Raised by the plan before anything is played or written.

    Attributes:
        refused: model -> why (one line each, secrets masked).
        rows: the preflight table, the refused models' ``check`` filled in.
    """

    def __init__(self, refused: dict[str, str], rows: list[PreflightRow]) -> None:
        self.refused = dict(refused)
        self.rows = list(rows)
        super().__init__(f"preflight refused {len(refused)} model(s): "
                         + "; ".join(self.lines()))

    def lines(self) -> list[str]:
        """One line per refused model: ``model: reason``."""
        return [f"{m}: {why}" for m, why in self.refused.items()]


def estimate_cost(n_calls: int, prompt_tokens: int, completion_tokens: int,
                  price_in_per_mtok: float | None, price_out_per_mtok: float | None
                  ) -> float | None:
    """Estimated USD for ``n_calls`` calls of the given token sizes; None without prices."""
    if price_in_per_mtok is None or price_out_per_mtok is None:
        return None
    return n_calls * (prompt_tokens * price_in_per_mtok + completion_tokens * price_out_per_mtok
                      ) / 1e6


def preflight(specs, strategies: list[str], templates, *, cassette_dir: Path, offline: bool,
              n_keyframes: int, cadence: Cadence = PAPER_CADENCE, sample_context=None,
              cassettes=None) -> list[PreflightRow]:
    """The preflight table: credentials, cassette coverage, mode, planned calls and cost.

    ``cassettes`` (a :class:`~harness.providers.limits.LocalCassettes`) counts the coverage
    from the cassettes the run then plays with (each file is read once).

    A model runs ``live`` when its key is present (or it needs none and its endpoint answers)
    and the run is not offline, ``replay`` when only its cassette can answer, and is skipped
    otherwise. Planned calls are the keyframes times the cadence's decisions per keyframe
    (:attr:`Cadence.n_decisions`) per strategy: the calls made when no simulated game ends
    inside a keyframe's window (each game that does makes the calls of its decision points
    before its end only).
    """
    hashes = {s: templates.template_hash(s) for s in strategies}
    planned = n_keyframes * cadence.n_decisions * len(strategies)
    prompt_tokens = 0
    if sample_context is not None:
        for s in strategies:
            text = "".join(m["content"] for m in templates.render(s, sample_context).messages)
            prompt_tokens = max(prompt_tokens, len(text) // 4)
    return [preflight_row(spec, hashes.values(), planned, prompt_tokens, cassette_dir=cassette_dir,
                          offline=offline, cassettes=cassettes) for spec in specs]


def preflight_row(spec, template_hashes, planned: int, prompt_tokens: int, *,
                  cassette_dir: Path, offline: bool, cassettes=None) -> PreflightRow:
    """One model's preflight row: credentials, coverage of ``template_hashes``, mode and the
    cost of ``planned`` calls of ``prompt_tokens`` each (the open loop's and the closed loop's,
    :mod:`harness.closedloop.llm`)."""
    from harness.providers.cassette import cassette_coverage
    from harness.providers.check import endpoint_up

    cov = (cassettes.cassette(spec.name).coverage() if cassettes is not None
           else cassette_coverage(cassette_dir, spec.name))
    coverage = sum(cov.get(h, 0) for h in template_hashes)
    names = spec.env_names()
    if spec.deployments:
        cred_ok, cred = _deployments_ready(spec, endpoint_up)
    elif not names and spec.backend != "litellm":  # another backend: no HTTP endpoint here
        cred_ok, cred = True, f"not needed (backend {spec.backend})"
    elif not names:
        cred_ok, cred = endpoint_up(spec.api_base), "not needed"
        if not cred_ok:
            cred = "not needed (endpoint down)"
    else:
        missing = [n for n in names if not os.environ.get(n)]
        cred_ok = not missing
        cred = "present" if cred_ok else f"missing {', '.join(missing)}"
    if cred_ok and not offline:
        mode, reason = "live", ""
    elif coverage > 0:
        mode = "replay"
        reason = "offline" if offline else f"{cred}; cassette only"
    else:
        mode = "skip"
        reason = ("offline and no cassette" if offline else f"{cred} and no cassette")
    price_in = price_out = None
    if mode == "live":  # the registry's prices, else litellm's price map
        from harness.providers.accounting import prices_of

        price_in, price_out = prices_of(spec) or (None, None)
    calls = 0 if mode == "skip" else planned
    live_calls = max(calls - coverage, 0) if mode == "live" else 0
    cost = estimate_cost(live_calls, prompt_tokens, 8, price_in, price_out)
    if cost is None and mode != "live":
        cost = 0.0
    return PreflightRow(spec.name, cred, coverage, mode, calls, cost, reason, prompt_tokens)


def unpriced_live(specs, rows: list[PreflightRow]) -> list[str]:
    """The live models whose price is unknown: ``--max-cost`` cannot bound their spend
    (docs/openloop.md "Preflight"; refused unless ``--allow-unpriced``)."""
    from harness.providers.accounting import price_known

    live = {r.model for r in rows if r.mode == "live"}
    return [s.name for s in specs if s.name in live and not price_known(s)]


def unpriced_message(max_cost: float, names: list[str]) -> str:
    """Why ``--max-cost`` cannot bound ``names`` (the warning; the refusal adds the fix)."""
    return (f"--max-cost {max_cost:g} USD cannot bound {', '.join(names)}: the price is "
            "unknown (in neither the registry's prices nor litellm's price map), so those "
            "calls' cost is not counted")


#: What the refusal of an unpriced live model under ``--max-cost`` adds to the message.
def price_check(max_cost: float | None, allow_unpriced: bool, specs,
                rows: list[PreflightRow]) -> list[str]:
    """The one "price unknown" rule of every experiment (docs/openloop.md "Preflight"): with
    ``max_cost``, a live model whose price is unknown is refused unless ``allow_unpriced``
    (then the warning is returned). Open loop (:mod:`harness.openloop.plan`) and closed loop
    (:mod:`harness.closedloop.llm`) both call it.

    Raises:
        ConfigError: ``max_cost`` cannot bound a live model (the message says the fix).
    """
    if max_cost is None:
        return []
    unbounded = unpriced_live(specs, rows)
    if not unbounded:
        return []
    why = unpriced_message(max_cost, unbounded)
    if not allow_unpriced:
        from harness.openloop.config import ConfigError

        raise ConfigError(f"{why}; {UNPRICED_FIX}")
    return [why]


UNPRICED_FIX = ("add `prices` to the registry entry, or pass --allow-unpriced to play it "
                "unbounded")


def _deployments_ready(spec, endpoint_up) -> tuple[bool, str]:
    """A model with deployments is live when one of them has its variables set (and, when
    keyless, answers): ``(ok, credentials column)``."""
    from harness.providers.errors import MissingAPIKeyError
    from harness.providers.routing import deployment_list

    try:
        usable, skipped = deployment_list(spec)
    except MissingAPIKeyError as exc:
        return False, f"missing {exc.env_var}"
    keyless = [d for d in usable if d["litellm_params"]["api_key"] == "no-key"]
    up = [d for d in keyless if endpoint_up(d["litellm_params"].get("api_base"))]
    n = len(spec.deployments)
    if keyless and not up and len(keyless) == len(usable):
        return False, f"not needed ({n} deployments down)"
    ready = len(usable) - len(keyless) + len(up)
    return True, f"{ready} of {n} deployments ready"


def check_endpoints(rows: list[PreflightRow], specs) -> None:
    """Check the endpoint and key of every ``live`` model of ``rows``
    (:func:`harness.providers.live_check.check_models`: GET /models with the model's
    credentials, or one 1-token call; models in parallel, each within
    :data:`~harness.providers.live_check.CHECK_BUDGET_S` seconds per deployment) and fill in
    each row's ``check``.

    Raises:
        PreflightRefused: a live model (any of its served deployments) is unreachable, its
            key is rejected, or its model or route is not found.
    """
    from harness.providers.live_check import check_models, refusal, summarize

    live = {r.model for r in rows if r.mode == "live"}
    # the endpoint check speaks HTTP through litellm; another backend is its own
    checks = check_models([s for s in specs if s.name in live and s.backend == "litellm"])
    refused = {}
    for r in rows:
        if r.model in checks:
            r.check = summarize(checks[r.model])
            why = refusal(checks[r.model])
            if why:
                refused[r.model] = why
    if refused:
        raise PreflightRefused(refused, rows)
