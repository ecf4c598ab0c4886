"""A run's identity, hashed in one place: whatever determines an answer is part of it.

* :func:`run_identity`: the run-level keys (data, outcome model, keyframe order, entropy
  threshold, parser, game, cadence) that a resumed directory must share;
* :func:`condition_entries`: each condition's spec (for an LLM: the litellm model, endpoint,
  request parameters, the names and a hash of the registry's headers, the template's id,
  version and hash, the parser) and its hash;
* :func:`default_run_id`: the default run directory's name, from both;
* :func:`reference_key`: the key of the reference-results cache (what the reference
  policies' results depend on).

Every hash is :func:`identity_hash` of a canonical JSON text.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from harness.game import DEFAULT_CONFIG, GameConfig
from harness.openloop.rollout import PAPER_CADENCE, SCORING_VERSION, Cadence


def identity_hash(spec: Any, length: int = 16) -> str:
    """A short hash of ``spec`` (canonical JSON: sorted keys, no spaces)."""
    blob = json.dumps(spec, sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:length]


def file_hash(path: str | Path) -> str:
    """A short hash of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def run_identity(*, data_hash: str, outcome_model_hash: str, keyframe_seed: int,
                 keyframes_file: Path | None, entropy_threshold: float,
                 parser: dict[str, Any], config: GameConfig = DEFAULT_CONFIG,
                 cadence: Cadence = PAPER_CADENCE) -> dict[str, Any]:
    """The run-level keys a resumed directory must share (``manifest.RESUME_KEYS``); the
    cadence only when it is not the paper's (:meth:`Cadence.identity`)."""
    return {"data_hash": data_hash, "outcome_model_hash": outcome_model_hash,
            "keyframe_seed": keyframe_seed,
            "keyframes_file": None if keyframes_file is None else file_hash(keyframes_file),
            "entropy_threshold": entropy_threshold, "parser": parser,
            "game_hash": hashlib.sha256(config.model_dump_json().encode()).hexdigest()[:16],
            **({"cadence": c} if (c := cadence.identity()) is not None else {})}


def model_description(spec) -> dict[str, Any]:
    """A model's answer-determining fields, with no secret (for condition identities):
    :meth:`harness.providers.registry.ModelSpec.identity` (the litellm model, the endpoint,
    the request parameters and, when it sends headers, their names and value hashes)."""
    return spec.identity()


def condition_entries(conditions, references: list[str], *, templates, specs,
                      parser: dict[str, Any], policy_identity: Mapping[str, str] | None = None
                      ) -> dict[str, dict[str, Any]]:
    """``agent -> {kind, model, strategy, mode, spec, identity}``: what determines each
    condition's answers, and its hash (a reference policy's: its name, the scoring code's
    :data:`~harness.openloop.rollout.SCORING_VERSION` and its weights). ``policy_identity``:
    reference name -> the identity a trained policy reports (its ``identity`` attribute: a hash of its weights)."""
    by_name = {s.name: s for s in specs}
    out: dict[str, dict[str, Any]] = {}
    for r in references:
        spec = {"policy": r, "scoring_version": SCORING_VERSION,
                **({"weights": w} if (w := (policy_identity or {}).get(r)) else {})}
        out[r] = {"kind": "reference", "spec": spec, "identity": identity_hash(spec)}
    for c in conditions:
        info = templates.info(c.strategy)
        spec = {"model": c.model, **model_description(by_name[c.model]),
                "template_id": c.strategy, "template_version": info.version,
                "template_hash": templates.template_hash(c.strategy), **parser}
        out[c.agent] = {"kind": "llm", "model": c.model, "strategy": c.strategy,
                        "mode": c.mode, "spec": spec, "identity": identity_hash(spec)}
    return out


def default_run_id(identity: Mapping[str, Any], conditions: Mapping[str, Mapping[str, Any]],
                   shard: tuple[int, int] | None = None) -> str:
    """The default run directory's id: the run-level identity and every condition's identity
    (models, strategies, templates, parameters, references), so the same command resumes and
    another configuration never shares the directory; a shard's id ends in ``-shardKofN``."""
    key = json.dumps({"run": dict(identity),
                      "conditions": sorted((a, c["identity"]) for a, c in conditions.items())},
                     sort_keys=True, default=str)  # (the ids of earlier versions: kept)
    rid = "run-" + hashlib.sha256(key.encode()).hexdigest()[:12]
    return rid if shard is None else f"{rid}-shard{shard[0]}of{shard[1]}"


def reference_key(identity: Mapping[str, Any]) -> str:
    """The reference-results cache key of a run: its data, outcome model, game and, off the
    paper's protocol, the cadence. Within it each policy's results are stored under the
    policy's own identity (:func:`condition_entries`: its name, the code and, for a trained
    policy, its weights), so the key is exactly what a reference policy's results depend on
    (the keyframe order does not matter: results are cached per keyframe)."""
    return identity_hash([identity.get("data_hash"), identity.get("outcome_model_hash"),
                          identity.get("game_hash"),
                          *([identity["cadence"]] if identity.get("cadence") else [])])
