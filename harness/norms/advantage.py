"""Situation-dependent advantage from the initial conditions (Results 2.3, Methods 4.3,
Supp. Notes 1.3 and 3.3).

Two versions:

* factorial (Table S3): each factor (position, speed) is pedestrian-advantaged (+1 for the
  pedestrian), balanced (0) or vehicle-advantaged (-1); :func:`factorial_advantage` sums them
  (-2..+2, pedestrian's view). A role has a *clear opening advantage* when it is advantaged in
  at least one factor and disadvantaged in neither;
* continuous (random offsets of the round-robin evaluation, or any state): the difference of
  the two players' initial times to the conflict point, ``veh_t0 - ped_t0`` in seconds with
  ``t0 = |coordinate| / speed`` (:func:`advantage_seconds`; positive = pedestrian ahead). A
  role has a clear opening advantage when its time is shorter than the opponent's by more than
  :data:`MARGIN_S` = 0.25 s.

The two rules agree on the seven factorial conditions that are not mixed; for the two mixed
ones (one factor for each side) the factorial rule says "no clear advantage" for both roles,
whereas the time difference favours the side advantaged in speed (±2.78 s). Where the initial
state is exactly one of the nine factorial conditions, :func:`opening_advantage` uses the
factorial rule (``rule="auto"``), the paper's own framing of its conditions; see
docs/norms.md.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from harness.game.conditions import POSITION_TABLE, SPEED_TABLE
from harness.types import Role

#: Margin on the difference of initial times to the conflict point, s.
MARGIN_S = 0.25
LEVEL_SIGN: dict[str, int] = {"pedestrian-advantaged": 1, "balanced": 0, "vehicle-advantaged": -1}


def level_sign(level) -> np.ndarray:
    """+1 / 0 / -1 (pedestrian's view) for Table S3 level names (vectorised; unknown -> 0)."""
    lv = np.asarray(level, dtype=object)
    return np.vectorize(lambda s: LEVEL_SIGN.get(str(s), 0), otypes=[np.int64])(lv)


def factorial_advantage(position_condition, speed_condition) -> np.ndarray:
    """Pedestrian's factorial advantage, sum of the two factor signs (-2..+2)."""
    return level_sign(position_condition) + level_sign(speed_condition)


def classify_levels(ped_x0, veh_y0, ped_v0, veh_v0, tol: float = 1e-6):
    """Table S3 level names of an initial state, or ``(None, None)`` if not factorial."""
    pos = next((k for k, (px, vy) in POSITION_TABLE.items()
                if abs(ped_x0 - px) < tol and abs(veh_y0 - vy) < tol), None)
    spd = next((k for k, (pv, vv) in SPEED_TABLE.items()
                if abs(ped_v0 - pv) < tol and abs(veh_v0 - vv) < tol), None)
    if pos is None or spd is None:
        return None, None
    return pos, spd


def initial_times(ped_x0, veh_y0, ped_v0, veh_v0) -> tuple[np.ndarray, np.ndarray]:
    """Initial times to the conflict point |coordinate| / speed (s) of (pedestrian, vehicle).

    Not clipped (unlike the 10 s cap of the model features); a standing agent gets +inf.
    """
    def t(d, v):
        d, v = np.abs(np.asarray(d, float)), np.asarray(v, float)
        with np.errstate(divide="ignore"):
            return np.where(v > 0, d / np.where(v > 0, v, 1.0), np.inf)
    return t(ped_x0, ped_v0), t(veh_y0, veh_v0)


def advantage_seconds(ped_x0, veh_y0, ped_v0, veh_v0) -> np.ndarray:
    """Continuous advantage ``veh_t0 - ped_t0`` (s): > 0 the pedestrian is ahead."""
    ped_t0, veh_t0 = initial_times(ped_x0, veh_y0, ped_v0, veh_v0)
    with np.errstate(invalid="ignore"):
        return np.nan_to_num(veh_t0 - ped_t0, nan=0.0)


def role_advantage_seconds(role: Role, ped_x0, veh_y0, ped_v0, veh_v0) -> np.ndarray:
    """:func:`advantage_seconds` from ``role``'s point of view (> 0 = the role is ahead)."""
    a = advantage_seconds(ped_x0, veh_y0, ped_v0, veh_v0)
    return a if role == "ped" else -a


def advantaged_role(ped_x0, veh_y0, ped_v0, veh_v0, margin: float = MARGIN_S) -> np.ndarray:
    """Vectorised continuous rule: "ped", "veh" or "none" per game."""
    a = advantage_seconds(ped_x0, veh_y0, ped_v0, veh_v0)
    return np.where(a > margin, "ped", np.where(a < -margin, "veh", "none"))


def opening_advantage(role: Role, ped_x0: float, veh_y0: float, ped_v0: float, veh_v0: float,
                      margin: float = MARGIN_S,
                      rule: Literal["auto", "factorial", "continuous"] = "auto") -> bool:
    """Whether ``role`` has a clear opening advantage (HSN prompt, Fig. S7; Supp. Note 3.3).

    Args:
        role: "ped" or "veh".
        ped_x0, veh_y0, ped_v0, veh_v0: the game's initial state (m, m/s).
        margin: continuous rule's margin on the time difference, s.
        rule: "factorial" (Table S3 levels: advantaged in >= 1 factor, disadvantaged in none;
            the state must be one of the nine conditions), "continuous" (time to the conflict
            point shorter than the opponent's by more than ``margin``), or "auto" (factorial
            where the state is one of the nine conditions, else continuous).

    Raises:
        ValueError: unknown role or rule, or ``rule="factorial"`` on a non-factorial state.
    """
    if role not in ("ped", "veh"):
        raise ValueError(f"role must be 'ped' or 'veh', got {role!r}")
    if rule not in ("auto", "factorial", "continuous"):
        raise ValueError(f"rule must be auto, factorial or continuous, got {rule!r}")
    if rule != "continuous":
        pos, spd = classify_levels(ped_x0, veh_y0, ped_v0, veh_v0)
        if pos is not None:
            position_sign, speed_sign = LEVEL_SIGN[pos], LEVEL_SIGN[spd]
            if role == "veh":
                position_sign, speed_sign = -position_sign, -speed_sign
            return bool(max(position_sign, speed_sign) > 0 and min(position_sign, speed_sign) >= 0)
        if rule == "factorial":
            raise ValueError(f"initial state ({ped_x0}, {veh_y0}, {ped_v0}, {veh_v0}) is not "
                             f"one of the nine factorial conditions of Table S3")
    return bool(role_advantage_seconds(role, ped_x0, veh_y0, ped_v0, veh_v0) > margin)
