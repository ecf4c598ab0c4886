"""The experimental protocol of Methods 4.1 and its synthetic replay.

32 groups of 3 participants (groups 1-8 M<30, 9-16 F<30, 17-24 M>=30, 25-32 F>=30, Table S6),
each with the rule-based robot as fourth player. A session is the full factorial
3 (pairing) x 2 (role) x 3 (position) x 3 (speed) x 2 (orientation) = 108 trials, each once, in
a random order per group. In a trial, the pair of the pairing level plays one human-human game
and the third member plays the robot (one human-robot game), so every participant plays 72
games against people and 36 against the robot. The robot's three types appear equally often:
within each group and (pairing, role) cell of 18 trials, 6 of each type, at random.

Role level 0: the pair's first member is the pedestrian, and the member facing the robot is
the pedestrian; level 1: both are the vehicle.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from harness.data.dataset import Dataset
from harness.game import DEFAULT_CONFIG, LEVELS, ORIENTATIONS, GameConfig
from harness.game.conditions import POSITION_TABLE, SPEED_TABLE
from harness.game.episode import Assignment, GameBatch, play_sync
from harness.population.participants import (
    DEFAULT_TRAITS,
    HumanProxyPlayers,
    TraitDistribution,
    Traits,
    draw_traits,
)
from harness.population.robot import (
    DEFAULT_ROBOT,
    ROBOT_TYPES,
    RobotParams,
    RobotPolicy,
    robot_player_id,
)
from harness.types import Choice

# 2: hitbox and destination edges exact (EDGE_TOL); 3: the robot compares both agents at their
# current speeds and ends deadlocks (docs/decisions.md)
GENERATOR_VERSION = "harness-population-3"
COHORTS: tuple[str, str, str, str] = ("M<30", "F<30", "M>=30", "F>=30")
PAIRINGS: tuple[tuple[int, int], ...] = ((1, 2), (1, 3), (2, 3))
N_GROUPS = 32


def participant_id(group: int, member: int) -> str:
    """The paper's participant code, e.g. ``H01-1`` (Supp. Note 2)."""
    return f"H{group:02d}-{member}"


def cohort_of_group(group: int, n_groups: int = N_GROUPS) -> str:
    """Age-gender cohort of a group: consecutive quarters of the groups (Table S6)."""
    per = max(n_groups // 4, 1)
    return COHORTS[min((group - 1) // per, 3)]


@dataclass(frozen=True)
class Schedule:
    """The trial schedule: one entry per (group, trial), (G * 108,) arrays.

    ``pair_a`` / ``pair_b`` are the members (1-3) of the human-human game (``pair_a`` is the
    pedestrian at role level 0), ``solo`` the member facing the robot, ``robot_type`` 0-2.
    """

    group: np.ndarray
    trial: np.ndarray
    pairing: np.ndarray
    role: np.ndarray
    position: np.ndarray
    speed: np.ndarray
    orientation: np.ndarray
    pair_a: np.ndarray
    pair_b: np.ndarray
    solo: np.ndarray
    robot_type: np.ndarray


def build_schedule(rng: np.random.Generator, n_groups: int = N_GROUPS) -> Schedule:
    """The factorial design of Methods 4.1 for ``n_groups`` groups, trial order random per group."""
    cells = np.array(list(itertools.product(range(3), range(2), range(3), range(3), range(2))))
    rows = []
    for g in range(1, n_groups + 1):
        order = rng.permutation(len(cells))
        c = cells[order]
        robot = np.empty(len(c), dtype=np.int64)
        for p in range(3):
            for r in range(2):
                m = np.flatnonzero((c[:, 0] == p) & (c[:, 1] == r))
                robot[m] = rng.permutation(np.repeat(np.arange(3), len(m) // 3))
        rows.append((np.full(len(c), g), np.arange(1, len(c) + 1), c, robot))
    group = np.concatenate([r[0] for r in rows])
    trial = np.concatenate([r[1] for r in rows])
    c = np.concatenate([r[2] for r in rows])
    robot = np.concatenate([r[3] for r in rows])
    pa = np.array([PAIRINGS[p][0] for p in c[:, 0]])
    pb = np.array([PAIRINGS[p][1] for p in c[:, 0]])
    solo = 6 - pa - pb
    return Schedule(group, trial, c[:, 0], c[:, 1], c[:, 2], c[:, 3], c[:, 4], pa, pb, solo,
                    robot)


@dataclass
class Population:
    """A synthetic population and its games.

    Attributes:
        human_human, human_robot: the two data sets (G * 108 games each).
        participants: participant ids (P,), ``H01-1`` ...
        cohorts: cohort label per participant (P,).
        traits: latent traits per participant.
        seed: the seed.
    """

    human_human: Dataset
    human_robot: Dataset
    participants: np.ndarray
    cohorts: np.ndarray
    traits: Traits
    seed: int | None


class _Participants:
    """Every human slot of a protocol batch: one :class:`HumanProxyPlayers` over all its games.

    The players of both slots of a game are stepped together (their noise is drawn as (2, N)
    arrays), so the synthetic data depend only on the seed; a slot the robot holds carries the
    member's traits too, and its actions are the robot's.
    """

    name = "participants"
    output = "action"
    interval = 1
    needs_outcomes = False

    def __init__(self, ped_traits: Traits, veh_traits: Traits, rng: np.random.Generator,
                 dist: TraitDistribution, config: GameConfig) -> None:
        self.ped_traits, self.veh_traits = ped_traits, veh_traits
        self.rng, self.dist, self.config = rng, dist, config

    def start(self, seats):
        self.seats = seats
        n = len(self.ped_traits)
        init = np.zeros((n, 4))
        init[seats.game] = seats.initial
        self.players = HumanProxyPlayers(self.ped_traits, self.veh_traits, init[:, 0],
                                         init[:, 1], init[:, 2], init[:, 3], self.rng,
                                         self.dist, self.config)
        self._state = np.zeros((n, 4))
        return self

    def act(self, obs) -> Choice:
        self._state[self.seats.game] = obs.state
        pa, va = self.players.act(obs.step, self._state)
        g = self.seats.game
        return Choice(np.where(self.seats.role_is_veh, va[g], pa[g]))


def play_games(ped_traits: Traits, veh_traits: Traits, ped_x0, veh_y0, ped_v0, veh_v0,
               rng: np.random.Generator, robot_role: np.ndarray | None = None,
               robot_type: np.ndarray | None = None, dist: TraitDistribution = DEFAULT_TRAITS,
               robot_params: RobotParams = DEFAULT_ROBOT, config: GameConfig = DEFAULT_CONFIG,
               progress: Callable[[int, int], None] | None = None):
    """Play N games in the episode loop (:func:`harness.game.episode.play`).

    Args:
        ped_traits, veh_traits: (N,) traits of the players in each slot.
        ped_x0, veh_y0, ped_v0, veh_v0: (N,) initial states.
        rng: noise generator.
        robot_role: (N,) int, -1 no robot, 0 robot is the pedestrian, 1 the vehicle.
        robot_type: (N,) robot type codes (where ``robot_role >= 0``).
        progress: called with (games finished, N) after every frame.

    Returns:
        ``(ped_actions, veh_actions, states, terminal_frame)``: (N, T) int8 actions per frame
        (the terminal frame's action included, never applied), (T, N, 4) states, (N,) ends.
    """
    n = len(ped_traits)
    batch = GameBatch.from_initial(ped_x0, veh_y0, ped_v0, veh_v0)
    if robot_role is None:
        robot_role = np.full(n, -1)
    robot_role = np.asarray(robot_role)
    games = np.arange(n)
    human_ped = robot_role != 0
    human_veh = robot_role != 1
    people = _Participants(ped_traits, veh_traits, rng, dist, config)
    seats = [Assignment(people, np.concatenate([games[human_ped], games[human_veh]]),
                        np.concatenate([np.zeros(int(human_ped.sum()), bool),
                                        np.ones(int(human_veh.sum()), bool)]))]
    types = np.asarray(robot_type) if robot_type is not None else np.ones(n, np.int64)
    for code, kind in enumerate(ROBOT_TYPES):
        sel = (robot_role >= 0) & (types == code)
        if sel.any():
            seats.append(Assignment(RobotPolicy(kind, config, robot_params), games[sel],
                                    robot_role[sel] == 1))

    def on_step(step: int, running: np.ndarray) -> None:
        if progress is not None:
            progress(int(np.count_nonzero(~running)), n)

    ep = play_sync(batch, seats, config=config, record=True, on_step=on_step)
    return (ep.ped_actions.astype(np.int8), ep.veh_actions.astype(np.int8),
            ep.states.transpose(1, 0, 2), ep.terminal_frame.copy())


def _to_dataset(ids, ped_x0, veh_y0, ped_v0, veh_v0, pa, va, states, term, meta, name,
                info) -> Dataset:
    n = len(ids)
    lens = term + 1
    rows = np.repeat(np.arange(n), lens)
    cols = np.arange(int(lens.sum())) - np.repeat(np.concatenate([[0], np.cumsum(lens)[:-1]]),
                                                  lens)
    recorded = {k: states[cols, rows, j] for j, k in
                enumerate(("ped_x", "ped_v", "veh_y", "veh_v"))}
    return Dataset(
        game_id=np.asarray(ids, dtype=object), ped_x0=np.asarray(ped_x0, float),
        veh_y0=np.asarray(veh_y0, float), ped_v0=np.asarray(ped_v0, float),
        veh_v0=np.asarray(veh_v0, float),
        offsets=np.concatenate([[0], np.cumsum(lens)]).astype(np.int64),
        ped_action=pa[rows, cols].astype(np.int8), veh_action=va[rows, cols].astype(np.int8),
        meta=meta, recorded=recorded, name=name, synthetic=True, info=info,
    )


def population_traits(seed: int | None = 0, n_groups: int = N_GROUPS,
                      dist: TraitDistribution = DEFAULT_TRAITS) -> tuple[np.ndarray, Traits]:
    """The participant ids and latent traits of the population :func:`generate_population`
    draws with this seed (the traits are its first draw), without playing any game."""
    traits = draw_traits(np.random.default_rng(seed), 3 * n_groups, dist)
    pids = np.array([participant_id(g, m) for g in range(1, n_groups + 1) for m in (1, 2, 3)],
                    dtype=object)
    return pids, traits


def _game_meta(sch: Schedule, n_groups: int, pos_lv: np.ndarray, spd_lv: np.ndarray,
               ped_player: np.ndarray, veh_player: np.ndarray, opponent: str,
               extra: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The games.csv metadata columns of one data set of the schedule (in this order)."""
    d = {
        "position_condition": pos_lv, "speed_condition": spd_lv,
        "orientation": np.array(ORIENTATIONS, dtype=object)[sch.orientation],
        "ped_player": ped_player, "veh_player": veh_player,
        "trial": sch.trial.astype(str).astype(object),
        "group": np.array([f"{g:02d}" for g in sch.group], dtype=object),
        "cohort": np.array([cohort_of_group(g, n_groups) for g in sch.group], dtype=object),
        "pairing": (sch.pairing + 1).astype(str).astype(object),
        "opponent": np.full(len(sch.group), opponent, dtype=object),
    }
    d.update(extra)
    return d


def generate_population(seed: int | None = 0, n_groups: int = N_GROUPS,
                        dist: TraitDistribution = DEFAULT_TRAITS,
                        robot_params: RobotParams = DEFAULT_ROBOT,
                        config: GameConfig = DEFAULT_CONFIG,
                        progress: Callable[[int, int], None] | None = None) -> Population:
    """Play the full protocol of Methods 4.1 with a synthetic population.

    Args:
        seed: seeds one ``numpy.random.Generator`` (traits, schedule, noise): same seed, same
            data.
        n_groups: groups of three (32 in the paper; fewer for quick runs).
        dist: trait distribution.
        robot_params: the robot's parameters.
        config: game constants.
        progress: called with (games finished, total games) while the games run.

    Returns:
        The :class:`Population` with the human-human and the human-robot data sets.
    """
    rng = np.random.default_rng(seed)
    n_p = 3 * n_groups
    traits = draw_traits(rng, n_p, dist)
    pids = np.array([participant_id(g, m) for g in range(1, n_groups + 1) for m in (1, 2, 3)],
                    dtype=object)
    cohorts = np.array([cohort_of_group(g, n_groups) for g in range(1, n_groups + 1)
                        for _ in range(3)], dtype=object)
    sch = build_schedule(rng, n_groups)
    m = len(sch.group)
    base = 3 * (sch.group - 1) - 1  # participant index = base + member
    pos_lv = np.array(LEVELS, dtype=object)[sch.position]
    spd_lv = np.array(LEVELS, dtype=object)[sch.speed]
    px0 = np.array([POSITION_TABLE[lv][0] for lv in pos_lv])
    vy0 = np.array([POSITION_TABLE[lv][1] for lv in pos_lv])
    pv0 = np.array([SPEED_TABLE[lv][0] for lv in spd_lv])
    vv0 = np.array([SPEED_TABLE[lv][1] for lv in spd_lv])
    # human-human: pair_a is the pedestrian at role level 0
    a_idx, b_idx = base + sch.pair_a, base + sch.pair_b
    hh_ped = np.where(sch.role == 0, a_idx, b_idx)
    hh_veh = np.where(sch.role == 0, b_idx, a_idx)
    solo = base + sch.solo
    # one batch: the m human-human games then the m human-robot games
    ped_idx = np.concatenate([hh_ped, solo])
    veh_idx = np.concatenate([hh_veh, solo])
    robot_role = np.concatenate([np.full(m, -1), np.where(sch.role == 0, 1, 0)])
    robot_type = np.concatenate([np.zeros(m, dtype=np.int64), sch.robot_type])
    x = [np.tile(a, 2) for a in (px0, vy0, pv0, vv0)]
    pa, va, states, term = play_games(traits.take(ped_idx), traits.take(veh_idx), *x, rng,
                                      robot_role, robot_type, dist, robot_params, config,
                                      progress)
    info = {"generator": GENERATOR_VERSION, "seed": seed, "n_groups": n_groups,
            "description": "synthetic human-proxy population (docs/population.md); "
                           "NOT the paper's data"}
    gtag = np.array([f"g{g:02d}-t{t:03d}" for g, t in zip(sch.group, sch.trial, strict=True)],
                    dtype=object)
    robot_names = np.array([robot_player_id(k) for k in ROBOT_TYPES], dtype=object)

    def meta(ped_player, veh_player, opponent, extra):
        return _game_meta(sch, n_groups, pos_lv, spd_lv, ped_player, veh_player, opponent,
                          extra)

    sl_hh, sl_hr = slice(0, m), slice(m, 2 * m)

    def part(sl, ids, mt, name, kind):
        return _to_dataset(ids, px0, vy0, pv0, vv0, pa[sl], va[sl], states[:, sl], term[sl],
                           mt, name, {**info, "games": kind})

    hh = part(sl_hh, gtag + "-hh", meta(pids[hh_ped], pids[hh_veh], "human", {}),
              f"synthetic human-human (seed {seed})", "human-human")
    robot_name = robot_names[sch.robot_type]
    hr_ped = np.where(sch.role == 0, pids[solo], robot_name)
    hr_veh = np.where(sch.role == 0, robot_name, pids[solo])
    hr = part(sl_hr, gtag + "-hr", meta(hr_ped, hr_veh, "robot",
                                        {"robot_type": np.array(ROBOT_TYPES,
                                                                dtype=object)[sch.robot_type]}),
              f"synthetic human-robot (seed {seed})", "human-robot")
    return Population(hh, hr, pids, cohorts, traits, seed)


__all__ = [
    "COHORTS", "GENERATOR_VERSION", "N_GROUPS", "PAIRINGS", "Population", "Schedule",
    "build_schedule", "cohort_of_group", "generate_population", "participant_id", "play_games",
    "population_traits",
]
