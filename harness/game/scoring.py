"""Scores (eq. S1-S2, Table S4) and coordination categories C1-C7 (Results 2.3).

Functions accept numpy arrays (vectorised over games) or scalars.
"""

from __future__ import annotations

import numpy as np

from harness.game.config import DEFAULT_CONFIG, GameConfig

#: Outcome codes used by the simulators.
RUNNING, PED_FIRST, VEH_FIRST, COLLISION, TIMEOUT = -1, 0, 1, 2, 3
OUTCOME_NAMES: tuple[str, str, str, str] = ("ped_first", "veh_first", "collision", "timeout")
OUTCOME_CODES: dict[str, int] = {name: i for i, name in enumerate(OUTCOME_NAMES)}

CATEGORY_NAMES: tuple[str, ...] = ("C1", "C2", "C3", "C4", "C5", "C6", "C7")


def speed_change_cost(change_frames, config: GameConfig = DEFAULT_CONFIG):
    """C_change = min(k * (t_acc + t_dec), C_max) (eq. S2).

    Args:
        change_frames: number of frames whose action was accelerate or decelerate (every such
            frame counts, even when the speed sat at a limit; the terminal frame's action is
            never applied and is not counted).
    """
    t_change = np.asarray(change_frames, dtype=float) * config.dt
    return np.minimum(config.k * t_change, config.c_max)


def role_scores(outcome, ped_change_frames, veh_change_frames, config: GameConfig = DEFAULT_CONFIG):
    """Final scores of both players (eq. S1, Table S4).

    Non-collision: R = R_ini - C_change + 1(first) * R_first. Collision: the role's penalty
    (pedestrian -150, vehicle -100). A timeout scores like a non-collision game with no bonus.

    Returns:
        (ped_score, veh_score) as float arrays shaped like ``outcome``.
    """
    outcome = np.asarray(outcome)
    ped = config.r_ini - speed_change_cost(ped_change_frames, config)
    veh = config.r_ini - speed_change_cost(veh_change_frames, config)
    ped = ped + np.where(outcome == PED_FIRST, config.r_first, 0.0)
    veh = veh + np.where(outcome == VEH_FIRST, config.r_first, 0.0)
    ped = np.where(outcome == COLLISION, config.ped.collision_penalty, ped)
    veh = np.where(outcome == COLLISION, config.veh.collision_penalty, veh)
    return ped, veh


def category_codes(outcome, ped_score, veh_score, config: GameConfig = DEFAULT_CONFIG) -> np.ndarray:
    """Coordination category per game as an int 0..6 (C1..C7), -1 where undefined (timeout).

    Results 2.3: non-collision total scores span [R_ini + R_first - 2 C_max + ..., ...] =
    [50, 150]; the range is cut into three equal bands, highest first, and each band is split by
    who crossed first, the vehicle first (odd categories C1, C3, C5) then the pedestrian
    (C2, C4, C6). Collisions are C7. See docs/decisions.md.
    """
    outcome = np.asarray(outcome)
    total = np.asarray(ped_score, float) + np.asarray(veh_score, float)
    lo = 2 * config.r_ini - 2 * config.c_max + config.r_first  # 50
    hi = 2 * config.r_ini + config.r_first  # 150
    width = (hi - lo) / 3.0
    # band 0 = top third (C1-C2), 1 = middle, 2 = bottom. A total on a band edge (e.g. 40
    # change frames: 150 - 40 * 50/3 * 0.05 = 116.67) belongs to the lower band, as in
    # docs/decisions.md; the small tolerance makes that independent of float rounding (of how
    # the frames split between the players).
    band = np.clip(np.floor((hi - total) / width + 1e-9), 0, 2).astype(int)
    code = 2 * band + np.where(outcome == PED_FIRST, 1, 0)
    code = np.where(outcome == COLLISION, 6, code)
    return np.where((outcome == TIMEOUT) | (outcome == RUNNING), -1, code)


def category_names(codes) -> np.ndarray:
    """Map category codes (0..6, -1) to names ("C1".."C7", "none")."""
    names = np.array([*CATEGORY_NAMES, "none"])
    return names[np.asarray(codes)]
