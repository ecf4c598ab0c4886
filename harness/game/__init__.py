"""The pedestrian-vehicle game (Supp. Note 1): configuration, initial conditions, physics,
scoring and coordination categories."""

from harness.game.conditions import (
    LEVELS,
    ORIENTATIONS,
    InitialConditions,
    factorial_condition,
    factorial_conditions,
    random_conditions,
)
from harness.game.config import DEFAULT_CONFIG, GameConfig, RoleParams, load_game_config
from harness.game.scoring import (
    CATEGORY_NAMES,
    OUTCOME_CODES,
    OUTCOME_NAMES,
    category_codes,
    category_names,
    role_scores,
    speed_change_cost,
)
from harness.game.sim import (
    ACC,
    ACTION_CODES,
    ACTION_NAMES,
    COLLISION,
    DEC,
    EDGE_TOL,
    HOLD,
    PED_FIRST,
    RUNNING,
    TIMEOUT,
    TTC_CAP,
    VEH_FIRST,
    BatchGame,
    BatchResult,
    simulate_actions,
    ttc,
)

__all__ = [
    "ACC", "ACTION_CODES", "ACTION_NAMES", "BatchGame", "BatchResult", "CATEGORY_NAMES",
    "COLLISION", "DEC", "DEFAULT_CONFIG", "EDGE_TOL", "GameConfig", "HOLD", "InitialConditions",
    "LEVELS", "ORIENTATIONS", "OUTCOME_CODES", "OUTCOME_NAMES", "PED_FIRST", "RUNNING",
    "RoleParams", "TIMEOUT", "VEH_FIRST", "category_codes", "category_names",
    "factorial_condition", "factorial_conditions", "load_game_config", "random_conditions",
    "TTC_CAP", "role_scores", "simulate_actions", "speed_change_cost", "ttc",
]
