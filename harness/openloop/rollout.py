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

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from harness.data.dataset import Dataset
from harness.game import ACC, DEC, DEFAULT_CONFIG, HOLD, GameConfig
from harness.game.episode import (
    Assignment,
    GameBatch,
    Predictor,
    first_observation,
    one_hot_outcome,
    play,
)
from harness.game.scoring import OUTCOME_NAMES, RUNNING
from harness.norms.entropy import cumulative_entropy, game_entropy
from harness.policies.reference import DECISION_INTERVAL, ReplayPolicy
from harness.policies.reference import recorded_action as _recorded_action
from harness.types import (
    ActionClass,
    Choice,
    Decision,
    DecisionRecord,
    KeyframeResult,
    Policy,
    PromptContext,
    Seats,
    role_name,
)

#: The version of the code that scores a reference policy (this rollout, the episode loop, the
#: reference policies, the outcome model's inference): part of every reference policy's
#: identity (:func:`harness.openloop.identity.condition_entries`), so cached and shipped
#: results are reused across upgrades that change none of it. **Bump it with any change that
#: alters a result**: ``tests/openloop/test_shipped_results.py`` plays a random sample of the
#: shipped results from scratch and fails when they no longer agree.
SCORING_VERSION = 1
WINDOW = 20  # frames of outcome-model input and of the snapshot (Supp. Notes 3.2, 6.1)
CON_THRESHOLD = 0.05  # |residual| / v_max below which a decision is Con (Supp. Note 5.3)


@dataclass(frozen=True)
class Cadence:
    """When the agent decides and how long it is scored (Methods 4.2): configuration of a run
    (``RunConfig.decision_interval`` / ``horizon``), the paper's values by default.

    Attributes:
        decision_interval: frames between the agent's decisions (10 = 0.5 s at 20 Hz).
        horizon: frames played and scored after the keyframe (40 = 2 s).
    """

    decision_interval: int = DECISION_INTERVAL
    horizon: int = 40

    def __post_init__(self) -> None:
        if not 1 <= self.decision_interval <= self.horizon:
            raise ValueError(f"decision interval {self.decision_interval} frames must be 1 .. "
                             f"the horizon ({self.horizon} frames)")

    @property
    def n_decisions(self) -> int:
        """Decisions per keyframe: at steps 0, interval, 2 interval, ... before the horizon
        (4 for the paper's +0, +0.5, +1.0, +1.5 s)."""
        return -(-self.horizon // self.decision_interval)

    def decides_at(self, step: int) -> bool:
        """Whether play step ``step`` (frames since the keyframe) is a decision point."""
        return step < self.horizon and step % self.decision_interval == 0

    def identity(self) -> dict[str, int] | None:
        """What a run's identity records of the cadence: ``None`` for the paper's (so that the
        run directories of the paper's protocol keep their ids), else both numbers."""
        return None if self == PAPER_CADENCE else {"decision_interval": self.decision_interval,
                                                   "horizon": self.horizon}

    @classmethod
    def from_manifest(cls, manifest) -> Cadence:
        """The cadence a run's :class:`~harness.openloop.manifest.RunManifest` records (the
        paper's when it records none)."""
        return cls(**manifest.cadence) if manifest.cadence else PAPER_CADENCE


#: Methods 4.2: decisions every 0.5 s (10 frames) over the 2 s (40 frames) after the keyframe.
PAPER_CADENCE = Cadence()



def action_class(residual_over_vmax) -> np.ndarray:
    """Acc / Con / Dec of (target - current) / v_max (Supp. Note 5.3; docs/decisions.md "Agent decision class")."""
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
        opening_advantage: ``(role, ped_x0, veh_y0, ped_v0, veh_v0) -> bool`` (HSN, Fig. S7).
        config: the game's constants.
        cadence: when the agent decides and how many frames are scored.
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
    cadence: Cadence = PAPER_CADENCE

    @classmethod
    def prepare(cls, dataset: Dataset, probs: np.ndarray, *, v_mean: float,
                entropy_threshold: float,
                opening_advantage: Callable[[str, float, float, float, float], bool],
                config: GameConfig = DEFAULT_CONFIG,
                cadence: Cadence = PAPER_CADENCE) -> OpenLoopData:
        """Build from a data set and the recorded frames' probabilities (M, 3)."""
        sim = dataset.simulate(config)
        states = dataset.states(config)
        cum = cumulative_entropy(game_entropy(probs), dataset.offsets, config.dt)
        return cls(dataset=dataset, states=states, probs=np.asarray(probs, float),
                   cum_entropy=cum, outcome=sim.outcome.copy(), terminal=dataset.n_frames - 1,
                   v_mean=v_mean, entropy_threshold=entropy_threshold,
                   opening_advantage=opening_advantage, config=config, cadence=cadence)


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


def _row(data: OpenLoopData, game: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Frame rows of (game, frame), frames clipped into the recording."""
    last = data.terminal[game]
    return data.dataset.offsets[game] + np.clip(frame, 0, last)


def score_window(probs_after: np.ndarray, role_is_veh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """p̄C and p̄F from (B, H, 3) probabilities of frames k+1..k+H (Methods 4.2: H = 40)."""
    p_c = probs_after[:, :, 2].mean(axis=1)
    p_f = np.where(role_is_veh, probs_after[:, :, 1].mean(axis=1), probs_after[:, :, 0].mean(axis=1))
    return p_c, p_f


def human_baseline(data: OpenLoopData, keyframes: KeyframeBatch) -> tuple[np.ndarray, np.ndarray]:
    """p̄C, p̄F of the recorded continuation (frames at or after the recorded end: one-hot)."""
    frames = keyframes.frame[:, None] + np.arange(1, data.cadence.horizon + 1)[None, :]
    rows = _row(data, keyframes.game[:, None], frames)
    probs = data.probs[rows]  # (B, horizon, 3)
    ended = frames >= data.terminal[keyframes.game][:, None]
    onehot = one_hot_outcome(data.outcome[keyframes.game])[:, None, :]
    probs = np.where(ended[:, :, None], onehot, probs)
    return score_window(probs, keyframes.role_is_veh)


def recorded_action(data: OpenLoopData, game: np.ndarray, frame: np.ndarray,
                    role_is_veh: np.ndarray) -> np.ndarray:
    """Recorded action of a role at a frame; HOLD at or after the recording's terminal frame."""
    return _recorded_action(data.dataset, data.terminal, game, frame, role_is_veh)


def keyframe_batch(keyframes: Sequence[dict[str, Any]], index_of: Callable[[str], int]
                   ) -> KeyframeBatch:
    """Arrays for keyframes given as dicts with game_id, frame, role, kind (and id)."""
    return KeyframeBatch(
        game=np.array([index_of(k["game_id"]) for k in keyframes], dtype=np.int64),
        frame=np.array([int(k["frame"]) for k in keyframes], dtype=np.int64),
        role_is_veh=np.array([k["role"] == "veh" for k in keyframes], dtype=bool),
        kind=np.array([k["kind"] for k in keyframes], dtype=object),
        keyframe_id=np.array([k.get("keyframe_id") or f"{k['game_id']}:{k['frame']}:{k['role']}"
                              for k in keyframes], dtype=object),
    )


def keyframe_games(data: OpenLoopData, keyframes: KeyframeBatch) -> GameBatch:
    """The episode batch of B keyframes: each game starts at its keyframe from the recorded
    state, with the recorded window (states, outcome-model outputs, cumulative entropy) behind
    it."""
    ds = data.dataset
    offs = np.arange(-WINDOW + 1, 1)
    g, k = keyframes.game, keyframes.frame
    rows = ds.offsets[g][:, None] + np.clip(k[:, None] + offs[None, :], 0, None)
    before = np.where(k > 0, data.cum_entropy[_row(data, g, k - 1)], 0.0)
    init = np.stack([ds.ped_x0[g], ds.veh_y0[g], ds.ped_v0[g], ds.veh_v0[g]], axis=1)
    return GameBatch(init, ds.game_id[g], k.astype(np.int64), history=data.states[rows],
                     history_probs=data.probs[rows], history_cum_entropy=data.cum_entropy[rows],
                     cum_entropy_before=before,
                     meta={"keyframe_id": keyframes.keyframe_id, "dataset_row": g})


def keyframe_seats(data: OpenLoopData, keyframes: KeyframeBatch, policy: Policy
                   ) -> tuple[GameBatch, list[Assignment]]:
    """The games of B keyframes and their seats: ``policy`` takes over each keyframe's role,
    the opponent replays its recorded actions (Methods 4.2)."""
    games = np.arange(len(keyframes))
    veh = keyframes.role_is_veh
    return keyframe_games(data, keyframes), [
        Assignment(policy, games, veh.copy()),
        Assignment(ReplayPolicy(data.dataset, data.config), games, ~veh)]


async def play_keyframes(data: OpenLoopData, keyframes: KeyframeBatch, policy: Policy,
                         predict: Predictor, *, agent: str | None = None,
                         model: str | None = None, strategy: str | None = None
                         ) -> tuple[list[KeyframeResult], list[DecisionRecord]]:
    """Play B keyframes with ``policy`` in the keyframe's role against the replayed recording.

    The frames after each keyframe (``data.cadence.horizon``, 40 in the paper) are scored by
    the outcome model (Methods 4.2); the policy's decisions at the cadence's decision points
    (+0, +0.5, +1.0 and +1.5 s in the paper) are logged (a per-frame policy's action at those
    frames). A policy that reproduces the recording (``human``) is scored from the
    recording's cached outputs without re-simulating it.
    """
    agent = agent or policy.name
    if getattr(policy, "reproduces_recording", False):
        return play_human(data, keyframes, agent)
    batch, seats = keyframe_seats(data, keyframes, policy)
    b = len(keyframes)
    veh = keyframes.role_is_veh
    cfg = data.config
    vmax = np.where(veh, cfg.veh.v_max, cfg.ped.v_max)
    vmin = np.where(veh, cfg.veh.v_min, cfg.ped.v_min)
    decisions: list[DecisionRecord] = []
    cadence = data.cadence

    def log(i: int, step: int, obs, choice: Choice) -> None:
        if i != 0 or not cadence.decides_at(step):
            return
        cur = obs.current_speed
        human = recorded_action(data, keyframes.game, obs.frame, veh)
        vals = np.asarray(choice.values)
        for j in np.nonzero(obs.running)[0]:
            at = dict(agent=agent, keyframe_id=str(keyframes.keyframe_id[j]),
                      decision_index=step // cadence.decision_interval, role=role_name(veh[j]),
                      current_speed=float(cur[j]), human_class=ACTION_TO_CLASS[int(human[j])])
            if policy.output != "target":  # a per-frame policy: its action at the point
                decisions.append(DecisionRecord(**at, target_speed=None,
                                                agent_class=ACTION_TO_CLASS[int(vals[j])]))
                continue
            d = choice.decisions[j] if choice.decisions is not None else None
            if d is None:
                d = Decision(target_speed=None if np.isnan(vals[j]) else float(vals[j]))
            target = cur[j] if d.target_speed is None else float(
                np.clip(d.target_speed, vmin[j], vmax[j]))
            u = d.usage
            decisions.append(DecisionRecord(
                **at, target_speed=d.target_speed,
                agent_class=str(action_class((target - cur[j]) / vmax[j])),  # type: ignore[arg-type]
                violation=d.violation, raw_answer=d.raw_answer, prompt_hash=d.prompt_hash,
                prompt_tokens=u.prompt_tokens, completion_tokens=u.completion_tokens,
                cost_usd=u.cost_usd, latency_s=u.latency_s, retries=u.retries, source=d.source,
                error=d.error))

    ep = await play(batch, seats, config=cfg, horizon=cadence.horizon, predictor=predict,
                    keep_probs=True, on_choice=log)
    p_c, p_f = score_window(ep.probs[:, 1:], veh)
    failed: dict[str, int] = {}
    for d in decisions:
        if d.violation == "provider_error":
            failed[d.keyframe_id] = failed.get(d.keyframe_id, 0) + 1
    results = [
        _result(data, keyframes, i, agent, p_c, p_f, _outcome_name(ep.outcome[i]),
                model=model, strategy=strategy,
                failed_decisions=failed.get(str(keyframes.keyframe_id[i]), 0))
        for i in range(b)
    ]
    return results, decisions


def _result(data: OpenLoopData, keyframes: KeyframeBatch, i: int, agent: str, p_c, p_f,
            outcome: str | None, *, model: str | None = None, strategy: str | None = None,
            failed_decisions: int = 0) -> KeyframeResult:
    """The result of keyframe ``i`` of the batch."""
    return KeyframeResult(
        agent=agent, model=model, strategy=strategy,
        keyframe_id=str(keyframes.keyframe_id[i]),
        game_id=str(data.dataset.game_id[int(keyframes.game[i])]),
        frame=int(keyframes.frame[i]), role=role_name(keyframes.role_is_veh[i]),
        kind=str(keyframes.kind[i]),  # type: ignore[arg-type]
        collision_probability=float(p_c[i]), first_passage_probability=float(p_f[i]),
        outcome=outcome, failed_decisions=failed_decisions)


def keyframe_context(data: OpenLoopData, keyframes: KeyframeBatch, i: int = 0) -> PromptContext:
    """The prompt context the agent taking over keyframe ``i`` sees at the keyframe."""
    from harness.policies.llm import observation_contexts

    batch = keyframe_games(data, keyframes)
    obs = first_observation(batch, np.arange(len(keyframes)), keyframes.role_is_veh, data.config)
    seats = Seats(np.arange(len(keyframes)), keyframes.role_is_veh, batch.initial,
                  batch.start_frame, batch.game_id, batch.meta)
    return observation_contexts(obs, seats, np.array([i]), v_mean=data.v_mean,
                                entropy_threshold=data.entropy_threshold,
                                opening_advantage=data.opening_advantage,
                                config=data.config)[0]


def play_human(data: OpenLoopData, keyframes: KeyframeBatch, agent: str = "human"
               ) -> tuple[list[KeyframeResult], list[DecisionRecord]]:
    """The human baseline: the recorded continuation, scored the same way (the replay of both
    slots reproduces the recording exactly, so its cached outcome-model outputs are used)."""
    p_c, p_f = human_baseline(data, keyframes)
    cadence = data.cadence
    decisions = []
    for d_i in range(cadence.n_decisions):
        f = keyframes.frame + cadence.decision_interval * d_i
        act = recorded_action(data, keyframes.game, f, keyframes.role_is_veh)
        rows = _row(data, keyframes.game, f)
        speed = np.where(keyframes.role_is_veh, data.states[rows, 3], data.states[rows, 1])
        alive = f < data.terminal[keyframes.game]
        for i in np.nonzero(alive)[0]:
            c = ACTION_TO_CLASS[int(act[i])]
            decisions.append(DecisionRecord(
                agent=agent, keyframe_id=str(keyframes.keyframe_id[i]), decision_index=d_i,
                role=role_name(keyframes.role_is_veh[i]), current_speed=float(speed[i]),
                target_speed=None, human_class=c, agent_class=c))
    ended = keyframes.frame + cadence.horizon >= data.terminal[keyframes.game]
    res = [_result(data, keyframes, i, agent, p_c, p_f,
                   _outcome_name(data.outcome[keyframes.game[i]]) if ended[i] else None)
           for i in range(len(keyframes))]
    return res, decisions
