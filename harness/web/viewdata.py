"""What ``harness view`` shows, computed from a run directory and the data it ran on.

* the leaderboard (:func:`harness.report.build_leaderboard`, as JSON);
* the keyframes of every agent, filterable by model, strategy, keyframe kind, role and
  violation;
* per (agent, keyframe): the agent's 40 frames re-simulated from its decision log
  (:func:`harness.openloop.replay.keyframe_trajectories`) beside the human's recorded
  continuation, the per-frame outcome probabilities of both, and per decision the snapshot,
  the prompt (re-rendered with :mod:`harness.prompts` from the context the agent saw), the raw
  answer, the parsed target and its violation, with p̄C / p̄F of the agent and the human;
* recorded games (a closed-loop tournament's, or people's from ``harness play``) replayed the
  same way from a data-set directory.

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
from harness.data.summary import game_table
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
from harness.policies.registry import REFERENCE_NAMES, PolicyContext, resolve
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

    # -- leaderboard ------------------------------------------------------------------------

    def set_leaderboard(self, lb) -> None:
        """Use an already built :class:`~harness.report.Leaderboard`."""
        from harness.report.formats import to_json

        self._board = json.loads(to_json(lb))

    def leaderboard(self, n_resamples: int = 2000) -> dict[str, Any]:
        """The leaderboard as the report's JSON (cached)."""
        if self._board is None:
            from harness.report import build_leaderboard
            from harness.report.formats import to_json

            lb = build_leaderboard(self.results, self.decisions, run_info=self.info,
                                   n_resamples=n_resamples)
            self._board = json.loads(to_json(lb))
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

    def __len__(self) -> int:
        return len(self.ds)

    def games(self, offset: int = 0, limit: int = PAGE_LIMIT) -> dict[str, Any]:
        """A page of the games with outcome, scores, players."""
        ds, t = self.ds, self.table
        rows = []
        for i in range(max(0, offset), min(len(ds), max(0, offset) + max(1, min(limit, 1000)))):
            rows.append({"game_id": str(ds.game_id[i]), "outcome": str(t.outcome[i]),
                         "ped_score": _f(t.ped_score[i], 2), "veh_score": _f(t.veh_score[i], 2),
                         "duration_s": _f(t.duration_s[i], 2), "category": str(t.category[i]),
                         **{k: str(ds.meta[k][i]) for k in ("ped_player", "veh_player", "mode")
                            if k in ds.meta}})
        return {"name": ds.name, "synthetic": bool(ds.synthetic), "total": len(ds),
                "offset": offset, "rows": rows}

    def game(self, game_id: str) -> dict[str, Any]:
        """One game's states frame by frame, as re-simulated from its inputs."""
        ds = self.ds
        i = ds.index_of(game_id)
        st = ds.states(self.config)[ds.frames_of(i)]
        t = self.table
        return {"game_id": game_id, "initial": [float(ds.ped_x0[i]), float(ds.veh_y0[i]),
                                               float(ds.ped_v0[i]), float(ds.veh_v0[i])],
                "orientation": str(ds.meta["orientation"][i]) if "orientation" in ds.meta
                and ds.meta["orientation"][i] else "horizontal",
                "states": np.round(st, 6).tolist(), "outcome": str(t.outcome[i]),
                "ped_score": _f(t.ped_score[i], 2), "veh_score": _f(t.veh_score[i], 2),
                "meta": {k: str(v[i]) for k, v in ds.meta.items()}}




class TournamentView:
    """A closed-loop tournament's ``games.csv`` (one row per game: ``ped, veh, game, ped_x0,
    veh_y0, ped_v0, veh_v0, outcome, ped_score, veh_score, terminal_frame``) replayed by playing
    the two named policies again from the game's initial state.

    Deterministic policies (robots, ``hold``, students) reproduce the game exactly; the page
    says when a replay's outcome or scores differ from the recorded ones (a stochastic policy,
    or one that cannot be resolved here, e.g. an LLM without its provider set-up).
    """

    def __init__(self, path: str | Path, config=None) -> None:
        import csv

        from harness.game import DEFAULT_CONFIG

        self.path, self.config = Path(path), config or DEFAULT_CONFIG
        with (self.path / "games.csv").open(newline="", encoding="utf-8") as fh:
            self.rows = [r for r in csv.DictReader(fh) if r.get("terminal_frame")]
        for r in self.rows:
            r["game_id"] = f"{r['ped']}|{r['veh']}|{r['game']}"
        self.index = {r["game_id"]: r for r in self.rows}
        self.name = f"tournament {self.path.name}"
        self.synthetic = False

    def __len__(self) -> int:
        return len(self.rows)

    def games(self, offset: int = 0, limit: int = PAGE_LIMIT) -> dict[str, Any]:
        """A page of the games."""
        page = self.rows[max(0, offset):max(0, offset) + max(1, min(limit, 1000))]
        cfg = self.config
        rows = [{"game_id": r["game_id"], "outcome": r["outcome"],
                 "ped_score": _f(r["ped_score"], 2), "veh_score": _f(r["veh_score"], 2),
                 "duration_s": _f(int(r["terminal_frame"]) * cfg.dt, 2), "category": "",
                 "ped_player": r["ped"], "veh_player": r["veh"]} for r in page]
        return {"name": self.name, "synthetic": False, "total": len(self.rows),
                "offset": offset, "rows": rows}

    def game(self, game_id: str) -> dict[str, Any]:
        """One game replayed frame by frame (``note`` says whether it matches the record)."""
        from harness.game import BatchGame
        from harness.game.episode import GameBatch, pairing
        from harness.game.scoring import OUTCOME_NAMES, RUNNING

        r = self.index.get(game_id)
        if r is None:
            raise KeyError(f"unknown game {game_id!r}")
        init = [float(r[k]) for k in ("ped_x0", "veh_y0", "ped_v0", "veh_v0")]
        note = None
        try:
            ctx = PolicyContext(config=self.config)
            ped, veh = resolve(r["ped"], ctx), resolve(r["veh"], ctx)
            batch = GameBatch.from_initial(*[[v] for v in init], game_id=[game_id])
            ep = play_sync(batch, pairing(ped, veh, 1), config=self.config, record=True)
            states = ep.states[0]
            code = int(ep.outcome[0])
            out = OUTCOME_NAMES[code] if code != RUNNING else "timeout"
            ps, vs = float(ep.ped_score[0]), float(ep.veh_score[0])
            if out != r["outcome"] or abs(ps - float(r["ped_score"])) > 1e-3 \
                    or abs(vs - float(r["veh_score"])) > 1e-3:
                note = (f"the replay ends {out} ({ps:.2f} / {vs:.2f}), the tournament recorded "
                        f"{r['outcome']} ({float(r['ped_score']):.2f} / "
                        f"{float(r['veh_score']):.2f}): a policy is stochastic")
        except Exception as exc:  # noqa: BLE001 - shown on the page
            g = BatchGame([init[0]], [init[1]], [init[2]], [init[3]], self.config, record=True)
            states = g.trajectory()[:, 0]
            note = f"cannot replay: {exc}"
        return {"game_id": game_id, "initial": init, "orientation": "horizontal",
                "states": np.round(states, 6).tolist(), "outcome": r["outcome"],
                "ped_score": _f(r["ped_score"], 2), "veh_score": _f(r["veh_score"], 2),
                "meta": {"ped_player": r["ped"], "veh_player": r["veh"]}, "note": note}


__all__ = ["GamesView", "PAGE_LIMIT", "RunView", "TournamentView"]
