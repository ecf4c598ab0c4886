"""Social Value Orientation angles (Methods 4.3, eq. 2-3), vectorised.

For a player s facing o at game time t:

    r_s = exp(alpha_s * s_s / t) * exp(alpha_s * v_s - v_mean)
    r_o = exp(alpha_o * s_o / t)
    theta = atan(r_o / r_s)            (degrees, in [0, 90])

``s`` is the distance travelled since the start, ``s / t`` the historical mean speed (the initial
speed at t = 0), ``alpha`` 2 for the pedestrian and 1 for the vehicle, ``v_mean`` the data set's
mean of alpha * v (3.0 m/s by default: alpha * v0 for both roles). Computed through the log-ratio
so that extreme states cannot overflow. Because atan(e^x) + atan(e^-x) = 90 degrees, the sum of the
two players' angles leaves 90 only through the speed-deviation terms.
"""

from __future__ import annotations

import numpy as np

from harness.game import DEFAULT_CONFIG, GameConfig


def mean_speed_so_far(travelled, t, v0):
    """Historical mean speed s / t (m/s); the initial speed where t == 0."""
    travelled = np.asarray(travelled, float)
    t = np.asarray(t, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(t > 0, travelled / np.where(t > 0, t, 1.0), np.asarray(v0, float))


def svo_angle(self_mean_speed, self_speed, other_mean_speed, alpha_self: float,
              alpha_other: float, v_mean: float = DEFAULT_CONFIG.svo_v_mean):
    """SVO angle in degrees of one player (eq. 2-3).

    Args:
        self_mean_speed: s_s / t of the player, m/s.
        self_speed: v_s, the player's current speed, m/s.
        other_mean_speed: s_o / t of the opponent, m/s.
        alpha_self, alpha_other: scaling coefficients (pedestrian 2, vehicle 1).
        v_mean: mean of alpha * v over the data set, m/s.
    """
    log_ro = alpha_other * np.asarray(other_mean_speed, float)
    log_rs = alpha_self * np.asarray(self_mean_speed, float) + (
        alpha_self * np.asarray(self_speed, float) - v_mean
    )
    return np.degrees(np.arctan(np.exp(np.clip(log_ro - log_rs, -700.0, 700.0))))


def svo_angles(ped_x, ped_v, veh_y, veh_v, t, ped_x0, veh_y0, ped_v0, veh_v0,
               config: GameConfig = DEFAULT_CONFIG, v_mean: float | None = None):
    """Both players' SVO angles and their sum, degrees, for arrays of frames.

    All arguments broadcast together (e.g. per-frame arrays with per-frame copies of the game's
    initial state). Returns ``(svo_ped, svo_veh, svo_sum)``.
    """
    vm = config.svo_v_mean if v_mean is None else v_mean
    ap, av = config.ped.svo_alpha, config.veh.svo_alpha
    mp = mean_speed_so_far(np.asarray(ped_x, float) - ped_x0, t, ped_v0)
    mv = mean_speed_so_far(np.asarray(veh_y, float) - veh_y0, t, veh_v0)
    svo_ped = svo_angle(mp, ped_v, mv, ap, av, vm)
    svo_veh = svo_angle(mv, veh_v, mp, av, ap, vm)
    return svo_ped, svo_veh, svo_ped + svo_veh
