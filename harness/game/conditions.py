"""Initial conditions (Supp. Note 1.3, Table S3).

Position and speed each take three levels. Relative to ``balanced``, ``pedestrian-advantaged``
moves the pedestrian 1.0 m forward and the vehicle 2.0 m back (position), or gives the pedestrian
+0.3 m/s and the vehicle -0.6 m/s (speed); ``vehicle-advantaged`` does the opposite. The
round-robin evaluation instead draws continuous offsets: P_off,ped ~ U[-1.5, 1.5] m,
P_off,veh = -alpha * P_off,ped; V_off,ped ~ U[-0.45, 0.45] m/s, V_off,veh = -alpha * V_off,ped,
alpha = 2. Scenario orientation (horizontal / vertical) is a recorded factor only: it changes
nothing in the physics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from harness.game.config import DEFAULT_CONFIG, GameConfig

Level = Literal["pedestrian-advantaged", "balanced", "vehicle-advantaged"]
LEVELS: tuple[Level, Level, Level] = ("pedestrian-advantaged", "balanced", "vehicle-advantaged")
ORIENTATIONS: tuple[str, str] = ("horizontal", "vertical")
ALPHA = 2.0  # vehicle scale factor (Table S2)

#: Table S3, initial position (m): level -> (ped_x0, veh_y0).
POSITION_TABLE: dict[str, tuple[float, float]] = {
    "pedestrian-advantaged": (-14.0, -32.0),
    "balanced": (-15.0, -30.0),
    "vehicle-advantaged": (-16.0, -28.0),
}
#: Table S3, initial speed (m/s): level -> (ped_v0, veh_v0).
SPEED_TABLE: dict[str, tuple[float, float]] = {
    "pedestrian-advantaged": (1.8, 2.4),
    "balanced": (1.5, 3.0),
    "vehicle-advantaged": (1.2, 3.6),
}

#: Offset ranges of the round-robin evaluation (Supp. Note 1.3).
POSITION_OFFSET_RANGE = 1.5  # m, pedestrian
SPEED_OFFSET_RANGE = 0.45  # m/s, pedestrian


@dataclass(frozen=True, slots=True)
class InitialConditions:
    """A game's initial state on the 1-D path coordinates (m, m/s)."""

    ped_x0: float
    veh_y0: float
    ped_v0: float
    veh_v0: float
    position_condition: str | None = None
    speed_condition: str | None = None


def _check_level(level: str) -> Level:
    if level not in LEVELS:
        raise ValueError(f"unknown level {level!r}; expected one of {', '.join(LEVELS)}")
    return level  # type: ignore[return-value]


def factorial_condition(position: str, speed: str) -> InitialConditions:
    """One of the nine factorial initial conditions of Table S3.

    Args:
        position: position level name.
        speed: speed level name.
    """
    px, vy = POSITION_TABLE[_check_level(position)]
    pv, vv = SPEED_TABLE[_check_level(speed)]
    return InitialConditions(px, vy, pv, vv, position, speed)


def factorial_conditions() -> list[InitialConditions]:
    """All nine combinations of Table S3, position-major."""
    return [factorial_condition(p, s) for p in LEVELS for s in LEVELS]


def random_conditions(
    rng: np.random.Generator, n: int, config: GameConfig = DEFAULT_CONFIG
) -> dict[str, np.ndarray]:
    """Continuous random initial conditions of the round-robin evaluation (Supp. Note 1.3).

    Returns:
        Arrays of shape (n,): ``ped_x0, veh_y0, ped_v0, veh_v0`` and the offsets
        ``pos_offset`` (pedestrian, m) and ``speed_offset`` (pedestrian, m/s).
    """
    p_off = rng.uniform(-POSITION_OFFSET_RANGE, POSITION_OFFSET_RANGE, n)
    v_off = rng.uniform(-SPEED_OFFSET_RANGE, SPEED_OFFSET_RANGE, n)
    return {
        "ped_x0": config.ped.start + p_off,
        "veh_y0": config.veh.start - ALPHA * p_off,
        "ped_v0": config.ped.v0 + v_off,
        "veh_v0": config.veh.v0 - ALPHA * v_off,
        "pos_offset": p_off,
        "speed_offset": v_off,
    }
