"""The RL opponent pool (docs/rl.md "The opponent pool"): each member's own collision share and
first-passage share against ``hold`` and against the starting policy ``student:hum``, printed.

    python benchmarks/rl_pool.py [--games 200] [--members default]

``--games`` games per reference opponent, half in each role, uniform initial conditions
(seed 0). All members are synthetic or rule-based. About 2 min on a quiet 2-core machine.
"""

from __future__ import annotations

import argparse
import asyncio

import numpy as np


def member_row(name: str, games: int) -> str:
    from harness.closedloop.matches import play_pairing
    from harness.game.scoring import COLLISION
    from harness.policies import resolve

    pol, row, score = resolve(name), [name], float("nan")
    for ref in ("hold", "student:hum"):
        r = resolve(ref)
        a = asyncio.run(play_pairing(pol, r, games // 2, seed=0, record=False))
        b = asyncio.run(play_pairing(r, pol, games // 2, seed=1, record=False))
        out = np.concatenate([a.episode.outcome, b.episode.outcome])
        first = np.concatenate([a.episode.outcome == 0, b.episode.outcome == 1])
        score = float(np.mean(np.concatenate([a.episode.ped_score, b.episode.veh_score])))
        row += [f"{np.mean(out == COLLISION):.1%}", f"{np.mean(first):.1%}"]
    return "| " + " | ".join([*row, f"{score:.1f}"]) + " |"


def main() -> None:
    from harness.rl.train import DEFAULT_OPPONENTS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", type=int, default=200)
    ap.add_argument("--members", default="default",
                    help="comma-separated registry names ('default': the default pool)")
    args = ap.parse_args()
    members = (list(DEFAULT_OPPONENTS) if args.members == "default"
               else [m for m in args.members.split(",") if m])
    print("| member | vs hold: collisions | member first | vs student:hum: collisions | "
          "member first | member's score vs hum |")
    print("|---|---|---|---|---|---|")
    for m in members:
        print(member_row(m, args.games), flush=True)


if __name__ == "__main__":
    main()
