"""The robots' behaviour per type (Supp. Note 1.5) and the score people make against them
(Table S6), printed, not asserted (the targets are tested in tests/closedloop/test_robots.py).

    python benchmarks/robot_behaviour.py [--games 180] [--old]

For each robot type against ``hold``, each robot type and 8 synthetic participants, over the
nine Table S3 conditions and uniform conditions: the share of games whose one-time zone
decision is go / yield, collisions, who passes first, scores. Then the synthetic population
(seed 0) with these robots: people's mean score against the robot (Table S6: 38.7), per type.
``--old`` measures the rule of ``harness-population-2`` (docs/population.md). All opponents
are synthetic. About 15 s.
"""

from __future__ import annotations

import argparse

import numpy as np

PROXIES = ("H01-1", "H05-2", "H09-1", "H13-3", "H17-1", "H21-2", "H25-1", "H29-3")
OLD = {"margin": (-3.0, -0.6, 1.0), "comparison": "full", "restart_s": float("inf")}


def _row(b) -> str:
    return (f"| {b.robot} | {b.opponent} | {b.conditions} | {b.games} | {b.go:.1%} | "
            f"{b.yield_:.1%} | {b.collision:.1%} | {b.robot_first:.1%} | {b.robot_score:.1f} "
            f"| {b.opponent_score:.1f} |")


def behaviour_table(params, games: int) -> None:
    from harness.closedloop.robots import RobotBehaviour, robot_behaviour
    from harness.policies import resolve
    from harness.population.robot import ROBOT_TYPES, RobotPolicy

    print("| robot | opponent | conditions | games | go | yield | collisions | robot first "
          "| robot score | opp. score |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for cond in ("paper", "uniform"):
        for kind in ROBOT_TYPES:
            robot = RobotPolicy(kind, params=params)
            print(_row(robot_behaviour(robot, resolve("hold"), games, cond)))
            for other in ROBOT_TYPES:
                opp = None if other == kind else RobotPolicy(other, params=params)
                print(_row(robot_behaviour(robot, opp, games, cond)))
            bs = [robot_behaviour(robot, resolve("proxy:" + p), games // 4, cond, seed=i)
                  for i, p in enumerate(PROXIES)]
            n = sum(b.games for b in bs)
            mean = {k: sum(getattr(b, k) * b.games for b in bs) / n for k in
                    ("go", "yield_", "undecided", "collision", "timeout", "robot_first",
                     "robot_score", "opponent_score")}
            print(_row(RobotBehaviour(robot.name, f"{len(PROXIES)} proxies", cond, n, **mean)),
                  flush=True)


def table_s6(params) -> None:
    from harness.data.summary import game_table
    from harness.population import generate_population
    from harness.population.calibrate import population_stats
    from harness.population.robot import ROBOT_TYPES

    pop = generate_population(0, robot_params=params)
    hr = pop.human_robot
    st = population_stats(pop.human_human, hr)
    t = game_table(hr)
    kinds = np.asarray(hr.meta["robot_type"], object)
    robot_ped = np.array([str(p).startswith("robot") for p in hr.meta["ped_player"]])
    people = np.where(robot_ped, t.veh_score, t.ped_score)
    print(f"\nTable S6 (synthetic population, seed 0, {len(hr)} human-robot games): people's "
          f"mean score against the robot {st['score_vs_robot_mean']:.1f} (paper 38.7), s.d. "
          f"across participants {st['score_vs_robot_sd']:.1f}")
    for k in ROBOT_TYPES:
        m = kinds == k
        first = np.where(robot_ped[m], t.outcome[m] == "ped_first", t.outcome[m] == "veh_first")
        print(f"  against {k}: people score {people[m].mean():.1f}, collisions "
              f"{np.mean(t.outcome[m] == 'collision'):.1%}, robot first {np.mean(first):.1%}")


def main() -> None:
    from harness.population.robot import DEFAULT_ROBOT, RobotParams

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", type=int, default=180)
    ap.add_argument("--old", action="store_true", help="the harness-population-2 rule")
    args = ap.parse_args()
    params = RobotParams(**OLD) if args.old else DEFAULT_ROBOT
    print(params)
    behaviour_table(params, args.games)
    table_s6(params)


if __name__ == "__main__":
    main()
