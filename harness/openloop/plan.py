"""What a run *is*, decided before anything is played: ``plan(config) -> RunPlan``.

Planning reads the inputs (registry, templates, game, data, outcome model, keyframes,
cassettes) and decides everything that determines the run's answers: the reference policies,
the conditions and their modes (the preflight), the cadence, the identity, the manifest, the
run directory and the estimates (calls from the cadence, tokens, cost). It prints nothing (a
:class:`~harness.openloop.display.Display` is told of long steps) and plays nothing; every
executor receives the :class:`RunPlan` (:func:`harness.openloop.execute.execute_plan`); :meth:`RunPlan.estimate` says what it
will take (``harness run --dry-run``).

Invalid input raises :class:`~harness.openloop.config.ConfigError` naming the option, file or
name (nothing was run).
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from harness.openloop.config import ConfigError, RunConfig
from harness.openloop.display import Display, SilentDisplay
from harness.openloop.identity import condition_entries, default_run_id, run_identity
from harness.openloop.manifest import RunManifest
from harness.openloop.preflight import PreflightRow
from harness.openloop.rollout import Cadence, OpenLoopData
from harness.openloop.work import LLMCondition, LLMSpec, PlayerSpec
from harness.version import __version__


@dataclass
class RunPlan:
    """A planned open-loop run (Methods 4.2): everything an executor needs.

    Attributes:
        config: the run's configuration.
        references: the reference policies' names (``human`` first: every comparison's
            baseline).
        conditions: the LLM conditions that play (models not skipped x strategies).
        preflight: one row per selected model.
        skipped: model -> why it does not play.
        identity: the run-level identity; ``entries``: each agent's identity entry.
        manifest: the run's manifest; ``run_dir``: where it is written.
        warnings: what the run should tell the user before playing.
    """

    config: RunConfig
    game: Any  # GameConfig
    cadence: Cadence
    dataset: Any  # Dataset
    data_path: Path
    outcome_model: Any
    data: OpenLoopData
    keyframes: list[dict[str, Any]]
    references: list[str]
    registry: Any  # ModelRegistry (the run's overrides applied)
    templates: Any  # TemplateRegistry
    strategies: list[str]
    specs: list[Any]  # the selected ModelSpecs
    preflight: list[PreflightRow]
    conditions: list[LLMCondition]
    skipped: dict[str, str]
    identity: dict[str, Any]
    entries: dict[str, dict[str, Any]]
    manifest: RunManifest
    run_dir: Path
    cassette_dir: Path
    cassettes: Any  # LocalCassettes: each cassette read once, by the preflight and the play
    warnings: list[str] = field(default_factory=list)
    _estimates: list[Any] | None = field(default=None, repr=False)

    @property
    def agents(self) -> list[str]:
        """Every agent of the run: the references, then the conditions."""
        return [*self.references, *(c.agent for c in self.conditions)]

    @property
    def live(self) -> bool:
        """Whether any condition calls a provider live."""
        return any(c.mode == "live" for c in self.conditions)

    def concurrency(self) -> int:
        """The largest concurrency of the playing models (32 without any)."""
        playing = {c.model for c in self.conditions}
        return max((s.concurrency for s in self.registry.models if s.name in playing),
                   default=32)

    def chunk_size(self) -> int:
        """Keyframes per unit of an LLM condition."""
        from harness.openloop.executors import llm_chunk_size

        return llm_chunk_size(self.concurrency()) if self.live else 128

    def chunks_in_flight(self) -> int:
        """LLM units in flight per condition."""
        from harness.openloop.executors import chunks_for_concurrency

        return chunks_for_concurrency(self.concurrency(), self.chunk_size())

    def player_spec(self) -> PlayerSpec:
        """What every player of this run plays with."""
        llm = None
        if self.conditions:
            cfg = self.config
            llm = LLMSpec(self.registry, self.templates, self.cassette_dir,
                          cfg.effective_record_mode(), cfg.offline, cfg.use_cache, cfg.max_cost,
                          cfg.strict_protocol, cfg.templates, config=cfg.llm)
        return PlayerSpec(self.data, self.outcome_model, list(self.references), llm)

    def close(self) -> None:
        """Release the cassettes the plan read (a plan that is not executed)."""
        self.cassettes.close()

    def estimate(self) -> list[Any]:
        """What each condition will take (:func:`harness.openloop.estimate.estimates`:
        calls, done, replayed, tokens, USD, time); computed once, on first use."""
        if self._estimates is None:
            from harness.openloop.estimate import estimates

            self._estimates = estimates(self)
        return self._estimates

    def keyframes_of(self, agent: str) -> list[dict[str, Any]]:
        """The keyframes this run plays for ``agent`` (its shard's, or all), in order."""
        from harness.openloop.shards import shard_keyframes

        return shard_keyframes(agent, self.keyframes, self.config.shard_spec())

    def planned_calls(self) -> int:
        """Decisions planned over every condition: its keyframes (of this shard) x the
        cadence's decisions per keyframe."""
        return sum(len(self.keyframes_of(c.agent)) for c in self.conditions) \
            * self.cadence.n_decisions


def reference_names(spec: str) -> list[str]:
    """The reference policies of ``--references``: ``all`` (the built-in references),
    ``none``, or names and globs of registered policies (``human,hold,student:hum``).

    Raises:
        ConfigError: a name no registered kind resolves (the closest names suggested).
    """
    from harness.policies import REFERENCE_NAMES, UnknownPolicy, validate_name

    if spec.strip().lower() == "all":
        return list(REFERENCE_NAMES)
    if spec.strip().lower() == "none":
        return []
    out: list[str] = []
    for part in (p.strip() for p in spec.split(",") if p.strip()):
        if any(ch in part for ch in "*?["):
            hits = [r for r in REFERENCE_NAMES if fnmatch.fnmatchcase(r, part.lower())]
            if not hits:
                raise ConfigError(f"--references: {part!r} matches no reference agent (known: "
                                  f"{', '.join(REFERENCE_NAMES)})")
        else:
            try:
                hits = [validate_name(part)]
            except UnknownPolicy as exc:
                raise ConfigError(f"--references: {exc}") from None
            if hits[0].startswith("llm:"):
                raise ConfigError(f"--references: {part!r} is an LLM: give it with --models "
                                  "and --strategies")
        out += [h for h in hits if h not in out]
    return out


def plan(cfg: RunConfig, display: Display | None = None, *, command: str | None = None,
         check: bool = True) -> RunPlan:
    """Plan the run of ``cfg``.

    Args:
        display: told of long steps (generating the default population once, the outcome
            model on the recorded frames once per data set and model).
        command: the command line recorded in the manifest.
        check: check each live model's endpoint and key
            (:func:`~harness.openloop.preflight.check_endpoints`) unless
            ``cfg.check_endpoints`` is off (``--no-check``); ``False``: a plan that calls no
            provider (``--dry-run``, :func:`harness.plan`).

    Raises:
        PreflightRefused: a live model's endpoint is unreachable or rejects its key (a
            :class:`ConfigError`; nothing was played or written).
        ConfigError: invalid input: an unknown model, strategy, reference, template; a data
            set, keyframes file, game scenario or outcome model that cannot be read.
    """
    display = display or SilentDisplay()
    sel = _selection(cfg)
    game, dataset, data_path, model, data, kfs = _inputs(cfg, display)
    from harness.providers.cassette import default_cassette_dir
    from harness.providers.limits import LocalCassettes

    cassette_dir = Path(cfg.cassettes) if cfg.cassettes else default_cassette_dir()
    store = LocalCassettes(cassette_dir)
    try:
        rows, conditions, skipped = _preflight(cfg, sel, data, kfs, cassette_dir, store)
        if check and cfg.check_endpoints and not cfg.offline:
            from harness.openloop.preflight import check_endpoints

            check_endpoints(rows, sel["specs"])
        parser = _parser(cfg)
        ident = run_identity(data_hash=dataset.content_hash(), outcome_model_hash=model.hash,
                             keyframe_seed=cfg.seed, keyframes_file=cfg.keyframes_file,
                             entropy_threshold=data.entropy_threshold, parser=parser,
                             config=game, cadence=data.cadence)
        used = [s for s in sel["specs"] if any(c.model == s.name for c in conditions)]
        entries = _entries(conditions, sel, used, parser, data)
        manifest = _manifest(cfg, command, dataset, model, kfs, ident, entries, skipped,
                             data_path, used)
        shard = cfg.shard_spec()
        run_dir = Path(cfg.run_dir or _runs_dir() / default_run_id(ident, entries, shard))
    except BaseException:
        store.close()
        raise
    registry = sel["registry"]
    try:  # the run's concurrency, rate limits, backend: the one place they are applied
        registry = cfg.llm.apply(registry)
    except (ValueError, KeyError) as exc:
        store.close()
        raise ConfigError(str(exc).strip("'\"")) from None
    p = RunPlan(cfg, game, data.cadence, dataset, data_path, model, data, kfs,
                sel["references"], registry, sel["templates"], sel["strategies"], sel["specs"],
                rows, conditions, skipped, ident, entries, manifest, run_dir, cassette_dir,
                store)
    p.warnings = _warnings(p)
    return p


def _runs_dir() -> Path:
    from harness.paths import runs_dir

    return runs_dir()


def _parser(cfg: RunConfig) -> dict[str, Any]:
    from harness.prompts import PARSER_VERSION

    return {"parser_version": PARSER_VERSION, "strict_protocol": cfg.strict_protocol}


def _selection(cfg: RunConfig) -> dict[str, Any]:
    """References, models, templates and strategies (a typo is refused before heavy work)."""
    from harness.prompts import load_registry as load_templates
    from harness.prompts import resolve_strategies
    from harness.providers.registry import load_registry, select_models

    refs = reference_names(cfg.references)
    if "human" not in refs:  # the baseline of every comparison (Fig. 2) is always played
        refs.insert(0, "human")
    try:
        reg = load_registry(cfg.registry)
        specs = [] if cfg.models.strip().lower() == "none" else select_models(
            reg, cfg.models, base_url=cfg.model_base_url, params=cfg.model_params)
        treg = load_templates(cfg.templates)
        strats = resolve_strategies(cfg.strategies, treg)  # refused even with no models
    except (ValueError, KeyError, FileNotFoundError, OSError) as exc:
        raise ConfigError(str(exc).strip("'\"")) from None
    return {"references": refs, "registry": reg, "specs": specs, "templates": treg,
            "strategies": strats if specs else []}


def _inputs(cfg: RunConfig, display: Display):
    """The game, the data set (the default population generated once), the outcome model,
    the open-loop data and the keyframes."""
    from harness.data.io import load_dataset
    from harness.game import load_game_config
    from harness.norms.outcome_model import load_outcome_model
    from harness.openloop import session

    try:
        game = load_game_config(cfg.game_path())
    except (ValueError, FileNotFoundError, OSError) as exc:
        raise ConfigError(f"--game: {exc}") from None
    data_path = cfg.data
    try:
        if data_path is None:
            data_path = session.default_data_path()
            if not (data_path / "frames.csv").exists():
                display.note("generating the default synthetic population (seed 0) into "
                             f"{data_path.parent} ...")
                with display.task("playing 6,912 games", unit="games") as update:
                    session.ensure_default_data(progress=update)
        dataset = load_dataset(data_path, config=game)  # checked against the scenario's ranges
    except (ValueError, FileNotFoundError, OSError) as exc:
        raise ConfigError(str(exc)) from None
    try:
        model = load_outcome_model(cfg.outcome_model)
    except (ValueError, FileNotFoundError, OSError) as exc:
        raise ConfigError(f"--outcome-model: {exc}") from None
    if cfg.backend == "local":  # the recorded frames' outputs too are spread over processes
        model.workers = cfg.effective_workers()
    data = _open_loop_data(cfg, display, dataset, model, game)
    try:
        kfs = session.select_keyframes(dataset, cfg.n_keyframes(), cfg.seed, cfg.keyframes_file)
    except (ValueError, FileNotFoundError, OSError) as exc:
        raise ConfigError(str(exc)) from None
    return game, dataset, Path(data_path), model, data, kfs


def _open_loop_data(cfg: RunConfig, display: Display, dataset, model, game) -> OpenLoopData:
    from harness.norms.metrics import RecordedOutcomes
    from harness.openloop import session
    from harness.openloop.runtime import set_torch_threads
    from harness.paths import cache_dir

    ocache = cache_dir() / "outcomes"

    def prepare(update=None) -> OpenLoopData:
        return session.prepare_data(dataset, model, paper_threshold=cfg.paper_threshold,
                                    cache=ocache, progress=update, config=game,
                                    cadence=cfg.cadence())

    if RecordedOutcomes.cached(dataset, model, ocache) or \
            RecordedOutcomes.shipped(dataset, model):  # read (and checked): no bar
        return prepare()
    set_torch_threads(1)
    display.note(f"outcome model on the {int(dataset.offsets[-1]):,} recorded frames "
                 f"(once per data set and model; cached in {ocache})")
    with display.task("recorded frames", unit="windows") as update:
        return prepare(update)


def _preflight(cfg: RunConfig, sel: dict[str, Any], data: OpenLoopData, kfs, cassette_dir,
               store) -> tuple[list[PreflightRow], list[LLMCondition], dict[str, str]]:
    from harness.openloop.preflight import preflight
    from harness.openloop.rollout import keyframe_batch, keyframe_context

    if not sel["specs"]:
        return [], [], {}
    sample = keyframe_context(data, keyframe_batch(kfs[:1], data.dataset.index_of)) \
        if kfs else None
    try:
        rows = preflight(sel["specs"], sel["strategies"], sel["templates"],
                         cassette_dir=cassette_dir, offline=cfg.offline, n_keyframes=len(kfs),
                         cadence=data.cadence, sample_context=sample, cassettes=store)
    except Exception as exc:  # a broken template: name it, never a traceback
        raise ConfigError(f"preflight: {type(exc).__name__}: {exc}") from None
    skipped = {r.model: r.reason for r in rows if r.mode == "skip"}
    if skipped and cfg.strict:
        raise ConfigError(f"--strict and {len(skipped)} model(s) skipped: "
                          + ", ".join(f"{m} ({why})" for m, why in skipped.items()))
    conditions = [LLMCondition(r.model, s, r.mode) for r in rows if r.mode != "skip"
                  for s in sel["strategies"]]
    return rows, conditions, skipped


def _entries(conditions, sel, used, parser, data: OpenLoopData) -> dict[str, dict[str, Any]]:
    from harness.openloop.work import policy_context
    from harness.policies import resolve
    from harness.prompts import TemplateError

    ctx = policy_context(data)
    weights = {}
    for r in sel["references"]:
        try:
            policy = resolve(r, ctx)
        except (ValueError, FileNotFoundError, OSError) as exc:  # a known name that cannot play
            raise ConfigError(f"--references: {r}: {exc}") from None
        if (w := getattr(policy, "identity", None)) is not None:
            weights[r] = w
    try:
        return condition_entries(conditions, sel["references"], templates=sel["templates"],
                                 specs=used, parser=parser, policy_identity=weights)
    except TemplateError as exc:
        raise ConfigError(str(exc)) from None


def _manifest(cfg, command, dataset, model, kfs, ident, entries, skipped, data_path,
              used) -> RunManifest:
    import time

    from harness.openloop.manifest import parse_manifest

    return parse_manifest({
        **ident,
        "command": command,
        "code_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "data": {"name": dataset.name, "synthetic": bool(dataset.synthetic),
                 "hash": dataset.content_hash(), "games": len(dataset),
                 "path": str(data_path) if data_path else None},
        "outcome_model": dict(getattr(model, "metadata", {}) or {}),
        "keyframes": {"count": len(kfs), "seed": ident["keyframe_seed"]},
        "conditions": entries,
        "models": {s.name: s.describe() for s in used},
        "skipped": skipped,
        "record_mode": cfg.effective_record_mode(),
        "offline": cfg.offline,
        "shard": cfg.shard,
    })


def _warnings(p: RunPlan) -> list[str]:
    from harness.openloop.preflight import price_check

    try:  # docs/openloop.md "Preflight"
        out = price_check(p.config.max_cost, p.config.allow_unpriced, p.specs, p.preflight)
    except ConfigError:
        p.close()
        raise
    if p.dataset.synthetic:
        out.append(f"data: synthetic human-proxy population ({p.dataset.name}); figures are "
                   "not the paper's human data.")
    return out
