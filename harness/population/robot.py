"""The rule-based robot opponent of the human-human experiment (Supp. Note 1.5).

Three types, ``aggressive`` / ``neutral`` / ``yielding``, with target SVO angles of 30 / 45 /
60 degrees. The robot plays at 20 Hz with the same discrete inputs as a person (accelerate,
hold, decelerate):

* **Outside the critical decision zone** it computes its own SVO angle (Methods 4.3, eq. 2-3;
  :mod:`harness.norms.svo`) and steers its speed so that the angle converges to the target.
  Eq. 2-3 give ``ln tan(theta) = alpha_o m_o - alpha_s m_s - (alpha_s v_s - v_mean)`` (``m`` the
  historical mean speed ``s / t``), so the speed that puts the angle on target now is
  ``v* = (v_mean + alpha_o m_o - alpha_s m_s - ln tan(theta*)) / alpha_s``; the robot
  accelerates when its speed is more than one acceleration step below ``v*``, decelerates when
  it is more than one step above, else holds.
* **The critical decision zone** (a choice documented in docs/population.md): an agent is in the
  zone when it has not yet cleared the conflict area (ped x < 1.5 m, veh y < 3.0 m) and its
  distance to the conflict point is at most ``zone_ped_m`` = 10 m (pedestrian) or
  ``zone_veh_m`` = 20 m (vehicle): two thirds of each role's initial distance, i.e. about 6.7 s
  away at the average initial speed. The first frame at which *both* agents are in the zone,
  the robot makes a one-time decision and keeps it to the end of the game: ``go`` (accelerate
  to ``v_max``, then hold) or ``yield`` (decelerate to a standstill, then hold).
* **The decision** (``harness-population-3``) compares the opponent's and the robot's own
  time to the conflict point, both at their current speeds (20 s for a standing agent): the
  robot goes when ``T_o - T_s > margin`` with ``margin`` = -3.0 s (aggressive: goes unless
  the opponent is far ahead), -1.79 s (neutral) and +1.0 s (yielding: yields unless it is
  clearly ahead). The comparison is symmetric, so two robots with a positive margin never
  both go. The neutral margin is fitted so that people score 38.7 against the robot on
  average (Table S6); the behaviour per type is in docs/population.md.
  ``comparison="full"`` (with the old margins) is the rule of ``harness-population-2``: the
  robot's own time under full acceleration.
* **A deadlock ends**: a robot that yielded ``restart_s`` = 2 s ago, standing in front of a
  standing opponent, goes if its own full-acceleration time is the shorter one (the
  pedestrian on a tie); ``zone_decision`` keeps the one-time zone decision.

:class:`RobotController` is vectorised over N games; :class:`RobotPolicy` seats it in the episode
loop (:mod:`harness.game.episode`) as the ``robot-<type>`` policies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.game import ACC, DEC, DEFAULT_CONFIG, HOLD, GameConfig
from harness.types import Choice, Observation, Seats

ROBOT_TYPES: tuple[str, str, str] = ("aggressive", "neutral", "yielding")
UNDECIDED, GO, YIELD = 0, 1, -1


def robot_player_id(kind: str) -> str:
    """Player id of a robot type as written in ``ped_player`` / ``veh_player``."""
    return f"robot-{kind}"


@dataclass(frozen=True)
class RobotParams:
    """Parameters of the rule-based robot (Supp. Note 1.5; choices in docs/population.md).

    Attributes:
        target_svo: target SVO angle per type, degrees.
        margin: decision margin per type (aggressive, neutral, yielding), s.
        zone_ped_m, zone_veh_m: extent of the critical decision zone before the conflict point,
            m (pedestrian, vehicle).
        time_cap_s: cap of the time to the conflict point (a standing agent), s.
        comparison: ``current`` (both agents at their current speeds) or ``full`` (the robot
            under full acceleration: ``harness-population-2``).
        restart_s: seconds after a yield decision from which a deadlock ends (``inf``: never).
        standing_mps: speed at or below which an agent counts as standing, m/s.
    """

    target_svo: tuple[float, float, float] = (30.0, 45.0, 60.0)  # aggressive, neutral, yielding
    margin: tuple[float, float, float] = (-3.0, -1.79, 1.0)
    zone_ped_m: float = 10.0
    zone_veh_m: float = 20.0
    time_cap_s: float = 20.0
    comparison: str = "current"
    restart_s: float = 2.0
    standing_mps: float = 0.05

    def __post_init__(self) -> None:
        if self.comparison not in ("current", "full"):
            raise ValueError(f"RobotParams.comparison {self.comparison!r}: expected 'current' "
                             "or 'full'")


DEFAULT_ROBOT = RobotParams()
#: Target SVO angle per type, degrees (Supp. Note 1.5).
TARGET_SVO: dict[str, float] = dict(zip(ROBOT_TYPES, DEFAULT_ROBOT.target_svo, strict=True))
#: Go/yield margin per type, s: go when T_opp - T_self > margin (both at current speeds).
DECISION_MARGIN: dict[str, float] = dict(zip(ROBOT_TYPES, DEFAULT_ROBOT.margin, strict=True))


def _kind_codes(kinds, n: int) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(kinds), (n,))
    if arr.dtype.kind in "iu":
        codes = arr.astype(np.int64)
        if ((codes < 0) | (codes > 2)).any():
            raise ValueError("robot type codes must be 0 (aggressive), 1 (neutral), 2 (yielding)")
        return codes.copy()
    out = np.empty(n, dtype=np.int64)
    for j, k in enumerate(ROBOT_TYPES):
        out[arr == k] = j
    bad = ~np.isin(arr, ROBOT_TYPES)
    if bad.any():
        raise ValueError(f"unknown robot type {arr[bad][0]!r}; expected one of "
                         f"{', '.join(ROBOT_TYPES)}")
    return out


def _role_is_veh(role, n: int) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(role), (n,))
    if arr.dtype.kind in "iub":
        return arr.astype(bool).copy()
    bad = ~np.isin(arr, ("ped", "veh"))
    if bad.any():
        raise ValueError(f"unknown role {arr[bad][0]!r}; expected 'ped' or 'veh'")
    return arr == "veh"


def _time_at_speed(distance, speed, cap: float) -> np.ndarray:
    """Time (s) to cover ``distance`` (m, >= 0 used) at constant ``speed``, capped at ``cap``
    (a standing agent takes ``cap``)."""
    d = np.maximum(np.asarray(distance, float), 0.0)
    v = np.asarray(speed, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(v > 1e-9, d / np.maximum(v, 1e-9), cap)
    return np.minimum(t, cap)


def time_to_point_full_acc(distance, speed, v_max, a_acc):
    """Time (s) to cover ``distance`` (m) accelerating at ``a_acc`` from ``speed`` up to ``v_max``.

    Vectorised; a non-positive distance gives 0.
    """
    d = np.maximum(np.asarray(distance, float), 0.0)
    v = np.asarray(speed, float)
    v_max = np.asarray(v_max, float)
    a = np.asarray(a_acc, float)
    t_up = np.maximum(v_max - v, 0.0) / a
    d_up = (v + v_max) / 2.0 * t_up
    t_short = (-v + np.sqrt(v * v + 2.0 * a * d)) / a
    t_long = t_up + (d - d_up) / v_max
    return np.where(d <= d_up, t_short, t_long)


class RobotController:
    """The rule-based robot for N games in lockstep (Supp. Note 1.5).

    Args:
        kinds: (N,) robot type names (``aggressive``/``neutral``/``yielding``) or codes 0/1/2,
            or one name for all games.
        role: the role the robot plays: ``"ped"``/``"veh"``, or an (N,) array of them
            (or of booleans, True = vehicle).
        ped_x0, veh_y0, ped_v0, veh_v0: (N,) initial states of the games (for the historical
            mean speeds of eq. 2).
        config: game constants.
        params: robot parameters.

    Attributes:
        decision: (N,) int8, 0 undecided, 1 go, -1 yield (kept to the end once taken, but for
            a deadlock's end).
        zone_decision: (N,) int8, the one-time zone decision itself.
        decision_frame_t: (N,) game time of the decision, s (nan while undecided).
    """

    def __init__(self, kinds, role, ped_x0, veh_y0, ped_v0, veh_v0,
                 config: GameConfig = DEFAULT_CONFIG, params: RobotParams = DEFAULT_ROBOT):
        self.ped_x0 = np.array(ped_x0, float).reshape(-1)
        n = self.ped_x0.shape[0]
        self.n = n
        self.veh_y0 = np.broadcast_to(np.asarray(veh_y0, float), (n,)).copy()
        self.ped_v0 = np.broadcast_to(np.asarray(ped_v0, float), (n,)).copy()
        self.veh_v0 = np.broadcast_to(np.asarray(veh_v0, float), (n,)).copy()
        self.kind = _kind_codes(kinds, n)
        self.is_veh = _role_is_veh(role, n)
        self.config = config
        self.params = params
        self.decision = np.zeros(n, dtype=np.int8)
        self.zone_decision = np.zeros(n, dtype=np.int8)
        self.decision_t = np.full(n, np.nan)
        self._log_tan = np.log(np.tan(np.radians(np.asarray(params.target_svo, float))))
        self._margin = np.asarray(params.margin, float)

    def reset(self) -> None:
        """Forget the zone decisions (a new set of games with the same initial states)."""
        self.decision[:] = UNDECIDED
        self.zone_decision[:] = UNDECIDED
        self.decision_t[:] = np.nan

    def _split(self, state, role):
        st = np.asarray(state, float).reshape(-1, 4)
        if st.shape[0] != self.n:
            raise ValueError(f"state has {st.shape[0]} games, the controller {self.n}")
        is_veh = self.is_veh if role is None else _role_is_veh(role, self.n)
        return st[:, 0], st[:, 1], st[:, 2], st[:, 3], is_veh

    def target_speed(self, state, t: float | np.ndarray, role=None) -> np.ndarray:
        """The robot's target speed (m/s) per game; updates the zone decisions.

        Args:
            state: (N, 4) ``ped_x, ped_v, veh_y, veh_v`` (m, m/s) of the current frame.
            t: game time of the frame, s (scalar or (N,)).
            role: overrides the constructor's role for this call.
        """
        c, pp, vp = self.config, self.config.ped, self.config.veh
        px, pv, vy, vv, is_veh = self._split(state, role)
        t = np.broadcast_to(np.asarray(t, float), (self.n,))
        # own / opponent path coordinates and speeds
        s_pos = np.where(is_veh, vy, px)
        s_v = np.where(is_veh, vv, pv)
        o_pos = np.where(is_veh, px, vy)
        o_v = np.where(is_veh, pv, vv)
        s_x0 = np.where(is_veh, self.veh_y0, self.ped_x0)
        o_x0 = np.where(is_veh, self.ped_x0, self.veh_y0)
        s_v0 = np.where(is_veh, self.veh_v0, self.ped_v0)
        o_v0 = np.where(is_veh, self.ped_v0, self.veh_v0)
        a_s = np.where(is_veh, vp.svo_alpha, pp.svo_alpha)
        a_o = np.where(is_veh, pp.svo_alpha, vp.svo_alpha)
        v_max = np.where(is_veh, vp.v_max, pp.v_max)
        v_min = np.where(is_veh, vp.v_min, pp.v_min)
        a_acc = np.where(is_veh, vp.a_acc, pp.a_acc)
        # clearing the conflict area: past the other's half hitbox sum along own path
        s_clear = np.where(is_veh, c.collision_y, c.collision_x)
        o_clear = np.where(is_veh, c.collision_x, c.collision_y)
        s_zone = np.where(is_veh, self.params.zone_veh_m, self.params.zone_ped_m)
        o_zone = np.where(is_veh, self.params.zone_ped_m, self.params.zone_veh_m)

        # --- zone decision (one-time) ---
        s_in = (-s_pos <= s_zone) & (s_pos < s_clear)
        o_in = (-o_pos <= o_zone) & (o_pos < o_clear)
        new = (self.decision == UNDECIDED) & s_in & o_in
        if new.any():
            t_o = _time_at_speed(-o_pos, o_v, self.params.time_cap_s)
            if self.params.comparison == "current":
                t_s = _time_at_speed(-s_pos, s_v, self.params.time_cap_s)
            else:  # "full": the harness-population-2 rule
                t_s = time_to_point_full_acc(-s_pos, s_v, v_max, a_acc)
            go = (t_o - t_s) > self._margin[self.kind]
            self.decision = np.where(new, np.where(go, GO, YIELD), self.decision).astype(np.int8)
            self.decision_t = np.where(new, t, self.decision_t)
            self.zone_decision = np.where(new, self.decision, self.zone_decision).astype(np.int8)
        self._restart(t, s_pos, s_v, o_pos, o_v, v_max, a_acc, is_veh)

        # --- SVO tracking outside the zone (eq. 2-3 solved for the own speed) ---
        with np.errstate(divide="ignore", invalid="ignore"):
            m_s = np.where(t > 0, (s_pos - s_x0) / np.where(t > 0, t, 1.0), s_v0)
            m_o = np.where(t > 0, (o_pos - o_x0) / np.where(t > 0, t, 1.0), o_v0)
        v_svo = (c.svo_v_mean + a_o * m_o - a_s * m_s - self._log_tan[self.kind]) / a_s
        v_svo = np.clip(v_svo, v_min, v_max)
        return np.where(self.decision == GO, v_max,
                        np.where(self.decision == YIELD, v_min, v_svo))

    def _restart(self, t, s_pos, s_v, o_pos, o_v, v_max, a_acc, is_veh) -> None:
        """A deadlock ends: a robot that yielded ``restart_s`` ago, standing in front of a
        standing opponent, goes if its own full-acceleration time to the conflict point is
        the shorter one (the pedestrian on a tie), so two robots never restart together."""
        p = self.params
        if not np.isfinite(p.restart_s):
            return
        stuck = ((self.decision == YIELD) & (t - self.decision_t >= p.restart_s)
                 & (s_v <= p.standing_mps) & (o_v <= p.standing_mps))
        if not stuck.any():
            return
        c = self.config
        o_vmax = np.where(is_veh, c.ped.v_max, c.veh.v_max)
        o_acc = np.where(is_veh, c.ped.a_acc, c.veh.a_acc)
        t_s = time_to_point_full_acc(-s_pos, s_v, v_max, a_acc)
        t_o = time_to_point_full_acc(-o_pos, o_v, o_vmax, o_acc)
        first = (t_s < t_o) | ((t_s == t_o) & ~is_veh)
        self.decision = np.where(stuck & first, GO, self.decision).astype(np.int8)

    def act(self, state, t: float | np.ndarray, role=None) -> np.ndarray:
        """Actions (int8 ACC 1 / HOLD 0 / DEC -1) per game for the current frame.

        Args:
            state: (N, 4) ``ped_x, ped_v, veh_y, veh_v`` of the current frame.
            t: game time, s.
            role: overrides the constructor's role for this call.
        """
        target = self.target_speed(state, t, role)
        px, pv, vy, vv, is_veh = self._split(state, role)
        pp, vp, dt = self.config.ped, self.config.veh, self.config.dt
        v = np.where(is_veh, vv, pv)
        step_up = np.where(is_veh, vp.a_acc, pp.a_acc) * dt
        step_dn = np.where(is_veh, vp.a_dec, pp.a_dec) * dt
        v_max = np.where(is_veh, vp.v_max, pp.v_max)
        v_min = np.where(is_veh, vp.v_min, pp.v_min)
        decided = self.decision != UNDECIDED
        # decided: press until the limit is reached; SVO tracking: one-step dead band
        acc = np.where(decided, (self.decision == GO) & (v < v_max - 1e-9), target > v + step_up)
        dec = np.where(decided, (self.decision == YIELD) & (v > v_min + 1e-9),
                       target < v - step_dn)
        return np.where(acc, ACC, np.where(dec, DEC, HOLD)).astype(np.int8)


class RobotPolicy:
    """The rule-based robot as a :class:`~harness.types.Policy` (per-frame actions).

    A fresh robot takes over each slot: its zone decision starts undecided, and its SVO tracking
    uses the game's initial state and the game time (docs/decisions.md).

    Args:
        kind: ``aggressive``, ``neutral`` or ``yielding``.
        config: game constants.
        params: robot parameters.
    """

    output = "action"
    interval = 1
    needs_outcomes = False

    def __init__(self, kind: str, config: GameConfig = DEFAULT_CONFIG,
                 params: RobotParams = DEFAULT_ROBOT) -> None:
        if kind not in ROBOT_TYPES:
            raise ValueError(f"unknown robot type {kind!r}; expected one of "
                             f"{', '.join(ROBOT_TYPES)}")
        self.kind = kind
        self.name = robot_player_id(kind)
        self.config = config
        self.params = params

    def start(self, seats: Seats) -> _RobotPlayer:
        """A robot per slot."""
        i = seats.initial
        ctrl = RobotController(self.kind, seats.role_is_veh, i[:, 0], i[:, 1], i[:, 2], i[:, 3],
                               self.config, self.params)
        return _RobotPlayer(ctrl, self.config.dt)


class _RobotPlayer:
    def __init__(self, ctrl: RobotController, dt: float) -> None:
        self.ctrl, self.dt = ctrl, dt

    def act(self, obs: Observation) -> Choice:
        return Choice(self.ctrl.act(obs.state, obs.frame * self.dt))


__all__ = [
    "DECISION_MARGIN", "DEFAULT_ROBOT", "GO", "ROBOT_TYPES", "RobotController", "RobotParams",
    "RobotPolicy", "TARGET_SVO", "UNDECIDED", "YIELD", "robot_player_id",
    "time_to_point_full_acc",
]
