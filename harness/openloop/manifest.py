"""The run manifest: one typed record of what a run is, written and read by this module only.

``RUN_DIR/manifest.json`` holds the run-level identity (data, outcome model, keyframe order,
entropy threshold, parser, game, cadence, shard: :data:`RESUME_KEYS`), every condition with
the identity of what determines its answers, and the provenance (command, code version,
invocations). Resuming (:class:`~harness.openloop.rundir.RunDir`), merging
(:mod:`harness.openloop.merge`), the leaderboard, the viewer and distillation read it through
:func:`read_manifest`; only :func:`write_manifest` writes it. Unknown keys are kept (a newer
harness's manifest reads here and is written back whole).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

FORMAT = "harness-run"
FORMAT_VERSION = 2
MANIFEST = "manifest.json"
#: Run-level manifest keys that must match for a directory to be resumed.
RESUME_KEYS: tuple[str, ...] = ("data_hash", "outcome_model_hash", "keyframe_seed",
                                "keyframes_file", "entropy_threshold", "parser", "game_hash",
                                "shard", "cadence")
#: Keys absent from the paper's configuration: compared when either side has one (a run of
#: the paper's cadence never resumes into another cadence's, nor a shard into another).
_ABSENT_BY_DEFAULT = ("shard", "cadence")
#: Optional keys left out of the file when unset (the paper's protocol keeps its run ids).
_OMIT_NONE = ("shard", "cadence", "merged_from", "run_id")


class ManifestError(ValueError):
    """A manifest that cannot be read (the message names the file)."""


class DataInfo(BaseModel):
    """The data set a run was played on."""

    model_config = ConfigDict(extra="allow")

    name: str = "?"
    synthetic: bool = False
    hash: str = ""
    games: int = 0
    path: str | None = None


class Condition(BaseModel):
    """One agent of the run: a reference policy or an LLM condition, with the identity of
    what determines its answers (``spec``, hashed into ``identity``)."""

    model_config = ConfigDict(extra="allow")

    kind: str = "reference"  # "reference" | "llm"
    identity: str | None = None
    spec: dict[str, Any] = Field(default_factory=dict)
    model: str | None = None
    strategy: str | None = None
    mode: str | None = None


class RunManifest(BaseModel):
    """``manifest.json`` (format version 2)."""

    model_config = ConfigDict(extra="allow")

    format: str = FORMAT
    format_version: int = FORMAT_VERSION
    # the run-level identity (RESUME_KEYS)
    data_hash: str | None = None
    outcome_model_hash: str | None = None
    keyframe_seed: int | None = None
    keyframes_file: str | None = None
    entropy_threshold: float | None = None
    parser: dict[str, Any] | None = None
    game_hash: str | None = None
    cadence: dict[str, int] | None = None
    shard: str | None = None
    # provenance and description
    command: str | None = None
    code_version: str | None = None
    created: str | None = None
    run_id: str | None = None
    data: DataInfo = Field(default_factory=DataInfo)
    outcome_model: dict[str, Any] = Field(default_factory=dict)
    keyframes: dict[str, Any] = Field(default_factory=dict)
    conditions: dict[str, Condition] = Field(default_factory=dict)
    models: dict[str, Any] = Field(default_factory=dict)
    skipped: dict[str, str] = Field(default_factory=dict)
    record_mode: str | None = None
    offline: bool = False
    invocations: list[dict[str, Any]] = Field(default_factory=list)
    merged_from: list[dict[str, Any]] | None = None

    @property
    def synthetic(self) -> bool:
        """Whether the run's data set is synthetic."""
        return bool(self.data.synthetic)

    @property
    def data_content_hash(self) -> str:
        """The hash of the data the run was played on."""
        return self.data_hash or self.data.hash or ""

    def identity(self) -> dict[str, Any]:
        """The run-level keys a resumed directory must share (:data:`RESUME_KEYS`)."""
        return {k: getattr(self, k) for k in RESUME_KEYS}

    def to_dict(self) -> dict[str, Any]:
        """The JSON object written to ``manifest.json``."""
        d = self.model_dump(mode="json")
        for k in _OMIT_NONE:
            if d.get(k) is None:
                d.pop(k, None)
        return d

    def resume_conflict(self, new: RunManifest) -> str | None:
        """Why a run of manifest ``new`` cannot resume a directory holding this one
        (``None``: it can)."""
        for key in RESUME_KEYS:  # a key this manifest's file lacks (an older format) passes
            old_v, new_v = getattr(self, key), getattr(new, key)
            present = key in self.model_fields_set or (key in _ABSENT_BY_DEFAULT
                                                       and new_v is not None)
            if present and old_v != new_v:
                return f"{key} differs (directory has {old_v!r}, this command {new_v!r})"
        for agent, cond in new.conditions.items():
            prev = self.conditions.get(agent)
            if prev is not None and prev.identity != cond.identity:
                diff = "; ".join(_differences(prev.spec, cond.spec))
                return (f"condition {agent!r} is not the one this directory holds "
                        f"({diff or 'identity differs'}); its results would mix two "
                        "configurations")
        return None

    def resumed_by(self, new: RunManifest) -> RunManifest:
        """This directory's manifest updated by a resuming invocation (checked first with
        :meth:`resume_conflict`): the new run's fields, both invocations' conditions, the
        history kept."""
        merged = {**self.conditions, **new.conditions}
        d = {**self.to_dict(), **new.to_dict()}
        d["conditions"] = {a: c.model_dump() for a, c in merged.items()}
        d["invocations"] = list(self.invocations)
        return RunManifest.model_validate(d)

    def with_invocation(self) -> RunManifest:
        """A copy with this invocation appended to the history."""
        inv = [*self.invocations, {"time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                   "command": self.command}]
        return self.model_copy(update={"invocations": inv})


def _differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    keys = sorted(set(old) | set(new))
    return [f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in keys if old.get(k) != new.get(k)]


def parse_manifest(obj: Any, where: str = MANIFEST) -> RunManifest:
    """A manifest from its JSON object; format 1's list of conditions reads as none.

    Raises:
        ManifestError: not a manifest (``where`` and the field named).
    """
    if not isinstance(obj, dict):
        raise ManifestError(f"{where}: expected a JSON object, got {type(obj).__name__}")
    if isinstance(obj.get("conditions"), list):  # format 1: no identities
        obj = {**obj, "conditions": {}}
    try:
        return RunManifest.model_validate(obj)
    except ValidationError as exc:
        e = exc.errors()[0]
        loc = ".".join(str(p) for p in e["loc"])
        raise ManifestError(f"{where}: {loc}: {e['msg']}") from None


def read_manifest(run_dir: str | os.PathLike[str]) -> RunManifest:
    """``RUN_DIR/manifest.json``.

    Raises:
        FileNotFoundError: no manifest (not a run directory).
        ManifestError: a damaged or malformed manifest (file named).
    """
    path = Path(run_dir) / MANIFEST
    if not path.exists():
        raise FileNotFoundError(f"{path}: missing run manifest (is {Path(run_dir)} a run "
                                "directory?)")
    try:
        obj = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ManifestError(f"{path}: invalid JSON ({exc})") from None
    return parse_manifest(obj, str(path))


def write_manifest(run_dir: str | os.PathLike[str], manifest: RunManifest) -> None:
    """Write ``RUN_DIR/manifest.json`` atomically."""
    path = Path(run_dir) / MANIFEST
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(manifest.to_dict(), indent=2, sort_keys=True, default=str))
    os.replace(tmp, path)
