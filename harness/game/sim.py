"""The pedestrian-vehicle game: kinematics, collision and termination (Supp. Note 1).

:class:`BatchGame` steps N games in lockstep with numpy (every loop of the harness runs on it,
through :mod:`harness.game.episode`), and :func:`simulate_actions` replays whole action
sequences for N games at once. A plain-Python single-game oracle in the tests
(tests/game/game_helpers.py) checks them frame by frame.

Rules (Supp. Note 1.2; docs/game.md, docs/decisions.md "Game"):

* actions are ``ACC = 1``, ``HOLD = 0``, ``DEC = -1``; the action of frame f is applied from f to
  f + 1: v <- clamp(v + a_acc dt) or clamp(v - a_dec dt), then p <- p + v dt, dt = 0.05 s;
* after each step the hitboxes of Table S1 are tested first: a collision is |ped_x| < 1.5 and
  |veh_y| < 3.0; otherwise the game ends when an agent reaches its destination (ped +2.5,
  veh +5.0). If both arrive in the same frame, the earlier arrival inside the frame,
  (destination - previous position) / speed, wins; an exact tie goes to the pedestrian;
* every applied accelerate/decelerate frame costs (eq. S2), whether or not the speed was at a
  limit; the terminal frame's action is never applied and costs nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.game.config import DEFAULT_CONFIG, GameConfig
from harness.game.scoring import (
    COLLISION,
    PED_FIRST,
    RUNNING,
    TIMEOUT,
    VEH_FIRST,
    role_scores,
)

ACC, HOLD, DEC = 1, 0, -1
#: Tolerance of the hitbox and destination edges, m (docs/decisions.md, "exact ties"):
#: positions on the grid of the factorial conditions (multiples of 0.00375 m) reach an edge
#: exactly, where float rounding (about 1e-14 m) would decide; within EDGE_TOL of an edge a
#: position counts as on it: touching hitboxes do not collide, reaching the line arrives.
EDGE_TOL = 1e-9
ACTION_NAMES: dict[int, str] = {ACC: "acc", HOLD: "hold", DEC: "dec"}
ACTION_CODES: dict[str, int] = {"acc": ACC, "hold": HOLD, "dec": DEC}


#: Cap of the estimated time to the intersection, s (Fig. S3; Supp. Note 6.1).
TTC_CAP = 10.0


def ttc(distance, speed, cap: float = TTC_CAP):
    """Estimated time to the intersection: distance / speed clipped to [0, cap] s (Fig. S3).

    A standing agent (speed 0) gets the cap.
    """
    distance = np.asarray(distance, float)
    speed = np.asarray(speed, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(speed > 0, distance / np.where(speed > 0, speed, 1.0), cap)
    return np.clip(t, 0.0, cap)


def _target_action(v, target):
    """Action that moves speed ``v`` toward ``target``: ACC, DEC or HOLD (where equal)."""
    v = np.asarray(v, float)
    target = np.asarray(target, float)
    return np.where(target > v, ACC, np.where(target < v, DEC, HOLD))


def _land_on_target(v_new, v_old, target, action):
    """Clip a tracked speed so it lands exactly on the target instead of overshooting."""
    target = np.asarray(target, float)
    tracked = np.isfinite(target)
    landed = np.where(action == ACC, np.minimum(v_new, target),
                      np.where(action == DEC, np.maximum(v_new, target), v_new))
    return np.where(tracked, landed, v_new)


class BatchGame:
    """N games stepped in lockstep with numpy; finished games stay frozen.

    All state arrays have shape (N,). ``outcome`` holds codes (``RUNNING = -1``,
    ``PED_FIRST = 0``, ``VEH_FIRST = 1``, ``COLLISION = 2``, ``TIMEOUT = 3``) and
    ``terminal_frame`` the frame at which each game ended (-1 while running).
    """

    def __init__(self, ped_x0, veh_y0, ped_v0, veh_v0, config: GameConfig = DEFAULT_CONFIG,
                 record: bool = False, frame0=0) -> None:
        """Start N games from the given states.

        Args:
            frame0: frame index of the given states in their games (scalar or (N,)), for games
                resumed mid-way (the open loop); only the timeout cap reads it.
        """
        self.config = config
        self.ped_x = np.array(ped_x0, dtype=float).reshape(-1)
        self.veh_y = np.array(veh_y0, dtype=float).reshape(-1)
        self.ped_v = np.array(ped_v0, dtype=float).reshape(-1)
        self.veh_v = np.array(veh_v0, dtype=float).reshape(-1)
        n = self.ped_x.shape[0]
        if not (self.veh_y.shape[0] == self.ped_v.shape[0] == self.veh_v.shape[0] == n):
            raise ValueError("initial-state arrays must have the same length")
        self.n = n
        self.frame = 0
        self.frame0 = np.broadcast_to(np.asarray(frame0, dtype=np.int64), (n,))
        self.last_actions: tuple[np.ndarray, np.ndarray] | None = None
        self.outcome = np.full(n, RUNNING, dtype=np.int8)
        self.terminal_frame = np.full(n, -1, dtype=np.int64)
        self.ped_change_frames = np.zeros(n, dtype=np.int64)
        self.veh_change_frames = np.zeros(n, dtype=np.int64)
        self.record = record
        self._hist: list[np.ndarray] = []
        if record:
            self._hist.append(self.state())

    @property
    def running(self) -> np.ndarray:
        """Boolean mask of games still running."""
        return self.outcome == RUNNING

    @property
    def done(self) -> bool:
        """Whether every game has ended."""
        return not self.running.any()

    def state(self) -> np.ndarray:
        """Current state, shape (N, 4): ped_x, ped_v, veh_y, veh_v."""
        return np.stack([self.ped_x, self.ped_v, self.veh_y, self.veh_v], axis=1)

    def step(self, ped_action, veh_action, ped_target=None, veh_target=None) -> None:
        """Apply one frame of actions (arrays of shape (N,) or scalars) to the running games.

        Args:
            ped_action, veh_action: action codes (ACC / HOLD / DEC).
            ped_target, veh_target: optional (N,) target speeds (m/s); where finite they
                replace the action with target tracking (open loop; docs/decisions.md "Target
                tracking"): the speed moves
                toward the target at the role's fixed acceleration or deceleration, landing
                exactly on it, then holds; such a frame counts as ACC / DEC while it moves.
        """
        c, ped, veh = self.config, self.config.ped, self.config.veh
        run = self.outcome == RUNNING
        pa = np.broadcast_to(np.asarray(ped_action), (self.n,))
        va = np.broadcast_to(np.asarray(veh_action), (self.n,))
        if ped_target is not None:
            pa = np.where(np.isfinite(ped_target), _target_action(self.ped_v, ped_target), pa)
        if veh_target is not None:
            va = np.where(np.isfinite(veh_target), _target_action(self.veh_v, veh_target), va)
        pa = np.where(run, pa, HOLD)
        va = np.where(run, va, HOLD)
        self.last_actions = (pa, va)
        self.ped_change_frames += pa != HOLD
        self.veh_change_frames += va != HOLD
        px, py = self.ped_x, self.veh_y
        pv = np.where(pa == ACC, np.minimum(self.ped_v + ped.a_acc * c.dt, ped.v_max),
                      np.where(pa == DEC, np.maximum(self.ped_v - ped.a_dec * c.dt, ped.v_min),
                               self.ped_v))
        vv = np.where(va == ACC, np.minimum(self.veh_v + veh.a_acc * c.dt, veh.v_max),
                      np.where(va == DEC, np.maximum(self.veh_v - veh.a_dec * c.dt, veh.v_min),
                               self.veh_v))
        if ped_target is not None:
            pv = _land_on_target(pv, self.ped_v, ped_target, pa)
        if veh_target is not None:
            vv = _land_on_target(vv, self.veh_v, veh_target, va)
        self.ped_v = np.where(run, pv, self.ped_v)
        self.veh_v = np.where(run, vv, self.veh_v)
        self.ped_x = np.where(run, px + self.ped_v * c.dt, px)
        self.veh_y = np.where(run, py + self.veh_v * c.dt, py)
        self.frame += 1
        coll = ((np.abs(self.ped_x) < c.collision_x - EDGE_TOL)
                & (np.abs(self.veh_y) < c.collision_y - EDGE_TOL))
        ped_in = self.ped_x >= ped.destination - EDGE_TOL
        veh_in = self.veh_y >= veh.destination - EDGE_TOL
        both = ped_in & veh_in
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            ped_t = (ped.destination - px) / self.ped_v  # s to arrive from the last position
            veh_t = (veh.destination - py) / self.veh_v
        new = np.full(self.n, RUNNING, dtype=np.int8)
        new = np.where(ped_in, PED_FIRST, new)
        new = np.where(veh_in, VEH_FIRST, new)
        new = np.where(both, np.where(ped_t <= veh_t + EDGE_TOL, PED_FIRST, VEH_FIRST), new)
        new = np.where(coll, COLLISION, new)
        timed_out = (self.frame0 + self.frame) >= c.max_frames
        new = np.where(timed_out & (new == RUNNING), TIMEOUT, new)
        ended = run & (new != RUNNING)
        self.outcome = np.where(ended, new, self.outcome).astype(np.int8)
        self.terminal_frame = np.where(ended, self.frame, self.terminal_frame)
        if self.record:
            self._hist.append(self.state())

    def trajectory(self) -> np.ndarray:
        """Recorded states, shape (frames + 1, N, 4); finished games repeat their last state."""
        if not self.record:
            raise RuntimeError("BatchGame(record=True) is needed for trajectory()")
        return np.stack(self._hist)

    def scores(self) -> tuple[np.ndarray, np.ndarray]:
        """(ped_score, veh_score) arrays (eq. S1); running games are scored as if timed out."""
        code = np.where(self.outcome == RUNNING, TIMEOUT, self.outcome)
        return role_scores(code, self.ped_change_frames, self.veh_change_frames, self.config)


@dataclass(frozen=True)
class BatchResult:
    """Result of :func:`simulate_actions` for N games.

    Attributes:
        states: (N, T + 1, 4) ped_x, ped_v, veh_y, veh_v per frame (frozen after the end).
        outcome: (N,) outcome codes (RUNNING if the actions ran out first).
        terminal_frame: (N,) frame index of the end, -1 if still running.
        ped_change_frames, veh_change_frames: (N,) counted acc/dec frames.
        ped_score, veh_score: (N,) scores (eq. S1; running games scored as timeout).
    """

    states: np.ndarray
    outcome: np.ndarray
    terminal_frame: np.ndarray
    ped_change_frames: np.ndarray
    veh_change_frames: np.ndarray
    ped_score: np.ndarray
    veh_score: np.ndarray


def simulate_actions(ped_x0, veh_y0, ped_v0, veh_v0, ped_actions, veh_actions,
                     config: GameConfig = DEFAULT_CONFIG, record: bool = True, *,
                     ped_targets=None, veh_targets=None) -> BatchResult:
    """Replay action sequences for N games in lockstep.

    Args:
        ped_x0, veh_y0, ped_v0, veh_v0: (N,) initial states.
        ped_actions, veh_actions: (N, T) int action codes; frames after a game's end are ignored.
        record: keep the (N, T + 1, 4) states (else ``states`` holds only the final state).
        ped_targets, veh_targets: optional (N, T) target speeds of a target-speed player (NaN
            where none): where finite the frame is tracked as :meth:`BatchGame.step` does,
            landing exactly on the target, so a closed-loop game of an LLM replays exactly.
    """
    pa = np.asarray(ped_actions)
    va = np.asarray(veh_actions)
    if pa.ndim != 2 or pa.shape != va.shape:
        raise ValueError("ped_actions and veh_actions must both have shape (N, T)")
    pt = None if ped_targets is None else np.asarray(ped_targets, float)
    vt = None if veh_targets is None else np.asarray(veh_targets, float)
    for t, what in ((pt, "ped_targets"), (vt, "veh_targets")):
        if t is not None and t.shape != pa.shape:
            raise ValueError(f"{what} must have the actions' shape {pa.shape}")
    g = BatchGame(ped_x0, veh_y0, ped_v0, veh_v0, config, record=record)
    for f in range(pa.shape[1]):
        if g.done:
            # keep the (N, T+1) shape: pad with frozen states
            if record:
                g._hist.append(g._hist[-1])
            continue
        g.step(pa[:, f], va[:, f], None if pt is None else pt[:, f],
               None if vt is None else vt[:, f])
    states = g.trajectory().transpose(1, 0, 2) if record else g.state()[:, None, :]
    ps, vs = g.scores()
    return BatchResult(states, g.outcome.copy(), g.terminal_frame.copy(),
                       g.ped_change_frames.copy(), g.veh_change_frames.copy(), ps, vs)


__all__ = [
    "ACC", "HOLD", "DEC", "ACTION_NAMES", "ACTION_CODES", "BatchGame", "BatchResult", "EDGE_TOL",
    "simulate_actions", "ttc", "COLLISION", "PED_FIRST", "VEH_FIRST", "TIMEOUT", "RUNNING",
]
