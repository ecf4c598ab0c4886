"""The open loop of Methods 4.2, vectorised over a chunk of keyframes.

At each keyframe the agent takes over the keyframe's player. It decides at +0, +0.5, +1.0 and
+1.5 s (frames k, k+10, k+20, k+30); each decision sees a snapshot of the last (up to) 20
frames, simulated frames included. Between decisions the 20 Hz simulation moves the agent toward
its target speed (landing exactly on it, then holding) while the opponent replays its recorded
actions (holding its last speed once the recording ends). The 40 frames after the keyframe are
scored by the outcome model: p̄C is the mean of p_C over frames k+1..k+40, p̄F the mean of p_P
(agent = pedestrian) or p_V (agent = vehicle). Frames from the end of a simulated game onwards
take its realised outcome as a one-hot distribution. The recorded continuation, scored the same
way, is the human baseline.

Everything here works on arrays of B keyframes at once; only the agent's decisions are awaited
one by one (concurrently).
"""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass

import numpy as np

from harness.data.dataset import Dataset
from harness.game import ACC, DEC, DEFAULT_CONFIG, HOLD, BatchGame, GameConfig, ttc
from harness.game.scoring import COLLISION, OUTCOME_NAMES, PED_FIRST, RUNNING, VEH_FIRST
from harness.norms.entropy import cumulative_entropy, game_entropy
from harness.norms.svo import svo_angles
from harness.types import (
    ActionClass,
    Decision,
    DecisionRecord,
    DecisionRequest,
    KeyframeResult,
    PromptContext,
    SnapshotFrame,
)

WINDOW = 20  # frames of outcome-model input and of the snapshot (Supp. Notes 3.2, 6.1)
HORIZON = 40  # frames scored after the keyframe (2 s, Methods 4.2)
DECISION_EVERY = 10  # frames between decisions (0.5 s)
N_DECISIONS = HORIZON // DECISION_EVERY  # 4
CON_THRESHOLD = 0.05  # |residual| / v_max below which a decision is Con (Supp. Note 5.3)

#: Predictor: (B, 20, 4) states (ped_x, ped_v, veh_y, veh_v) -> (B, 3) probabilities (P, V, C),
#: temperature applied.
Predictor = Callable[[np.ndarray], np.ndarray]
#: Frame controller (robots): (state (B, 4), t (B,), role_is_veh (B,), ctx) -> actions (B,).
FrameController = Callable[[np.ndarray, np.ndarray, np.ndarray, dict], np.ndarray]


def action_class(residual_over_vmax) -> np.ndarray:
    """Acc / Con / Dec of (target - current) / v_max (Supp. Note 5.3; DESIGN.md)."""
    r = np.asarray(residual_over_vmax, float)
    return np.where(np.abs(r) < CON_THRESHOLD, "con", np.where(r > 0, "acc", "dec"))


ACTION_TO_CLASS: dict[int, ActionClass] = {ACC: "acc", HOLD: "con", DEC: "dec"}


@dataclass
class OpenLoopData:
    """A data set prepared once for the open loop: re-simulated states and recorded outcomes.

    Attributes:
        dataset: the games.
        states: (M, 4) per frame row: ped_x, ped_v, veh_y, veh_v.
        probs: (M, 3) outcome-model probabilities of the recorded frames (P, V, C), T applied.
        cum_entropy: (M,) cumulative game entropy (bit·s) from the game's start to each frame.
        outcome: (N,) recorded outcome codes; terminal: (N,) terminal frame per game.
        v_mean: the outcome model's v_mean for SVO (eq. 2).
        entropy_threshold: the HSN threshold (the model's recomputed one, or the paper's 5.27).
    """

    dataset: Dataset
    states: np.ndarray
    probs: np.ndarray
    cum_entropy: np.ndarray
    outcome: np.ndarray
    terminal: np.ndarray
    v_mean: float
    entropy_threshold: float
    opening_advantage: Callable[[str, float, float, float, float], bool]
    config: GameConfig = DEFAULT_CONFIG

    @classmethod
    def prepare(cls, dataset: Dataset, probs: np.ndarray, *, v_mean: float,
                entropy_threshold: float,
                opening_advantage: Callable[[str, float, float, float, float], bool],
                config: GameConfig = DEFAULT_CONFIG) -> OpenLoopData:
        """Build from a data set and the recorded frames' probabilities (M, 3)."""
        sim = dataset.simulate(config)
        states = dataset.states(config)
        cum = cumulative_entropy(game_entropy(probs), dataset.offsets, config.dt)
        return cls(dataset, states, np.asarray(probs, float), cum, sim.outcome.copy(),
                   dataset.n_frames - 1, v_mean, entropy_threshold, opening_advantage, config)


@dataclass(frozen=True)
class KeyframeBatch:
    """B keyframes: row index of the game, keyframe frame, role (0 ped, 1 veh), kind, id."""

    game: np.ndarray
    frame: np.ndarray
    role_is_veh: np.ndarray
    kind: np.ndarray
    keyframe_id: np.ndarray

    def __len__(self) -> int:
        return int(self.game.shape[0])


def _outcome_name(code) -> str | None:
    """Outcome name of a code (``None`` while running)."""
    code = int(code)
    return OUTCOME_NAMES[code] if code != RUNNING else None


def _one_hot(outcome: np.ndarray) -> np.ndarray:
    out = np.zeros((outcome.shape[0], 3))
    for code, col in ((PED_FIRST, 0), (VEH_FIRST, 1), (COLLISION, 2)):
        out[outcome == code, col] = 1.0
    return out


def _row(data: OpenLoopData, game: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Frame rows of (game, frame), frames clipped into the recording."""
    last = data.terminal[game]
    return data.dataset.offsets[game] + np.clip(frame, 0, last)


def _history(data: OpenLoopData, kb: KeyframeBatch) -> np.ndarray:
    """(B, 20, 4) recorded states of frames k-19..k, left-padded with the game's first frame."""
    offs = np.arange(-WINDOW + 1, 1)
    frames = kb.frame[:, None] + offs[None, :]
    rows = data.dataset.offsets[kb.game][:, None] + np.clip(frames, 0, None)
    return data.states[rows]


def score_window(probs_after: np.ndarray, role_is_veh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """p̄C and p̄F from (B, 40, 3) probabilities of frames k+1..k+40 (Methods 4.2)."""
    p_c = probs_after[:, :, 2].mean(axis=1)
    p_f = np.where(role_is_veh, probs_after[:, :, 1].mean(axis=1), probs_after[:, :, 0].mean(axis=1))
    return p_c, p_f


def human_baseline(data: OpenLoopData, kb: KeyframeBatch) -> tuple[np.ndarray, np.ndarray]:
    """p̄C, p̄F of the recorded continuation (frames at or after the recorded end: one-hot)."""
    frames = kb.frame[:, None] + np.arange(1, HORIZON + 1)[None, :]
    rows = _row(data, kb.game[:, None], frames)
    probs = data.probs[rows]  # (B, 40, 3)
    ended = frames >= data.terminal[kb.game][:, None]
    onehot = _one_hot(data.outcome[kb.game])[:, None, :]
    probs = np.where(ended[:, :, None], onehot, probs)
    return score_window(probs, kb.role_is_veh)


def recorded_action(data: OpenLoopData, game: np.ndarray, frame: np.ndarray,
                    role_is_veh: np.ndarray) -> np.ndarray:
    """Recorded action of a role at a frame; HOLD at or after the recording's terminal frame."""
    rows = _row(data, game, frame)
    act = np.where(role_is_veh, data.dataset.veh_action[rows], data.dataset.ped_action[rows])
    return np.where(frame >= data.terminal[game], HOLD, act).astype(np.int8)


class Rollout:
    """The simulation state of B keyframes played by one agent."""

    def __init__(self, data: OpenLoopData, kb: KeyframeBatch) -> None:
        self.data, self.kb = data, kb
        b = len(kb)
        self.hist = np.empty((b, WINDOW + HORIZON, 4))  # frames k-19 .. k+40
        self.hist[:, :WINDOW] = _history(data, kb)
        self.probs = np.zeros((b, HORIZON + 1, 3))  # frames k .. k+40
        self.probs[:, 0] = data.probs[_row(data, kb.game, kb.frame)]
        start = self.hist[:, WINDOW - 1]
        self.game = BatchGame(start[:, 0], start[:, 2], start[:, 1], start[:, 3], data.config,
                              frame0=kb.frame)
        self.ended_at = np.full(b, -1)  # step (1..40) at which the simulated game ended
        self.step_no = 0
        self.cum_before = np.where(kb.frame > 0,
                                   data.cum_entropy[_row(data, kb.game, kb.frame - 1)], 0.0)

    # -- snapshot ---------------------------------------------------------------------------
    def contexts(self, idx: Sequence[int]) -> list[PromptContext]:
        """Prompt contexts of keyframes ``idx`` at the current step (a decision point)."""
        d, kb, cfg = self.data, self.kb, self.data.config
        ds = d.dataset
        out = []
        s = self.step_no
        dt = cfg.dt
        for i in idx:
            g = int(kb.game[i])
            f_now = int(kb.frame[i]) + s
            first = max(0, f_now - WINDOW + 1)
            frames = np.arange(first, f_now + 1)
            hi = frames - int(kb.frame[i]) + WINDOW - 1  # index into hist
            st = self.hist[i, hi]
            t = frames * dt
            x0, y0, v0p, v0v = (float(ds.ped_x0[g]), float(ds.veh_y0[g]), float(ds.ped_v0[g]),
                                float(ds.veh_v0[g]))
            sp, sv, ss = svo_angles(st[:, 0], st[:, 1], st[:, 2], st[:, 3], t, x0, y0, v0p, v0v,
                                    cfg, d.v_mean)
            cum = self._cum_entropy(i, frames)
            pdist, vdist = np.abs(st[:, 0]), np.abs(st[:, 2])
            pt, vt = ttc(pdist, st[:, 1]), ttc(vdist, st[:, 3])
            snap = tuple(
                SnapshotFrame(int(frames[j]), float(t[j]), float(st[j, 0]), float(st[j, 1]),
                              float(pdist[j]), float(pt[j]), float(st[j, 2]), float(st[j, 3]),
                              float(vdist[j]), float(vt[j]), float(sp[j]), float(sv[j]),
                              float(cum[j]), float(ss[j]))
                for j in range(len(frames))
            )
            role = "veh" if kb.role_is_veh[i] else "ped"
            out.append(PromptContext(role, x0, y0, v0p, v0v, snap,
                                     bool(d.opening_advantage(role, x0, y0, v0p, v0v)),
                                     d.entropy_threshold))
        return out

    def _cum_entropy(self, i: int, frames: np.ndarray) -> np.ndarray:
        d, kb = self.data, self.kb
        k = int(kb.frame[i])
        g = int(kb.game[i])
        out = np.empty(len(frames))
        rec = frames < k
        if rec.any():
            out[rec] = d.cum_entropy[d.dataset.offsets[g] + frames[rec]]
        sim = ~rec
        if sim.any():
            steps = self.step_no + 1
            cum = cumulative_entropy(game_entropy(self.probs[i, :steps]), dt=d.config.dt,
                                     start=self.cum_before[i])
            out[sim] = cum[frames[sim] - k]
        return out

    # -- simulation -------------------------------------------------------------------------
    @property
    def running(self) -> np.ndarray:
        """Keyframes whose simulated game is still running."""
        return self.game.outcome == RUNNING

    def current_speed(self) -> np.ndarray:
        """(B,) the agent's current speed."""
        return np.where(self.kb.role_is_veh, self.game.veh_v, self.game.ped_v)

    def advance(self, target: np.ndarray | None, n: int, predict: Predictor,
                controller: FrameController | None = None, ctx: dict | None = None) -> None:
        """Simulate ``n`` frames with the agent tracking ``target`` (B,) or a frame controller,
        then score the new frames with the outcome model (one batched call)."""
        kb, d = self.kb, self.data
        veh = kb.role_is_veh
        for _ in range(n):
            f = kb.frame + self.step_no
            opp = recorded_action(d, kb.game, f, ~veh)
            if controller is not None:
                state = self.game.state()
                act = controller(state, f * d.config.dt, veh, ctx or {})
                pa = np.where(veh, opp, act)
                va = np.where(veh, act, opp)
                self.game.step(pa, va)
            else:
                tgt = np.asarray(target, float)
                self.game.step(np.where(veh, opp, HOLD), np.where(veh, HOLD, opp),
                               ped_target=np.where(veh, np.nan, tgt),
                               veh_target=np.where(veh, tgt, np.nan))
            self.step_no += 1
            self.hist[:, WINDOW - 1 + self.step_no] = self.game.state()
            newly = (self.game.outcome != RUNNING) & (self.ended_at < 0)
            self.ended_at[newly] = self.step_no
        s0 = self.step_no - n + 1
        steps = np.arange(s0, self.step_no + 1)
        # windows for the new frames whose game had not ended by then; from the end on, one-hot
        need = (self.ended_at[:, None] < 0) | (steps[None, :] < self.ended_at[:, None])
        bi, si = np.nonzero(need)
        if bi.size:
            sn = steps[si]
            win = self.hist[bi[:, None], sn[:, None] + np.arange(WINDOW)[None, :]]
            self.probs[bi, sn] = predict(win)
        eb, es = np.nonzero(~need)
        if eb.size:
            oh = _one_hot(self.game.outcome.astype(int))
            self.probs[eb, steps[es]] = oh[eb]

    def scores(self) -> tuple[np.ndarray, np.ndarray]:
        """p̄C, p̄F over frames k+1..k+40."""
        return score_window(self.probs[:, 1:], self.kb.role_is_veh)

    def outcomes(self) -> list[str | None]:
        """Realised outcome name where the simulated game ended inside the window."""
        return [_outcome_name(o) for o in self.game.outcome]


DecideFn = Callable[[DecisionRequest], Awaitable[Decision]]


async def play_target_agent(data: OpenLoopData, kb: KeyframeBatch, agent_name: str,
                            decide: DecideFn, predict: Predictor, *, model: str | None = None,
                            strategy: str | None = None) -> tuple[list[KeyframeResult],
                                                                  list[DecisionRecord]]:
    """Play B keyframes with a target-speed agent (an LLM or ``hold``)."""
    ro = Rollout(data, kb)
    decisions: list[DecisionRecord] = []
    cfg = data.config
    vmax = np.where(kb.role_is_veh, cfg.veh.v_max, cfg.ped.v_max)
    vmin = np.where(kb.role_is_veh, cfg.veh.v_min, cfg.ped.v_min)
    target = ro.current_speed().copy()
    for d_i in range(N_DECISIONS):
        idx = np.nonzero(ro.running)[0]
        if idx.size:
            ctxs = ro.contexts(idx)
            cur = ro.current_speed()
            reqs = [DecisionRequest(str(kb.keyframe_id[i]), d_i, ctx.role, float(cur[i]), ctx)
                    for i, ctx in zip(idx, ctxs, strict=True)]
            answers = await asyncio.gather(*(decide(r) for r in reqs))
            f_now = kb.frame[idx] + ro.step_no
            human = recorded_action(data, kb.game[idx], f_now, kb.role_is_veh[idx])
            for j, (i, ans) in enumerate(zip(idx, answers, strict=True)):
                tv = cur[i] if ans.target_speed is None else float(
                    np.clip(ans.target_speed, vmin[i], vmax[i]))
                target[i] = tv
                cls = str(action_class((tv - cur[i]) / vmax[i]))
                u = ans.usage
                decisions.append(DecisionRecord(
                    agent_name, str(kb.keyframe_id[i]), d_i, reqs[j].role, float(cur[i]),
                    ans.target_speed, ACTION_TO_CLASS[int(human[j])], cls,  # type: ignore[arg-type]
                    ans.violation, ans.raw_answer, ans.prompt_hash, u.prompt_tokens,
                    u.completion_tokens, u.cost_usd, u.latency_s, u.retries, ans.source))
        ro.advance(target, DECISION_EVERY, predict)
    return _results(ro, agent_name, model, strategy), decisions


def play_frame_agent(data: OpenLoopData, kb: KeyframeBatch, agent_name: str,
                     controller: FrameController, predict: Predictor,
                     ctx: dict | None = None) -> tuple[list[KeyframeResult], list[DecisionRecord]]:
    """Play B keyframes with a per-frame controller (the rule-based robots)."""
    ro = Rollout(data, kb)
    decisions: list[DecisionRecord] = []
    for d_i in range(N_DECISIONS):
        run = ro.running.copy()
        f_now = kb.frame + ro.step_no
        cur = ro.current_speed()
        ro.advance(None, 1, predict, controller, ctx)
        pa, va = ro.game.last_actions  # type: ignore[misc]
        act = np.where(kb.role_is_veh, va, pa)
        human = recorded_action(data, kb.game, f_now, kb.role_is_veh)
        for i in np.nonzero(run)[0]:
            decisions.append(DecisionRecord(
                agent_name, str(kb.keyframe_id[i]), d_i,
                "veh" if kb.role_is_veh[i] else "ped", float(cur[i]), None,
                ACTION_TO_CLASS[int(human[i])], ACTION_TO_CLASS[int(act[i])]))
        ro.advance(None, DECISION_EVERY - 1, predict, controller, ctx)
    return _results(ro, agent_name, None, None), decisions


def play_human(data: OpenLoopData, kb: KeyframeBatch) -> tuple[list[KeyframeResult],
                                                               list[DecisionRecord]]:
    """The human baseline: the recorded continuation, scored the same way."""
    p_c, p_f = human_baseline(data, kb)
    decisions = []
    for d_i in range(N_DECISIONS):
        f = kb.frame + DECISION_EVERY * d_i
        act = recorded_action(data, kb.game, f, kb.role_is_veh)
        rows = _row(data, kb.game, f)
        speed = np.where(kb.role_is_veh, data.states[rows, 3], data.states[rows, 1])
        alive = f < data.terminal[kb.game]
        for i in np.nonzero(alive)[0]:
            c = ACTION_TO_CLASS[int(act[i])]
            decisions.append(DecisionRecord("human", str(kb.keyframe_id[i]), d_i,
                                            "veh" if kb.role_is_veh[i] else "ped",
                                            float(speed[i]), None, c, c))
    ended = kb.frame + HORIZON >= data.terminal[kb.game]
    res = []
    ds = data.dataset
    for i in range(len(kb)):
        g = int(kb.game[i])
        res.append(KeyframeResult("human", None, None, str(kb.keyframe_id[i]),
                                  str(ds.game_id[g]), int(kb.frame[i]),
                                  "veh" if kb.role_is_veh[i] else "ped", str(kb.kind[i]),
                                  float(p_c[i]), float(p_f[i]),
                                  _outcome_name(data.outcome[g]) if ended[i] else None))
    return res, decisions


def _results(ro: Rollout, agent: str, model: str | None, strategy: str | None
             ) -> list[KeyframeResult]:
    p_c, p_f = ro.scores()
    outs = ro.outcomes()
    kb, ds = ro.kb, ro.data.dataset
    return [
        KeyframeResult(agent, model, strategy, str(kb.keyframe_id[i]),
                       str(ds.game_id[int(kb.game[i])]), int(kb.frame[i]),
                       "veh" if kb.role_is_veh[i] else "ped", str(kb.kind[i]),
                       float(p_c[i]), float(p_f[i]), outs[i])
        for i in range(len(kb))
    ]
