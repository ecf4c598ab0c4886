"""What ``harness view`` shows, computed from a run directory and the data it ran on.

* the leaderboard (:func:`harness.report.build_leaderboard`, as JSON);
* the keyframes of every agent, filterable by model, strategy, keyframe kind, role and
  violation;
* per (agent, keyframe): the agent's 40 frames re-simulated from its decision log
  (:func:`harness.openloop.replay.keyframe_trajectories`) beside the human's recorded
  continuation, the per-frame outcome probabilities of both, and per decision the snapshot,
  the prompt (re-rendered with :mod:`harness.prompts` from the context the agent saw), the raw
  answer, the parsed target and its violation, with p̄C / p̄F of the agent and the human;
* recorded games of a data-set directory (people's from ``harness play``, synthetic ones)
  replayed from their recorded inputs (a tournament's: :mod:`harness.web.tournament_view`).

Nothing here writes to the run directory.
"""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from harness.data.dataset import Dataset
from harness.data.games_csv import abandoned_mask
from harness.data.summary import game_table
from harness.game import ACTION_NAMES
from harness.game.episode import Assignment, play_sync
from harness.openloop.manifest import Condition, read_manifest
from harness.openloop.replay import LoggedDecisions, keyframe_trajectories
from harness.openloop.rollout import (
    WINDOW,
    KeyframeBatch,
    OpenLoopData,
    keyframe_batch,
    keyframe_games,
)
from harness.openloop.work import policy_context
from harness.policies.llm import observation_contexts
from harness.policies.reference import ReplayPolicy
from harness.policies.registry import REFERENCE_NAMES, resolve
from harness.report.rundir import load_run
from harness.types import DecisionRecord, KeyframeResult, Seats

PAGE_LIMIT = 200


def _f(v: Any, nd: int = 6) -> Any:
    if v is None:
        return None
    v = float(v)
    return None if not np.isfinite(v) else round(v, nd)


class RunView:
    """A run directory opened for viewing.

    Args:
        run_dir: the open-loop run directory.
        data: the prepared open-loop data of the data set the run used.
        predict: the outcome-model predictor (for the agent's per-frame probabilities and the
            HSN snapshots' cumulative entropy).
        templates: the template registry (prompts are re-rendered from it).
    """

    def __init__(self, run_dir: str | Path, data: OpenLoopData, predict, templates) -> None:
        self.path = Path(run_dir)
        self.results, self.decisions, self.info = load_run(self.path)
        self.manifest = read_manifest(self.path)
        self.data, self.predict, self.templates = data, predict, templates
        want = self.manifest.data_hash
        self.data_matches = want is None or want == data.dataset.content_hash()
        self.by_key: dict[tuple[str, str], KeyframeResult] = {
            (r.agent, r.keyframe_id): r for r in self.results}
        self.dec_by_key: dict[tuple[str, str], list[DecisionRecord]] = defaultdict(list)
        for d in self.decisions:
            self.dec_by_key[(d.agent, d.keyframe_id)].append(d)
        for v in self.dec_by_key.values():
            v.sort(key=lambda d: d.decision_index)
        self._board: dict[str, Any] | None = None
        self.board_source = "recomputed"
        board = self.path / "leaderboard.json"
        if board.exists():  # the run's own leaderboard, as the run wrote it (not recomputed)
            try:
                self._board = json.loads(board.read_text("utf-8"))
                self.board_source = "read from leaderboard.json"
            except json.JSONDecodeError as exc:
                raise ValueError(f"{board}: not valid JSON ({exc})") from None
            self._board["source"] = self.board_source

    # -- leaderboard ------------------------------------------------------------------------

    def set_leaderboard(self, lb) -> None:
        """Use an already built :class:`~harness.report.Leaderboard` (a run that wrote none:
        built with the run's defaults, 10,000 resamples, and labelled recomputed)."""
        from harness.report.formats import to_json

        self._board = json.loads(to_json(lb))
        self._board["source"] = self.board_source = "recomputed (the run wrote no leaderboard)"

    def leaderboard(self) -> dict[str, Any]:
        """The leaderboard as the report's JSON: the run's own ``leaderboard.json``.

        Raises:
            KeyError: the run wrote none and none was set.
        """
        if self._board is None:
            raise KeyError("the run wrote no leaderboard.json")
        return self._board

    # -- keyframe list ----------------------------------------------------------------------

    def _row(self, r: KeyframeResult) -> dict[str, Any]:
        decs = self.dec_by_key.get((r.agent, r.keyframe_id), [])
        viol = sorted({d.violation for d in decs if d.violation})
        human = self.by_key.get(("human", r.keyframe_id))
        return {"agent": r.agent, "model": r.model, "strategy": r.strategy,
                "keyframe_id": r.keyframe_id, "game_id": r.game_id, "frame": r.frame,
                "role": r.role, "kind": r.kind, "p_c": _f(r.collision_probability),
                "p_f": _f(r.first_passage_probability), "outcome": r.outcome,
                "violations": viol,
                "human_p_c": _f(human.collision_probability) if human else None,
                "human_p_f": _f(human.first_passage_probability) if human else None}

    def facets(self) -> dict[str, list[str]]:
        """The values each filter can take."""
        viol = sorted({d.violation for d in self.decisions if d.violation})
        return {"agent": sorted({r.agent for r in self.results}),
                "model": sorted({r.model for r in self.results if r.model}),
                "strategy": sorted({r.strategy for r in self.results if r.strategy}),
                "kind": sorted({r.kind for r in self.results}),
                "role": ["ped", "veh"], "violation": ["any", "none", *viol]}

    def keyframes(self, *, agent: str = "", model: str = "", strategy: str = "", kind: str = "",
                  role: str = "", violation: str = "", offset: int = 0,
                  limit: int = PAGE_LIMIT) -> dict[str, Any]:
        """Rows (agent, keyframe) matching every given filter ("" = any), a page of them."""
        rows = []
        for r in self.results:
            if (agent and r.agent != agent) or (model and r.model != model) \
                    or (strategy and r.strategy != strategy) or (kind and r.kind != kind) \
                    or (role and r.role != role):
                continue
            if violation:
                viol = {d.violation for d in self.dec_by_key.get((r.agent, r.keyframe_id), [])
                        if d.violation}
                if (violation == "any" and not viol) or (violation == "none" and viol) or \
                        (violation not in ("any", "none") and violation not in viol):
                    continue
            rows.append(r)
        limit = max(1, min(int(limit), 1000))
        page = rows[max(0, int(offset)):max(0, int(offset)) + limit]
        return {"total": len(rows), "offset": offset, "rows": [self._row(r) for r in page]}

    # -- one keyframe -----------------------------------------------------------------------

    def _batch(self, r: KeyframeResult) -> KeyframeBatch:
        return keyframe_batch([{"game_id": r.game_id, "frame": r.frame, "role": r.role,
                                "kind": r.kind, "keyframe_id": r.keyframe_id}],
                              self.data.dataset.index_of)

    def _policy(self, agent: str, keyframe_id: str):
        if agent in REFERENCE_NAMES and agent != "human":
            return resolve(agent, policy_context(self.data))  # the run's cadence too
        return LoggedDecisions.from_records(self.dec_by_key.get((agent, keyframe_id), []),
                                            agent, self.data.cadence.decision_interval)

    def _human(self, keyframes: KeyframeBatch) -> tuple[np.ndarray, np.ndarray, int]:
        """The recording's frames k-19..k+40 (frozen after its end), probabilities of
        k..k+40 (one-hot from the end on), and the end's index in the 60 frames."""
        d = self.data
        g, k = int(keyframes.game[0]), int(keyframes.frame[0])
        last = int(d.terminal[g])
        frames = np.arange(k - WINDOW + 1, k + self.data.cadence.horizon + 1)
        rows = d.dataset.offsets[g] + np.clip(frames, 0, last)
        probs = d.probs[rows[WINDOW - 1:]].copy()
        onehot = np.zeros(3)
        code = int(d.outcome[g])
        if 0 <= code <= 2:
            onehot[code] = 1.0
        probs[frames[WINDOW - 1:] >= last] = onehot
        return d.states[rows], probs, last - (k - WINDOW + 1)

    def _agent_pass(self, keyframes: KeyframeBatch, policy) -> tuple[np.ndarray, list[Any]]:
        """The agent's outcome probabilities of k..k+40 and the prompt contexts it saw."""
        d = self.data
        batch = keyframe_games(d, keyframes)
        veh = keyframes.role_is_veh
        seats = Seats(np.arange(1), veh, batch.initial, batch.start_frame, batch.game_id,
                      batch.meta)
        contexts: list[Any] = []

        def on_choice(i: int, step: int, obs, choice) -> None:
            if i == 0 and d.cadence.decides_at(step) and obs.running[0]:
                contexts.append(observation_contexts(
                    obs, seats, np.array([0]), v_mean=d.v_mean,
                    entropy_threshold=d.entropy_threshold,
                    opening_advantage=d.opening_advantage, config=d.config)[0])

        ep = play_sync(batch, [Assignment(policy, np.arange(1), veh.copy()),
                               Assignment(ReplayPolicy(d.dataset, d.config), np.arange(1),
                                          ~veh)],
                       config=d.config, horizon=d.cadence.horizon, predictor=self.predict,
                       keep_probs=True, on_choice=on_choice)
        return ep.probs[0], contexts

    def keyframe(self, agent: str, keyframe_id: str) -> dict[str, Any]:
        """Everything the keyframe page shows.

        Raises:
            KeyError: no result of this agent on this keyframe.
        """
        r = self.by_key.get((agent, keyframe_id))
        if r is None:
            raise KeyError(f"no result of agent {agent!r} on keyframe {keyframe_id!r}")
        keyframes = self._batch(r)
        h_states, h_probs, h_end = self._human(keyframes)
        if agent == "human":
            a_states, a_probs, a_end, contexts = h_states, h_probs, h_end, []
        else:
            policy = self._policy(agent, keyframe_id)
            tr = keyframe_trajectories(self.data, keyframes, policy)
            a_states = tr.states[0]
            a_end = int(tr.end_step[0]) + WINDOW - 1 if tr.end_step[0] >= 0 else -1
            a_probs, contexts = self._agent_pass(keyframes, policy)
        h_end = h_end if h_end < WINDOW + self.data.cadence.horizon else -1
        ds = self.data.dataset
        g = int(keyframes.game[0])
        decisions = []
        strategy = r.strategy
        tmpl_note = None
        if strategy:
            want = (self.manifest.conditions.get(agent) or Condition()).spec.get("template_hash")
            try:
                have = self.templates.template_hash(strategy)
            except Exception as exc:  # noqa: BLE001 - shown, not raised
                have, tmpl_note = None, f"template {strategy!r} not found: {exc}"
            if want and have and want != have:
                tmpl_note = (f"the template {strategy!r} changed since the run (hash "
                             f"{have[:12]} now, {want[:12]} in the run): the prompt shown is "
                             "today's rendering")
        for dec in self.dec_by_key.get((agent, keyframe_id), []):
            item = asdict(dec)
            item["frame"] = r.frame + self.data.cadence.decision_interval * dec.decision_index
            ctx = contexts[dec.decision_index] if dec.decision_index < len(contexts) else None
            if ctx is not None:
                item["snapshot"] = [asdict(f) for f in ctx.frames]
                if strategy:
                    try:
                        item["prompt"] = list(self.templates.render(strategy, ctx).messages)
                    except Exception as exc:  # noqa: BLE001 - shown, not raised
                        item["prompt_error"] = str(exc)
            decisions.append(item)
        human = self.by_key.get(("human", keyframe_id))
        return {
            "agent": agent, "model": r.model, "strategy": strategy,
            "keyframe_id": keyframe_id, "game_id": r.game_id, "frame": r.frame, "role": r.role,
            "kind": r.kind, "initial": [float(ds.ped_x0[g]), float(ds.veh_y0[g]),
                                        float(ds.ped_v0[g]), float(ds.veh_v0[g])],
            "orientation": str(ds.meta.get("orientation", np.array([""] * len(ds)))[g] or
                               "horizontal"),
            "first_frame": r.frame - WINDOW + 1, "takeover_index": WINDOW - 1,
            "agent_states": np.round(a_states, 6).tolist(),
            "human_states": np.round(h_states, 6).tolist(),
            "agent_end": a_end, "human_end": h_end,
            "agent_probs": np.round(a_probs, 6).tolist(),
            "human_probs": np.round(h_probs, 6).tolist(),
            "p_c": _f(r.collision_probability), "p_f": _f(r.first_passage_probability),
            "outcome": r.outcome,
            "human_p_c": _f(human.collision_probability) if human else None,
            "human_p_f": _f(human.first_passage_probability) if human else None,
            "human_outcome": human.outcome if human else None,
            "decisions": decisions, "template_note": tmpl_note,
        }


class GamesView:
    """Recorded games (a data-set directory) replayed whole."""

    def __init__(self, dataset: Dataset, config=None) -> None:
        from harness.game import DEFAULT_CONFIG

        self.ds, self.config = dataset, config or DEFAULT_CONFIG
        self.table = game_table(dataset, self.config)
        self.name, self.synthetic = dataset.name, bool(dataset.synthetic)
        self.abandoned = abandoned_mask(dataset.meta, len(dataset))

    def __len__(self) -> int:
        return len(self.ds)

    @property
    def synthetic_note(self) -> str | None:
        """The page's label for a synthetic data set (``None`` for people's games)."""
        if not self.synthetic:
            return None
        return (f"SYNTHETIC: {self.name} is a synthetic data set (simulated participants); "
                "these games describe the simulation, not people.")

    def games(self, offset: int = 0, limit: int = PAGE_LIMIT) -> dict[str, Any]:
        """A page of the games with outcome, scores, players, the abandoned flag."""
        ds, t = self.ds, self.table
        offset = max(0, int(offset))
        rows = []
        for i in range(offset, min(len(ds), offset + max(1, min(int(limit), 1000)))):
            rows.append({"game_id": str(ds.game_id[i]), "outcome": str(t.outcome[i]),
                         "ped_score": _f(t.ped_score[i], 2), "veh_score": _f(t.veh_score[i], 2),
                         "duration_s": _f(t.duration_s[i], 2), "category": str(t.category[i]),
                         "abandoned": bool(self.abandoned[i]), "synthetic": self.synthetic,
                         **{k: str(ds.meta[k][i]) for k in ("ped_player", "veh_player", "mode")
                            if k in ds.meta}})
        return {"name": ds.name, "synthetic": self.synthetic, "note": self.synthetic_note,
                "total": len(ds), "offset": offset, "rows": rows}

    def game(self, game_id: str) -> dict[str, Any]:
        """One game replayed from its recorded inputs: the states the simulator computes from
        them, frame by frame, with the inputs; ``identical`` says whether they equal the
        recorded states (``frames.csv``'s ``%.6f``) where the data set records them."""
        ds = self.ds
        i = ds.index_of(game_id)
        rows = ds.frames_of(i)
        st = ds.states(self.config)[rows]
        rec = {k: v[rows] for k, v in ds.recorded.items()}
        identical, note = None, None
        if set(rec) >= {"ped_x", "ped_v", "veh_y", "veh_v"}:
            recorded = np.stack([rec["ped_x"], rec["ped_v"], rec["veh_y"], rec["veh_v"]], 1)
            diff = float(np.abs(recorded - st).max()) if len(st) else 0.0
            identical = diff <= 1e-4  # the recorded %.6f states (verify's tolerance)
            if not identical:
                note = (f"the replay of the recorded inputs differs from the recorded states "
                        f"by up to {diff:.4g}: harness data verify reports this game")
        t = self.table
        names = ACTION_NAMES
        pa = [names[int(a)] for a in ds.ped_action[rows]]
        va = [names[int(a)] for a in ds.veh_action[rows]]
        return {"game_id": game_id, "initial": [float(ds.ped_x0[i]), float(ds.veh_y0[i]),
                                               float(ds.ped_v0[i]), float(ds.veh_v0[i])],
                "orientation": str(ds.meta["orientation"][i]) if "orientation" in ds.meta
                and ds.meta["orientation"][i] else "horizontal",
                "states": np.round(st, 6).tolist(), "ped_action": pa, "veh_action": va,
                "identical": identical, "note": note, "synthetic": self.synthetic,
                "abandoned": bool(self.abandoned[i]), "outcome": str(t.outcome[i]),
                "ped_score": _f(t.ped_score[i], 2), "veh_score": _f(t.veh_score[i], 2),
                "meta": {k: str(v[i]) for k, v in ds.meta.items()}}


__all__ = ["GamesView", "PAGE_LIMIT", "RunView", "TournamentView"]

from harness.web.tournament_view import TournamentView  # noqa: E402 - re-exported
