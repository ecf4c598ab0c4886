"""Round robin of the four imitation students with the robots and ``hold`` (Results 2.4,
Fig. 4b-c; Methods 4.4 "Inter-model pairwise evaluation"), on the shipped students, which are
trained on SYNTHETIC data.

    python benchmarks/student_tournament.py [--games 1000] [--seed 0] [--threads 2]
                                            [--json OUT.json]

Every ordered pair (pedestrian policy, vehicle policy), a policy against itself included,
plays the same ``--games`` games from uniform initial conditions (Supp. Note 1.3,
:func:`harness.game.random_conditions`) with :func:`harness.game.episode.play_sync`. Per policy:
the mean self-score and mean total score over every seat it held (a self-play game counts once
per seat), the pairwise matrix of mean (pedestrian, vehicle) scores, and Welch's t-tests of H1-2
against H1-4, H1-6 and Hum. (the paper: "H1-2 even underperformed H1-4, H1-6 and Hum.").
This is not the integrator's ``harness tournament``: a short script for the figure.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

POLICIES = ("student:hum", "student:h1-2", "student:h1-4", "student:h1-6", "robot-aggressive",
            "robot-neutral", "robot-yielding", "hold")
LABEL = {"student:hum": "Hum.", "student:h1-2": "H1-2", "student:h1-4": "H1-4",
         "student:h1-6": "H1-6"}


def round_robin(names=POLICIES, games: int = 1000, seed: int = 0) -> dict:
    """Play every ordered pair; returns per-pair arrays and per-policy seat scores."""
    from harness.game import random_conditions
    from harness.game.episode import GameBatch, pairing, play_sync
    from harness.game.scoring import COLLISION
    from harness.policies import resolve

    pols = {n: resolve(n) for n in names}
    c = random_conditions(np.random.default_rng(seed), games)
    batch = GameBatch.from_initial(c["ped_x0"], c["veh_y0"], c["ped_v0"], c["veh_v0"])
    seats: dict[str, dict[str, list[np.ndarray]]] = {n: {"self": [], "total": []} for n in names}
    pairs = {}
    for p in names:
        for v in names:
            ep = play_sync(batch, pairing(pols[p], pols[v], games, seed=seed))
            ps, vs = np.asarray(ep.ped_score, float), np.asarray(ep.veh_score, float)
            pairs[(p, v)] = {"ped": float(ps.mean()), "veh": float(vs.mean()),
                             "collision": float((ep.outcome == COLLISION).mean()),
                             "timeout": float((ep.outcome == 3).mean())}
            seats[p]["self"].append(ps)
            seats[p]["total"].append(ps + vs)
            seats[v]["self"].append(vs)
            seats[v]["total"].append(ps + vs)
    return {"pairs": pairs, "seats": {n: {k: np.concatenate(v) for k, v in d.items()}
                                      for n, d in seats.items()}}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--games", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    import torch
    from scipy.stats import ttest_ind

    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    rr = round_robin(POLICIES, args.games, args.seed)
    wall = time.perf_counter() - t0
    seats = rr["seats"]
    print("SYNTHETIC DATA: the students are trained on the synthetic human-proxy population, "
          "not on the paper's recordings.")
    print(f"{len(POLICIES) ** 2} ordered pairs x {args.games} games (seed {args.seed}), "
          f"{wall:.0f} s\n")
    order = sorted(POLICIES, key=lambda n: -seats[n]["total"].mean())
    print("| policy | mean self-score | mean total score | seats |")
    print("|---|---|---|---|")
    for n in order:
        s = seats[n]
        print(f"| {LABEL.get(n, n)} | {s['self'].mean():.1f} | {s['total'].mean():.1f} | "
              f"{s['self'].size} |")
    print("\nPairwise mean scores, pedestrian / vehicle (rows: pedestrian policy):\n")
    print("| ped \\ veh | " + " | ".join(LABEL.get(v, v) for v in POLICIES) + " |")
    print("|---|" + "---|" * len(POLICIES))
    for p in POLICIES:
        cells = [f"{rr['pairs'][(p, v)]['ped']:.0f} / {rr['pairs'][(p, v)]['veh']:.0f}"
                 for v in POLICIES]
        print(f"| {LABEL.get(p, p)} | " + " | ".join(cells) + " |")
    groups = {"the students": [n for n in POLICIES if n.startswith("student:")],
              "the robots": [n for n in POLICIES if n.startswith("robot-")], "hold": ["hold"]}
    print("\nThe students by opponent group, mean self-score / mean total score:\n")
    print("| student | " + " | ".join(f"vs {g}" for g in groups) + " |")
    print("|---|" + "---|" * len(groups))
    for n in groups["the students"]:
        cells = []
        for opps in groups.values():
            own = [rr["pairs"][(n, o)]["ped"] for o in opps] + \
                [rr["pairs"][(o, n)]["veh"] for o in opps]
            tot = [rr["pairs"][(n, o)]["ped"] + rr["pairs"][(n, o)]["veh"] for o in opps] + \
                [rr["pairs"][(o, n)]["ped"] + rr["pairs"][(o, n)]["veh"] for o in opps]
            cells.append(f"{np.mean(own):.1f} / {np.mean(tot):.1f}")
        print(f"| {LABEL[n]} | " + " | ".join(cells) + " |")
    print("\nCollision rate of each pair (rows: pedestrian policy):\n")
    print("| ped \\ veh | " + " | ".join(LABEL.get(v, v) for v in POLICIES) + " |")
    print("|---|" + "---|" * len(POLICIES))
    for p in POLICIES:
        cells = [f"{rr['pairs'][(p, v)]['collision']:.2f}" for v in POLICIES]
        print(f"| {LABEL.get(p, p)} | " + " | ".join(cells) + " |")
    print("\nH1-2 against the other imitation students (Welch's t-test, two-sided):\n")
    tests = {}
    for other in ("student:h1-4", "student:h1-6", "student:hum"):
        row = {}
        for k in ("self", "total"):
            a, b = seats["student:h1-2"][k], seats[other][k]
            t = ttest_ind(a, b, equal_var=False)
            row[k] = {"h1-2": float(a.mean()), "other": float(b.mean()),
                      "p": float(t.pvalue)}
            print(f"- {k}-score: H1-2 {a.mean():.1f} vs {LABEL[other]} {b.mean():.1f} "
                  f"(P = {t.pvalue:.2g}): H1-2 {'lower' if a.mean() < b.mean() else 'higher'}")
        tests[other] = row
    if args.json:
        out = {"synthetic": True, "games": args.games, "seed": args.seed,
               "policies": {n: {"self": float(seats[n]["self"].mean()),
                                "total": float(seats[n]["total"].mean())} for n in POLICIES},
               "pairs": {f"{p} | {v}": d for (p, v), d in rr["pairs"].items()},
               "h1_2_tests": tests}
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
