"""The configuration of an open-loop run (``harness run``), one validated object.

Built from the command line or from a YAML/JSON file (``harness run --config FILE``; the
command line's options override the file's), and passed to the library function
:func:`harness.run` so that a notebook runs exactly what the command runs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from harness.runs.llm import RecordMode, record_mode_alias

#: Methods 4.2: the paper evaluated 6,924 keyframes.
DEFAULT_KEYFRAMES = 6924
Backend = Literal["local", "ray"]
#: Most worker processes the default picks (each holds the data and a provider client).
MAX_DEFAULT_WORKERS = 8


def default_workers() -> int:
    """Worker processes by default: the cores this process may use, at most
    :data:`MAX_DEFAULT_WORKERS` (``HARNESS_WORKERS`` overrides)."""
    import os

    env = os.environ.get("HARNESS_WORKERS")
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise ConfigError(f"HARNESS_WORKERS={env!r}: expected a whole number of worker "
                              "processes") from None
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_DEFAULT_WORKERS))


class ConfigError(ValueError):
    """An invalid run configuration: the message names the option or the file and field."""


class RunConfig(BaseModel):
    """Everything ``harness run`` takes (every field has the project's default).

    Attributes:
        models: registry selector: ``all`` (every non-mock model), names or globs,
            comma-separated; ``none`` for the reference agents only.
        strategies: template ids, ``paper`` (base, scot, ra, hsn), ``ablations``, ``all``.
        keyframes: the first N keyframes of the seeded 1:1:1 order (default 6,924; with
            ``keyframes_file``: all of the file).
        keyframes_file: a keyframes CSV to use in its order instead of sampling.
        seed: seed of keyframe extraction and order, and of every statistical test.
        data: data set directory (default: the synthetic population, generated once).
        concurrency: requests in flight per model (default: the registry's).
        record_mode: cassette mode (vcrpy's vocabulary).
        offline: cassettes only: no network call.
        max_cost: stop live calls beyond this many USD (results so far are kept).
        allow_unpriced: with ``max_cost``, play live models whose price is unknown anyway
            (their spend cannot be counted; without it such a run is refused).
        max_failures: share of a condition's decisions that may fail (provider errors) before
            the condition is stopped.
        run_dir: the run directory (default: derived from the configuration, so the same
            command resumes it and another configuration never mixes into it).
        strict: a skipped model is an error.
        strict_protocol: read only bare-number answers, the paper's strict output protocol
            (Fig. S8).
        references: reference agents: ``all``, ``none`` or names.
        templates: an extra template directory.
        cassettes: the cassette directory (default: the repository's).
        registry: the model registry file.
        outcome_model: the outcome model directory (default: the shipped one).
        paper_threshold: render the paper's entropy threshold 5.27 instead of the outcome
            model's recomputed one.
        use_cache: use the response cache.
        include_incomplete: rank conditions with missing keyframes in the paired tests too.
        quiet: no progress display.
        workers: worker processes playing chunks (``None``: from the cores,
            :func:`default_workers`; 1: everything in this process). Results are identical
            for every count (docs/openloop.md, "Workers, shards and Ray").
        shard: ``K/N``: play only the K-th of N deterministic parts of the work (by condition
            and keyframe chunk, :mod:`harness.openloop.shards`) into its own run directory;
            ``harness leaderboard DIR...`` combines the shards.
        backend: ``local`` (this machine's worker processes) or ``ray`` (shards as Ray tasks,
            ``pip install 'harness[ray]'``).
        address: the Ray cluster to join (``ray://host:10001``, ``auto``); ``None``: start a
            local Ray instance. Only with ``backend: ray``.
        game: the game scenario file (``None``: the repository's ``scenarios/game.yaml``, the
            paper's values; the paper's defaults without it).
        decision_interval: frames between the agent's decisions (Methods 4.2: 10 = 0.5 s).
        horizon: frames played and scored after each keyframe (Methods 4.2: 40 = 2 s).
        check_endpoints: before playing, check each live model's endpoint and key (GET
            /models with its credentials, or one 1-token call) and refuse the run if one
            cannot be reached or is not authorised (``--no-check`` turns it off; it is not
            part of the run's identity).
        model_base_url: the endpoint of the ad-hoc models of ``models`` (litellm ids
            ``provider/model`` not in the registry; default: the provider's base-URL
            variable, e.g. ``OPENAI_BASE_URL``; docs/providers.md "Ad-hoc models").
        model_params: request parameters of the ad-hoc models (``-M key=value``).
        rpm, tpm: requests / tokens per minute per model (default: the registry's).
        llm_backend: the backend every model is sent through (default: each registry
            entry's ``backend``, ``litellm``).

    ``models``, ``strategies`` and ``references`` also take YAML lists in a ``--config`` file
    (``strategies: [hsn, base]``), read as the comma-separated string.

    The fields that say how the models are reached (registry, templates, cassettes,
    record_mode, offline, use_cache, concurrency, rpm, tpm, max_cost, allow_unpriced,
    strict_protocol, check_endpoints, llm_backend) are the run's
    :class:`~harness.runs.llm.LLMConfig` (:attr:`llm`), the one every experiment embeds; a
    configuration may give them as ``llm: {...}`` (an ``LLMConfig`` or a mapping of its
    fields) or flat, as here.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    models: str = "all"
    strategies: str = "hsn"
    keyframes: int | None = Field(None, ge=1)
    keyframes_file: Path | None = None
    seed: int = 0
    data: Path | None = None
    concurrency: int | None = Field(None, ge=1, le=10_000)
    record_mode: RecordMode = "new_episodes"
    offline: bool = False
    max_cost: float | None = Field(None, ge=0.0, allow_inf_nan=False)
    allow_unpriced: bool = False
    max_failures: float = Field(0.02, ge=0.0, le=1.0)
    run_dir: Path | None = None
    strict: bool = False
    strict_protocol: bool = False
    references: str = "all"
    templates: Path | None = None
    cassettes: Path | None = None
    registry: Path | None = None
    outcome_model: Path | None = None
    paper_threshold: bool = False
    use_cache: bool = True
    include_incomplete: bool = False
    quiet: bool = False
    workers: int | None = Field(None, ge=1, le=256)
    shard: str | None = None
    backend: Backend = "local"
    address: str | None = Field(None, min_length=1, max_length=500)
    game: Path | None = None
    decision_interval: int = Field(10, ge=1, le=1200)
    horizon: int = Field(40, ge=1, le=1200)
    check_endpoints: bool = True
    model_base_url: str | None = Field(None, min_length=1, max_length=2000)
    model_params: dict[str, Any] = Field(default_factory=dict)
    rpm: int | None = Field(None, ge=1, le=10_000_000)
    tpm: int | None = Field(None, ge=1, le=10_000_000_000)
    llm_backend: str | None = Field(None, min_length=1, max_length=100)

    @field_validator("models", "strategies", "references", mode="before")
    @classmethod
    def _lists(cls, v: Any) -> Any:
        """A YAML list (``[hsn, base]``) is the comma-separated selector."""
        if isinstance(v, list | tuple) and all(isinstance(x, str) for x in v):
            return ",".join(x.strip() for x in v)
        return v

    @model_validator(mode="before")
    @classmethod
    def _embedded_llm(cls, values: Any) -> Any:
        """``llm=LLMConfig(...)`` (or a mapping): its fields onto the flat ones (a flat field
        given as well must agree)."""
        if not isinstance(values, dict) or "llm" not in values:
            return values
        from harness.runs.llm import LLMConfig

        llm = values["llm"]
        if isinstance(llm, dict):
            llm = LLMConfig(**llm)
        if not isinstance(llm, LLMConfig):
            raise ValueError("llm: expected an LLMConfig or a mapping of its fields")
        out = {k: v for k, v in values.items() if k != "llm"}
        for k in llm.model_fields_set:
            flat = _LLM_FLAT.get(k, k)
            v = getattr(llm, k)
            if flat in out and out[flat] != v:
                raise ValueError(f"llm.{k} and {flat} disagree ({v!r}, {out[flat]!r})")
            out[flat] = v
        return out

    @property
    def llm(self):
        """The run's :class:`~harness.runs.llm.LLMConfig` (a view of the flat fields)."""
        from harness.runs.llm import LLMConfig

        return LLMConfig(**{k: getattr(self, _LLM_FLAT.get(k, k)) for k in LLMConfig.model_fields})

    @field_validator("shard")
    @classmethod
    def _shard(cls, v: str | None) -> str | None:
        if v is None:
            return v
        from harness.openloop.shards import parse_shard

        k, n = parse_shard(v)
        return f"{k}/{n}"

    @model_validator(mode="after")
    def _cadence(self) -> RunConfig:
        if self.decision_interval > self.horizon:
            raise ValueError(f"--decision-interval {self.decision_interval} frames is longer than "
                             f"--horizon {self.horizon} frames")
        return self

    @model_validator(mode="after")
    def _backend(self) -> RunConfig:
        if self.address is not None and self.backend != "ray":
            raise ValueError("--address names a Ray cluster: it needs --backend ray")
        if self.backend == "ray" and self.shard is not None:
            raise ValueError("--shard plays one part of the run here; --backend ray plays all "
                             "parts as Ray tasks: give one or the other")
        return self

    def shard_spec(self) -> tuple[int, int] | None:
        """``(K, N)`` of ``--shard K/N`` (1 <= K <= N), or ``None``."""
        if self.shard is None:
            return None
        k, n = self.shard.split("/")
        return int(k), int(n)

    def effective_workers(self) -> int:
        """``workers``, or the default from the cores."""
        return self.workers if self.workers is not None else default_workers()

    @field_validator("record_mode", mode="before")
    @classmethod
    def _mode(cls, v: Any) -> Any:
        return record_mode_alias(v)

    def effective_record_mode(self) -> str:
        """The cassette mode of the run's :attr:`llm` (``none`` when offline)."""
        return self.llm.effective_record_mode()

    def game_path(self) -> Path | None:
        """The game scenario to load: ``game``, else the repository's scenarios/game.yaml
        (``None`` where there is none: the paper's defaults)."""
        if self.game is not None:
            return self.game
        from harness.paths import repo_root

        default = repo_root() / "scenarios" / "game.yaml"
        return default if default.is_file() else None

    def cadence(self):
        """The :class:`~harness.openloop.rollout.Cadence` of the run."""
        from harness.openloop.rollout import Cadence

        return Cadence(self.decision_interval, self.horizon)

    def n_keyframes(self) -> int | None:
        """The number of keyframes asked for (``None``: all of the keyframes file)."""
        if self.keyframes is None and self.keyframes_file is None:
            return DEFAULT_KEYFRAMES
        return self.keyframes


#: LLMConfig field -> RunConfig's flat name (where they differ: ``backend`` is the executor's).
_LLM_FLAT: dict[str, str] = {"backend": "llm_backend"}


def _explain(exc: ValidationError, where: str) -> str:
    parts = []
    for e in exc.errors():
        msg = e["msg"].removeprefix("Value error, ")
        if not e["loc"]:  # a rule between options: its message names them
            parts.append(msg)
            continue
        loc = ".".join(str(p) for p in e["loc"])
        opt = "--" + loc.replace("_", "-")
        if e["type"] == "extra_forbidden":
            import difflib

            close = difflib.get_close_matches(loc, list(RunConfig.model_fields), n=1)
            msg = "unknown option" + (f"; did you mean {close[0]}?" if close else "")
        parts.append(f"{opt} ({loc}): {msg}")
    return f"{where}: " + "; ".join(parts)


def make_config(values: dict[str, Any], where: str = "harness run") -> RunConfig:
    """Validate ``values`` into a :class:`RunConfig`.

    Raises:
        ConfigError: naming the option and what is wrong.
    """
    try:
        return RunConfig(**values)
    except ValidationError as exc:
        raise ConfigError(_explain(exc, where)) from None


def load_config_file(path: Path, overrides: dict[str, Any] | None = None) -> RunConfig:
    """A :class:`RunConfig` from a YAML or JSON file (``run:`` section or top level), with
    ``overrides`` (the command line's explicit options) applied on top.

    Raises:
        ConfigError: the file cannot be read or a field is invalid (file and field named).
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the run configuration: {exc}") from None
    try:
        raw = json.loads(text) if str(path).endswith(".json") else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: not valid YAML/JSON: {exc}") from None
    raw = raw or {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of options, got {type(raw).__name__}")
    raw = raw.get("run", raw)
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of options under 'run'")
    base = Path(path).resolve().parent  # a path in the file is relative to the file
    for name in PATH_FIELDS:
        v = raw.get(name)
        if isinstance(v, str) and v and not Path(v).expanduser().is_absolute():
            raw = {**raw, name: str(base / v)}
    return make_config({**raw, **(overrides or {})}, str(path))


#: The options that name files or directories (relative ones in a ``--config`` file resolve
#: against the file's directory; on the command line, against the working directory).
PATH_FIELDS: tuple[str, ...] = ("keyframes_file", "data", "run_dir", "templates", "cassettes",
                                "registry", "outcome_model", "game")
