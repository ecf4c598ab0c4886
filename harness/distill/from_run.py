"""Distillation decisions from an open-loop run (Methods 4.4: "LLM decision rollouts generated
during the open-loop evaluation").

Every decision of one agent in the run's decision log is one example: the 20 frames before and
at the decision point as the agent saw them (recorded frames, then the frames its own earlier
decisions produced), its current speed and the target speed it chose (clipped to the role's
speed range, as the episode loop tracks it). The run keeps decisions, not trajectories; the
simulation is deterministic, so replaying the logged targets from the same keyframes
(:func:`harness.openloop.replay.keyframe_trajectories`) rebuilds those frames exactly, and every
logged current speed is checked against the replay. Answers without a target (unparseable)
are left out and counted; they still held the speed in the replay, as in the run.

The frames do not depend on the outcome model (the agent's snapshot fields derived from it are
not student inputs), so the open-loop bundle is built without one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from harness.data.dataset import Dataset
from harness.distill.dataset import DistillDataError, DistillDataset
from harness.game import DEFAULT_CONFIG, GameConfig
from harness.openloop.manifest import ManifestError, RunManifest, read_manifest
from harness.openloop.replay import LoggedDecisions, keyframe_trajectories
from harness.openloop.rollout import Cadence, OpenLoopData, keyframe_batch
from harness.policies.student_net import WINDOW, role_speed_range
from harness.types import DecisionRecord, KeyframeResult

#: How far a replayed speed may differ from the logged one (m/s).
SPEED_TOLERANCE = 1e-9


@dataclass(frozen=True)
class RunExtraction:
    """Counts of one :func:`dataset_from_run`.

    Attributes:
        decisions: the agent's logged decisions.
        used: decisions kept (with a target speed).
        unparseable: decisions left out (no target speed: the answer could not be parsed).
        keyframes: keyframes of the agent in the run.
    """

    decisions: int
    used: int
    unparseable: int
    keyframes: int


def run_data_hash(run_dir: str | Path) -> tuple[str, RunManifest]:
    """The content hash of the data a run was played on, and its manifest."""
    try:
        manifest = read_manifest(run_dir)
    except FileNotFoundError:
        raise DistillDataError(f"{Path(run_dir) / 'manifest.json'}: missing run manifest"
                               ) from None
    except ManifestError as exc:
        raise DistillDataError(str(exc)) from None
    return manifest.data_content_hash, manifest


def _bundle(dataset: Dataset, config: GameConfig, cadence: Cadence) -> OpenLoopData:
    zeros = np.zeros((int(dataset.offsets[-1]), 3))
    return OpenLoopData.prepare(dataset, zeros, v_mean=config.svo_v_mean, entropy_threshold=0.0,
                                opening_advantage=lambda *a: False, config=config,
                                cadence=cadence)


def _check_data(run_dir: Path, dataset: Dataset) -> tuple[str, RunManifest]:
    """``(the data set's content hash, the run's manifest)``; refuses a data set other than
    the run's (its manifest's ``data_hash``)."""
    want, manifest = run_data_hash(run_dir)
    have = dataset.content_hash()
    if want and want != have:
        name = manifest.data.name
        raise DistillDataError(
            f"{run_dir / 'manifest.json'}: the run was played on data {want[:12]} ({name}); "
            f"the data given ({dataset.name}) hashes to {have[:12]}: pass --data with the run's "
            f"data set")
    return have, manifest


def _agent_records(run_dir: Path, agent: str, results: Sequence[KeyframeResult],
                   decisions: Sequence[DecisionRecord]
                   ) -> tuple[list[DecisionRecord], list[DecisionRecord], list[dict[str, Any]]]:
    """``(the agent's decisions, those at keyframes with a result, those keyframes)``; each
    decision once (a run resumed over a partly written chunk may repeat one)."""
    first: dict[tuple[str, int], DecisionRecord] = {}
    for d in decisions:
        if d.agent == agent:
            first.setdefault((d.keyframe_id, int(d.decision_index)), d)
    mine = list(first.values())
    if not mine:
        targeted = sorted({d.agent for d in decisions if d.target_speed is not None})
        raise DistillDataError(f"{run_dir}: no decisions of agent {agent!r}; agents with target "
                               f"speeds in this run: {', '.join(targeted) or 'none'}")
    kfs = {}
    for r in results:
        if r.agent == agent:
            kfs[r.keyframe_id] = {"game_id": r.game_id, "frame": r.frame, "role": r.role,
                                  "kind": r.kind, "keyframe_id": r.keyframe_id}
    rows = [d for d in mine if d.keyframe_id in kfs]
    if len(rows) < len(mine):
        missing = sorted({d.keyframe_id for d in mine} - set(kfs))
        raise DistillDataError(f"{run_dir}: decisions of {agent!r} at keyframes with no result "
                               f"(e.g. {missing[0]}): results.jsonl and decisions.jsonl disagree")
    return mine, rows, list(kfs.values())


def dataset_from_run(run_dir: str | Path, run: tuple[Sequence[KeyframeResult],
                                                     Sequence[DecisionRecord], Mapping[str, Any]],
                     agent: str, dataset: Dataset, *, config: GameConfig = DEFAULT_CONFIG
                     ) -> tuple[DistillDataset, RunExtraction]:
    """The decisions of ``agent`` (``MODEL/STRATEGY``) in the run at ``run_dir``.

    Args:
        run_dir: the open-loop run directory (its manifest is read here).
        run: its ``(results, decisions, run info)`` as :func:`harness.report.rundir.load_run`
            reads them (the command layer reads them: the report stage sits above this one).
        agent: the agent's name in the decision log.
        dataset: the data set the run was played on (its content hash must match the
            manifest's ``data_hash``).

    Raises:
        DistillDataError: wrong data set, unknown agent (the run's agents are listed), no
            decision with a target speed, or a log that does not replay on this data.
    """
    run_dir = Path(run_dir)
    have, manifest = _check_data(run_dir, dataset)
    results, decisions, info = run
    mine, rows, keyframes = _agent_records(run_dir, agent, results, decisions)
    try:
        batch = keyframe_batch(keyframes, dataset.index_of)
    except KeyError as exc:
        raise DistillDataError(f"{run_dir}: {exc.args[0]} is not in data set "
                               f"{dataset.name!r}") from None
    cadence = Cadence.from_manifest(manifest)  # the run's decision clock
    policy = LoggedDecisions.from_records(mine, agent, cadence.decision_interval)
    tr = keyframe_trajectories(_bundle(dataset, config, cadence), batch, policy)
    pos = {k["keyframe_id"]: i for i, k in enumerate(keyframes)}
    used = [d for d in rows if d.target_speed is not None]
    if not used:
        raise DistillDataError(f"{run_dir}: agent {agent!r} has no decision with a target speed "
                               f"({len(rows)} decisions, none parseable or a per-frame policy)")
    i = np.array([pos[d.keyframe_id] for d in used], np.int64)
    di = np.array([d.decision_index for d in used], np.int64)
    start = cadence.decision_interval * di
    idx = start[:, None] + np.arange(WINDOW)[None, :]
    windows = tr.states[i[:, None], idx]
    frames = tr.frames[i[:, None], idx]
    veh = batch.role_is_veh[i]
    cur = np.where(veh, windows[:, -1, 3], windows[:, -1, 1])
    logged = np.array([d.current_speed for d in used])
    bad = np.flatnonzero(np.abs(cur - logged) > SPEED_TOLERANCE)
    if bad.size:
        d = used[int(bad[0])]
        raise DistillDataError(
            f"{run_dir}: {agent} at keyframe {d.keyframe_id}, decision {d.decision_index}: the "
            f"log says speed {d.current_speed!r} m/s, the replay gives {cur[bad[0]]!r} "
            f"({bad.size} such decisions): the log does not replay on this data")
    lo, hi = role_speed_range(veh, config)
    tgt = np.clip(np.array([d.target_speed for d in used], np.float64), lo, hi)
    ds = dataset
    meta = {
        "source": "run", "run_id": info.get("run_id", run_dir.name), "run_dir": str(run_dir),
        "agent": agent, "data_name": ds.name, "data_hash": have,
        "synthetic": bool(ds.synthetic) or bool(info.get("synthetic")),
        "decision_points": "every logged decision of the agent (+0, +0.5, +1.0, +1.5 s of each "
                           "keyframe while its game runs)",
        "target": "the agent's target speed, clipped to the role's speed range",
        "n_logged": len(mine), "n_unparseable": len(rows) - len(used),
        "outcome_model_hash": manifest.outcome_model_hash,
    }
    kind = np.asarray(batch.kind, dtype=object)[i]
    out = DistillDataset(windows, frames, veh, cur, tgt,
                         np.array([keyframes[j]["game_id"] for j in i], dtype=object),
                         np.array([d.keyframe_id for d in used], dtype=object), di, kind,
                         np.full(i.size, "", dtype=object), meta)
    return out, RunExtraction(len(mine), len(used), len(rows) - len(used), len(keyframes))
