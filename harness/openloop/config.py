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
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

#: Methods 4.2: the paper evaluated 6,924 keyframes.
DEFAULT_KEYFRAMES = 6924
RecordMode = Literal["none", "once", "new_episodes", "all"]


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

    @field_validator("record_mode", mode="before")
    @classmethod
    def _mode(cls, v: Any) -> Any:
        return "new_episodes" if v == "new" else v

    def effective_record_mode(self) -> str:
        """``none`` when offline, else the record mode."""
        return "none" if self.offline else self.record_mode

    def n_keyframes(self) -> int | None:
        """The number of keyframes asked for (``None``: all of the keyframes file)."""
        if self.keyframes is None and self.keyframes_file is None:
            return DEFAULT_KEYFRAMES
        return self.keyframes


def _explain(exc: ValidationError, where: str) -> str:
    parts = []
    for e in exc.errors():
        loc = ".".join(str(p) for p in e["loc"]) or "config"
        opt = "--" + loc.replace("_", "-")
        msg = e["msg"]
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
    return make_config({**raw, **(overrides or {})}, str(path))
