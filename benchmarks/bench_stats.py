"""Benchmark: one paired 10,000-resample permutation test on n = 6,924 keyframes (Fig. 2).

Run: ``python benchmarks/bench_stats.py``. Prints seconds; the target is well under 1 s.
"""

from __future__ import annotations

import time

import numpy as np

from harness.stats import paired_permutation_test


def main() -> None:
    rng = np.random.default_rng(0)
    n = 6_924
    human = rng.beta(0.5, 6, n)
    llm = np.clip(human + rng.normal(0.005, 0.05, n), 0, 1)
    paired_permutation_test(llm[:100], human[:100], n_boot=0)  # warm-up
    reps = 5
    for label, n_boot in (("test only (n_boot=0)", 0), ("test + 2,000-resample bootstrap CIs (default)", None)):
        times = []
        for k in range(reps):
            t0 = time.perf_counter()
            r = paired_permutation_test(llm, human, n_resamples=10_000, seed=k, n_boot=n_boot)
            times.append(time.perf_counter() - t0)
        print(f"paired permutation test, n={n}, 10,000 resamples, {label}: "
              f"median {np.median(times):.3f} s, min {min(times):.3f} s over {reps} runs "
              f"(p = {r.p_value:.4g})")


if __name__ == "__main__":
    main()
