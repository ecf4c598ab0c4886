"""Everything ``harness run`` needs, resolved from its options with the project's defaults.

* data: ``--data DIR``, else the synthetic human-proxy population (generated once with seed 0
  into the user data directory and reused);
* outcome model: the shipped one unless ``--outcome-model DIR``;
* keyframes: the first N of the one seeded 1:1:1 order (Methods 4.2: 6,924);
* models: registry selectors; strategies: template ids or ``paper`` / ``ablations`` / ``all``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from harness import __version__
from harness.data.dataset import Dataset
from harness.game import DEFAULT_CONFIG, GameConfig
from harness.openloop.config import DEFAULT_KEYFRAMES  # noqa: E402  (Methods 4.2)
from harness.openloop.rollout import PAPER_CADENCE, Cadence, OpenLoopData
from harness.openloop.runner import (
    BudgetExceeded,
    LLMCondition,
    PreflightRow,
    RunStats,
    estimate_cost,
)
from harness.paths import code_fingerprint, data_dir
from harness.policies.reference import DECISION_INTERVAL

DEFAULT_SYNTH_SEED = 0
DEFAULT_RECORD_MODE = "new_episodes"  # replay what is recorded, record what is new


def default_data_path(seed: int = DEFAULT_SYNTH_SEED) -> Path:
    """Directory of the default synthetic population's human-human games (named by the
    generator's version, so a changed generator never reuses stale games)."""
    from harness.population.protocol import GENERATOR_VERSION

    return data_dir() / f"synthetic-{GENERATOR_VERSION}-seed{seed}" / "human-human"


def ensure_default_data(seed: int = DEFAULT_SYNTH_SEED,
                        progress: Callable[[int, int], None] | None = None) -> Path:
    """Generate the default synthetic population once (both data sets) and return the
    human-human directory."""
    path = default_data_path(seed)
    if (path / "frames.csv").exists() and (path / "games.csv").exists():
        return path
    from harness.data.io import write_dataset
    from harness.population.protocol import generate_population

    pop = generate_population(seed=seed, progress=progress)
    root = path.parent
    tmp = root.with_name(root.name + f".tmp{os.getpid()}")
    write_dataset(pop.human_human, tmp / "human-human")
    write_dataset(pop.human_robot, tmp / "human-robot")
    root.parent.mkdir(parents=True, exist_ok=True)
    if root.exists():  # another process finished first
        import shutil

        shutil.rmtree(tmp)
    else:
        os.replace(tmp, root)
    return path


def make_predictor(model, *, batch_invariant: bool = True) -> Callable[[np.ndarray], np.ndarray]:
    """Outcome-model predictor on (B, 20, 4) state windows -> (B, 3), temperature applied.

    Args:
        batch_invariant: pad small forward passes
            (:data:`~harness.norms.outcome_model.INVARIANT_BATCH`) so that a window's
            probabilities do not depend on the batch it is scored in: the open loop's results
            are then the same however keyframes are chunked, sharded or spread over workers.
            ``False`` for single-window callers that never compare batches (RL rewards): a
            padded single window costs about 9x an unpadded one.
    """
    from harness.norms.features import state_features
    from harness.norms.outcome_model import INVARIANT_BATCH

    pad = INVARIANT_BATCH if batch_invariant else 0

    def predict(windows: np.ndarray) -> np.ndarray:
        return model.predict_windows(state_features(windows), min_batch=pad)

    return predict


def prepare_data(dataset: Dataset, model, *, paper_threshold: bool = False,
                 cache: Path | None = None, progress=None, config: GameConfig = DEFAULT_CONFIG,
                 cadence: Cadence = PAPER_CADENCE) -> OpenLoopData:
    """Recorded-frame outputs (cached per data and model hash) and the open-loop bundle.

    Args:
        progress: ``(rows done, rows)`` while the outcome model runs (not at all when cached).
        config: the game's constants (the scenario).
        cadence: the decision interval and horizon of the run (Methods 4.2).
    """
    from harness.norms.advantage import opening_advantage
    from harness.norms.metrics import RecordedOutcomes

    rec = RecordedOutcomes(dataset, model, cache_dir=cache, progress=progress)
    threshold = model.paper_entropy_threshold if paper_threshold else model.entropy_threshold
    return OpenLoopData.prepare(dataset, rec.probs, v_mean=model.v_mean,
                                entropy_threshold=threshold,
                                opening_advantage=opening_advantage, config=config,
                                cadence=cadence)


def select_keyframes(dataset: Dataset, count: int | None, seed: int,
                     path: Path | None = None) -> list[dict[str, Any]]:
    """The first ``count`` keyframes of the seeded 1:1:1 order (or of a keyframe file), as
    dicts."""
    from harness.data.keyframes import read_keyframes, sample_keyframes

    if path is not None:
        kfs = read_keyframes(path, dataset)
        if count is not None:
            kfs = kfs[:count]
    else:
        kfs = sample_keyframes(dataset, count, seed)
    return [{"game_id": k.game_id, "frame": int(k.frame), "role": k.role, "kind": k.kind,
             "keyframe_id": k.id} for k in kfs]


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


def preflight(specs, strategies: list[str], templates, *, cassette_dir: Path, offline: bool,
              n_keyframes: int, sample_context=None, cassettes=None) -> list[PreflightRow]:
    """The preflight table: credentials, cassette coverage, mode, planned calls and cost.

    ``cassettes`` (a :class:`~harness.providers.limits.LocalCassettes`) counts the coverage
    from the cassettes the run then plays with (each file is read once).

    A model runs ``live`` when its key is present (or it needs none and its endpoint answers)
    and the run is not offline, ``replay`` when only its cassette can answer, and is skipped
    otherwise.
    """
    from harness.providers.cassette import cassette_coverage
    from harness.providers.check import endpoint_up

    hashes = {s: templates.template_hash(s) for s in strategies}
    planned = n_keyframes * 4 * len(strategies)
    prompt_tokens = 0
    if sample_context is not None:
        for s in strategies:
            text = "".join(m["content"] for m in templates.render(s, sample_context).messages)
            prompt_tokens = max(prompt_tokens, len(text) // 4)
    rows = []
    for spec in specs:
        cov = (cassettes.cassette(spec.name).coverage() if cassettes is not None
               else cassette_coverage(cassette_dir, spec.name))
        coverage = sum(cov.get(h, 0) for h in hashes.values())
        names = spec.env_names()
        if spec.deployments:
            cred_ok, cred = _deployments_ready(spec, endpoint_up)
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
        if spec.prices is not None:
            price_in, price_out = spec.prices.input, spec.prices.output
        calls = 0 if mode == "skip" else planned
        live_calls = max(calls - coverage, 0) if mode == "live" else 0
        cost = estimate_cost(live_calls, prompt_tokens, 8, price_in, price_out)
        if cost is None and mode != "live":
            cost = 0.0
        rows.append(PreflightRow(spec.name, cred, coverage, mode, calls, cost, reason))
    return rows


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


def model_description(spec) -> dict[str, Any]:
    """A model's answer-determining fields, with no secret (for condition identities):
    :meth:`harness.providers.ModelSpec.identity` (the litellm model, the endpoint, the request
    parameters and, when it sends headers, their names and value hashes)."""
    return spec.identity()


def condition_entries(conditions: list[LLMCondition], references: list[str], *, templates,
                      specs, parser: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """``agent -> {kind, model, strategy, mode, spec, identity}``: what determines each
    condition's answers, hashed (:func:`harness.openloop.rundir.identity_hash`)."""
    from harness.openloop.rundir import identity_hash

    by_name = {s.name: s for s in specs}
    out: dict[str, dict[str, Any]] = {}
    for r in references:
        spec = {"policy": r, "code_version": code_fingerprint()}
        out[r] = {"kind": "reference", "spec": spec, "identity": identity_hash(spec)}
    for c in conditions:
        info = templates.info(c.strategy)
        spec = {"model": c.model, **model_description(by_name[c.model]),
                "template_id": c.strategy, "template_version": info.version,
                "template_hash": templates.template_hash(c.strategy), **parser}
        out[c.agent] = {"kind": "llm", "model": c.model, "strategy": c.strategy,
                        "mode": c.mode, "spec": spec, "identity": identity_hash(spec)}
    return out


def run_identity(*, dataset: Dataset, model, keyframe_seed: int,
                 keyframes_file: Path | None, entropy_threshold: float,
                 parser: dict[str, Any], config: GameConfig = DEFAULT_CONFIG,
                 cadence: Cadence = PAPER_CADENCE) -> dict[str, Any]:
    """The run-level keys a resumed directory must share (:data:`rundir.RESUME_KEYS`); the
    cadence only when it is not the paper's (:meth:`Cadence.identity`)."""
    import hashlib

    kf_hash = None
    if keyframes_file is not None:
        kf_hash = hashlib.sha256(Path(keyframes_file).read_bytes()).hexdigest()[:16]
    game = hashlib.sha256(config.model_dump_json().encode()).hexdigest()[:16]
    return {"data_hash": dataset.content_hash(), "outcome_model_hash": model.hash,
            "keyframe_seed": keyframe_seed, "keyframes_file": kf_hash,
            "entropy_threshold": entropy_threshold, "parser": parser, "game_hash": game,
            **({"cadence": c} if (c := cadence.identity()) is not None else {})}


def manifest(*, command: str, dataset: Dataset, model, keyframes: list[dict[str, Any]],
             identity: dict[str, Any], conditions: dict[str, dict[str, Any]],
             skipped: dict[str, str], record_mode: str, offline: bool,
             data_path: Path | None = None, models: dict[str, Any] | None = None
             ) -> dict[str, Any]:
    """The run manifest (what the run is, for reproduction and for resuming)."""
    return {
        **identity,
        "command": command,
        "code_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "data": {"name": dataset.name, "synthetic": bool(dataset.synthetic),
                 "hash": dataset.content_hash(), "games": len(dataset),
                 "path": str(data_path) if data_path else None},
        "outcome_model": dict(getattr(model, "metadata", {}) or {}),
        "keyframes": {"count": len(keyframes), "seed": identity["keyframe_seed"]},
        "conditions": conditions,
        "models": {n: s.describe() for n, s in (models or {}).items()},
        "skipped": skipped,
        "record_mode": record_mode,
        "offline": offline,
    }


__all__ = [
    "DEFAULT_KEYFRAMES", "DEFAULT_RECORD_MODE", "LLMSetup", "condition_entries",
    "default_data_path", "ensure_default_data", "make_predictor", "manifest",
    "model_description", "preflight", "prepare_data", "run_identity", "select_keyframes",
]


def context_at(open_loop_data: OpenLoopData, game_id: str, frame: int, role: str):
    """The PromptContext an agent taking over ``role`` of ``game_id`` at ``frame`` would see."""
    from harness.openloop.rollout import keyframe_context
    from harness.openloop.runner import keyframe_batch

    g = open_loop_data.dataset.index_of(game_id)
    last = int(open_loop_data.terminal[g])
    if not 0 <= frame < last:
        raise ValueError(f"frame {frame} outside game {game_id!r}: frames 0..{last - 1} can be "
                         f"taken over (its terminal frame is {last})")
    keyframes = keyframe_batch([{"game_id": game_id, "frame": frame, "role": role, "kind": "con"}],
                        open_loop_data.dataset.index_of)
    return keyframe_context(open_loop_data, keyframes)
