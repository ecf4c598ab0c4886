"""Benchmark: generate the full protocol of Methods 4.1 with the synthetic population.

6,912 games (3,456 human-human + 3,456 human-robot), target under 60 s on the project's
2-core machine. Prints wall time, games per second, peak Python-heap memory (tracemalloc) and
the process's peak resident memory (getrusage). Usage:

    python benchmarks/bench_population.py [--groups 32] [--seed 0] [--repeat 3] [--write DIR]
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--groups", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--write", type=Path, default=None,
                    help="also time writing the CSVs (default: a temporary directory)")
    args = ap.parse_args(argv)

    from harness.data import write_dataset
    from harness.population import generate_population
    from harness.population.calibrate import calibration_report

    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        pop = generate_population(args.seed, args.groups)
        times.append(time.perf_counter() - t0)
    n = len(pop.human_human) + len(pop.human_robot)
    frames = int(pop.human_human.offsets[-1] + pop.human_robot.offsets[-1])
    best = min(times)
    print(f"generate_population: {n} games, {frames} frames, groups {args.groups}")
    print(f"  wall time best {best:.2f} s, mean {sum(times) / len(times):.2f} s "
          f"over {args.repeat} runs ({n / best:.0f} games/s) -- target < 60 s: "
          f"{'OK' if best < 60 else 'MISS'}")

    tracemalloc.start()
    generate_population(args.seed, args.groups)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"  peak traced memory {peak / 2**20:.1f} MiB (tracemalloc)")

    t0 = time.perf_counter()
    rep = calibration_report(pop.human_human, pop.human_robot, loose=args.groups < 32)
    print(f"calibration_report: {time.perf_counter() - t0:.2f} s, "
          f"{'all targets met' if rep.ok else 'misses: ' + ', '.join(t.name for t in rep.misses)}")

    with tempfile.TemporaryDirectory() as tmp:
        root = args.write or Path(tmp)
        t0 = time.perf_counter()
        write_dataset(pop.human_human, root / "human-human", info=pop.human_human.info)
        write_dataset(pop.human_robot, root / "human-robot", info=pop.human_robot.info)
        print(f"write_dataset (both, with states): {time.perf_counter() - t0:.2f} s")

    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    scale = 1 if sys.platform == "darwin" else 1024  # bytes on macOS, KiB on Linux
    print(f"peak resident memory of the process {rss * scale / 2**20:.0f} MiB (getrusage)")


if __name__ == "__main__":
    main()
