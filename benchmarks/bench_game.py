"""Benchmark: batch simulation throughput and keyframe extraction (prints figures).

    python benchmarks/bench_game.py [--games 10000] [--frames 200] [--data DIR]

Targets (docs/game.md): >= 2,000,000 game-frames/s for BatchGame stepping of 10,000 games on
one core; keyframe extraction over 3,456 games well under a second. Threads are pinned to 1.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def bench_batch(n_games: int, n_frames: int, repeats: int) -> None:
    from harness.game import BatchGame, simulate_actions

    rng = np.random.default_rng(0)
    # far starts so every game runs all frames (a fair per-frame figure)
    pa = rng.integers(-1, 2, size=(n_games, n_frames)).astype(np.int8)
    va = rng.integers(-1, 2, size=(n_games, n_frames)).astype(np.int8)
    best = float("inf")
    for _ in range(repeats):
        g = BatchGame(np.full(n_games, -200.0), np.full(n_games, -400.0),
                      rng.uniform(0, 3, n_games), rng.uniform(0, 6, n_games))
        t = time.perf_counter()
        for f in range(n_frames):
            g.step(pa[:, f], va[:, f])
        best = min(best, time.perf_counter() - t)
    print(f"BatchGame.step: {n_games} games x {n_frames} frames in {best:.3f} s -> "
          f"{n_games * n_frames / best:,.0f} game-frames/s (all running)")
    # realistic: games from Table S3 starts that end (frozen games still cost a lane)
    from harness.game import factorial_conditions

    conds = factorial_conditions()
    idx = np.arange(n_games) % 9
    x0 = np.array([conds[i].ped_x0 for i in idx])
    y0 = np.array([conds[i].veh_y0 for i in idx])
    p0 = np.array([conds[i].ped_v0 for i in idx])
    v0 = np.array([conds[i].veh_v0 for i in idx])
    t = time.perf_counter()
    res = simulate_actions(x0, y0, p0, v0, pa, va, record=True)
    dt = time.perf_counter() - t
    lane_frames = n_games * n_frames
    live = int(np.where(res.terminal_frame >= 0, res.terminal_frame, n_frames).sum())
    print(f"simulate_actions (record=True, Table S3 starts): {dt:.3f} s -> "
          f"{lane_frames / dt:,.0f} lane-frames/s, {live / dt:,.0f} live game-frames/s "
          f"({int((res.terminal_frame >= 0).sum())} of {n_games} games ended)")


def bench_keyframes(data: str | None, n_games: int) -> None:
    from harness.data import (
        extract_candidates,
        load_dataset,
        random_policy_dataset,
        sample_keyframes,
        write_dataset,
    )

    if data is None:
        t = time.perf_counter()
        ds = random_policy_dataset(n_games, seed=0)
        print(f"random-policy data set: {len(ds)} games, {int(ds.offsets[-1]):,} frame rows "
              f"(mean {ds.n_frames.mean():.0f} frames/game) generated in "
              f"{time.perf_counter() - t:.2f} s")
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            write_dataset(ds, tmp)
            tw = time.perf_counter() - t
            t = time.perf_counter()
            load_dataset(tmp)
            tl = time.perf_counter() - t
            load_dataset(tmp, cache=True)
            t = time.perf_counter()
            load_dataset(tmp, cache=True)
            tc = time.perf_counter() - t
        print(f"write_dataset {tw:.2f} s; load_dataset {tl:.2f} s (CSV), {tc:.3f} s (cache hit)")
    else:
        t = time.perf_counter()
        ds = load_dataset(data)
        print(f"loaded {data}: {len(ds)} games, {int(ds.offsets[-1]):,} rows in "
              f"{time.perf_counter() - t:.2f} s")
    best = float("inf")
    for _ in range(5):
        t = time.perf_counter()
        c = extract_candidates(ds, seed=0)
        best = min(best, time.perf_counter() - t)
    print(f"extract_candidates: {best * 1000:.1f} ms over {len(ds)} games -> {c.counts()}")
    t = time.perf_counter()
    kfs = sample_keyframes(c, 6924, seed=0, allow_fewer=True)
    print(f"sample_keyframes(6924): {len(kfs)} in {(time.perf_counter() - t) * 1000:.1f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", type=int, default=10_000)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--data", default=None, help="data directory (else random-policy data)")
    ap.add_argument("--keyframe-games", type=int, default=3456)
    args = ap.parse_args()
    bench_batch(args.games, args.frames, args.repeats)
    bench_keyframes(args.data, args.keyframe_games)


if __name__ == "__main__":
    main()
