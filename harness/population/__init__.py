"""harness.population: the synthetic human-proxy population and the rule-based robot
(Supp. Note 1.5, Methods 4.1; docs/population.md)."""

from harness.population.participants import (
    DEFAULT_TRAITS,
    TRAIT_NAMES,
    HumanProxyPlayers,
    ProxyPolicy,
    TraitDistribution,
    Traits,
    draw_traits,
)
from harness.population.protocol import (
    COHORTS,
    GENERATOR_VERSION,
    Population,
    build_schedule,
    generate_population,
    participant_id,
    play_games,
    population_traits,
)
from harness.population.robot import (
    DEFAULT_ROBOT,
    ROBOT_TYPES,
    TARGET_SVO,
    RobotController,
    RobotParams,
    RobotPolicy,
    robot_player_id,
)

__all__ = [
    "COHORTS", "DEFAULT_ROBOT", "DEFAULT_TRAITS", "GENERATOR_VERSION", "HumanProxyPlayers",
    "Population", "ProxyPolicy", "ROBOT_TYPES", "RobotController", "RobotParams", "RobotPolicy",
    "TARGET_SVO", "TRAIT_NAMES", "TraitDistribution", "Traits", "build_schedule", "draw_traits",
    "generate_population", "participant_id", "play_games", "population_traits",
    "robot_player_id",
]
