"""Benchmark: rendering one prompt (Supp. Note 3) for the Base and HSN strategies.

Run: ``python benchmarks/bench_prompts.py [--profile]``. Prints µs per render (20-frame
snapshot; augmented for HSN). The open loop renders ~28,000 prompts per model, so the target is
≤ 0.5 ms (500 µs) per HSN render.
"""

from __future__ import annotations

import dataclasses
import sys
import time

from harness.prompts import load_registry, render, sample_context


def _contexts(n: int) -> list:
    """``n`` distinct 20-frame contexts (shifted frames, so nothing is trivially cached)."""
    base = sample_context("ped", n_frames=20)
    out = []
    for k in range(n):
        frames = tuple(dataclasses.replace(f, t=f.t + 0.05 * k, ped_x=f.ped_x + 0.01 * k) for f in base.frames)
        out.append(dataclasses.replace(base, frames=frames, role="ped" if k % 2 else "veh"))
    return out


def bench(template_id: str, contexts: list, reps: int = 5, registry=None) -> tuple[float, float]:
    """Best-of-``reps`` µs per render over ``contexts``: (wall clock, process CPU time).

    CPU time is the steadier figure on a shared machine.
    """
    registry = registry or load_registry([])
    render(template_id, contexts[0], registry=registry)  # warm-up: compile, hash
    best_wall = best_cpu = float("inf")
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        for ctx in contexts:
            render(template_id, ctx, registry=registry)
        best_wall = min(best_wall, (time.perf_counter() - t0) / len(contexts))
        best_cpu = min(best_cpu, (time.process_time() - c0) / len(contexts))
    return best_wall * 1e6, best_cpu * 1e6


def main() -> None:
    contexts = _contexts(200)
    if "--profile" in sys.argv:
        import cProfile
        import pstats

        cProfile.runctx("bench('hsn', contexts, reps=1)", globals(), {"contexts": contexts, "bench": bench}, "/tmp/bench_prompts.prof")
        pstats.Stats("/tmp/bench_prompts.prof").sort_stats("tottime").print_stats(25)
        return
    for tid in ("base", "hsn"):
        wall, cpu = bench(tid, contexts)
        print(f"render {tid:4s} (20 frames): {wall:8.1f} µs wall, {cpu:8.1f} µs CPU per render "
              f"(best of 5 x {len(contexts)}; target hsn <= 500 µs)")


if __name__ == "__main__":
    main()
