"""Two-sided permutation tests, bootstrap confidence intervals and effect sizes.

The paper compares every prompting condition with the human baseline (Fig. 2) and adjacent
ablation conditions (Fig. 5a) with "two-sided permutation tests (10,000 resamples)". Every
condition is evaluated on the same keyframes (Methods 4.2), so the default test is *paired*: a
sign-flip test on the per-keyframe differences. An unpaired two-sample test is available.

P-value convention (identical to ``scipy.stats.permutation_test``):

* Monte Carlo: ``p_less = (#{null <= obs + g} + 1) / (n_resamples + 1)``, ``p_greater`` likewise
  with ``>= obs - g``; ``p = min(1, 2 * min(p_less, p_greater))``, where ``g = |obs| * 100 * eps``
  absorbs floating-point ties.
* Exact: when ``n_resamples`` is at least the number of distinct rearrangements (``2**n`` sign
  patterns for the paired test, ``C(nx + ny, nx)`` splits for the unpaired test) every
  rearrangement is enumerated once and the ``+1`` adjustment is dropped.

All resampling is vectorised and done in chunks of ``chunk`` rows so memory stays bounded
(``chunk * n`` values at a time).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

#: Default number of resamples (Fig. 2 / Fig. 5a captions).
N_RESAMPLES = 10_000
#: Default bootstrap resamples for the percentile CIs (a 95 % percentile CI is stable at
#: 2,000; the random gather dominates the cost, so more is slower for little gain).
N_BOOT = 2_000
_DEFAULT_CHUNK = 1_000


@dataclass(frozen=True, slots=True)
class PermutationResult:
    """Result of one two-sided permutation test.

    Attributes:
        statistic: observed mean difference, mean(x) - mean(y) (for the paired test, the mean of
            the per-pair differences, which is the same number).
        p_value: two-sided p-value (scipy's convention, see module docstring).
        effect_size: Cohen's d_z (mean diff / s.d. of diffs) for the paired test, Cohen's d
            (mean diff / pooled s.d.) for the unpaired test; NaN when the s.d. is 0.
        ci_low, ci_high: percentile bootstrap CI of the mean difference.
        mean_x, mean_y: the two conditions' means.
        ci_x, ci_y: percentile bootstrap CIs of each condition's mean.
        n_x, n_y: sample sizes (equal for the paired test: the number of pairs).
        n_resamples: the number of rearrangements actually used.
        exact: whether every rearrangement was enumerated.
        paired: whether the paired sign-flip test was used.
        confidence: confidence level of the CIs.
    """

    statistic: float
    p_value: float
    effect_size: float
    ci_low: float
    ci_high: float
    mean_x: float
    mean_y: float
    ci_x: tuple[float, float]
    ci_y: tuple[float, float]
    n_x: int
    n_y: int
    n_resamples: int
    exact: bool
    paired: bool
    confidence: float = 0.95


def _as_1d(a: np.ndarray | list[float], name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} is empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return arr


def _p_two_sided(null: np.ndarray, observed: float, n: int, exact: bool) -> float:
    gamma = abs(np.finfo(np.float64).eps * 100 * observed)
    adj = 0 if exact else 1
    less = (np.count_nonzero(null <= observed + gamma) + adj) / (n + adj)
    greater = (np.count_nonzero(null >= observed - gamma) + adj) / (n + adj)
    return float(min(1.0, 2.0 * min(less, greater)))


def _chunks(total: int, chunk: int) -> Iterator[int]:
    done = 0
    while done < total:
        k = min(chunk, total - done)
        yield k
        done += k


def sign_flip_null(
    d: np.ndarray, n_resamples: int, rng: np.random.Generator, chunk: int = _DEFAULT_CHUNK
) -> tuple[np.ndarray, bool]:
    """Null distribution of mean(d) under random sign flips.

    Returns ``(null, exact)``. Exact enumeration of all ``2**n`` sign patterns when
    ``n_resamples >= 2**n``; otherwise ``n_resamples`` random patterns drawn as packed random
    bytes, ``chunk`` patterns at a time (``(chunk, n / 8)`` bytes summed through a per-byte
    look-up table of partial sums of ``d``).
    """
    n = d.size
    total = d.sum()
    if n < 63 and n_resamples >= 2**n:
        patterns = np.array(list(itertools.product((0.0, 1.0), repeat=n)))
        # bit 1 = flip the sign: sum(signs * d) = total - 2 * sum(flipped d)
        return (total - 2.0 * (patterns @ d)) / n, True
    # Random sign patterns as packed random bytes; byte j of a pattern flips d[8j : 8j + 8]
    # (most significant bit first). A table of the 256 possible partial sums per byte turns
    # sum(flipped d) into n/8 look-ups per pattern instead of an (n_resamples, n) product.
    nbytes = (n + 7) // 8
    dpad = np.zeros(nbytes * 8)
    dpad[:n] = d
    bit_of = ((np.arange(256)[:, None] >> (7 - np.arange(8))[None, :]) & 1).astype(np.float64)
    table = (bit_of @ dpad.reshape(nbytes, 8).T).T.ravel()  # (nbytes * 256,)
    offsets = (np.arange(nbytes) * 256).astype(np.intp)
    out = np.empty(n_resamples, dtype=np.float64)
    pos = 0
    for k in _chunks(n_resamples, chunk):
        raw = rng.integers(0, 256, size=(k, nbytes), dtype=np.uint8)
        flipped = table[raw.astype(np.intp) + offsets].sum(axis=1)
        out[pos : pos + k] = (total - 2.0 * flipped) / n
        pos += k
    return out, False


def _independent_null(
    x: np.ndarray, y: np.ndarray, n_resamples: int, rng: np.random.Generator, chunk: int
) -> tuple[np.ndarray, bool]:
    nx, ny = x.size, y.size
    z = np.concatenate([x, y])
    n = nx + ny
    total = z.sum()
    n_max = math.comb(n, nx)
    if n_resamples >= n_max:
        null = np.empty(n_max)
        for i, idx in enumerate(itertools.combinations(range(n), nx)):
            sx = z[list(idx)].sum()
            null[i] = sx / nx - (total - sx) / ny
        return null, True
    out = np.empty(n_resamples)
    pos = 0
    for k in _chunks(n_resamples, chunk):
        perm = rng.permuted(np.broadcast_to(z, (k, n)).copy(), axis=1)
        sx = perm[:, :nx].sum(axis=1)
        out[pos : pos + k] = sx / nx - (total - sx) / ny
        pos += k
    return out, False


def _percentile_ci(boot: np.ndarray, confidence: float) -> tuple[float, float]:
    if boot.size == 0:
        return float("nan"), float("nan")
    alpha = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(boot, [alpha, 1.0 - alpha])
    return float(lo), float(hi)


def _boot_means(
    a: np.ndarray, n_boot: int, rng: np.random.Generator, chunk: int
) -> np.ndarray:
    n = a.size
    out = np.empty(n_boot)
    pos = 0
    for k in _chunks(n_boot, chunk):
        idx = rng.integers(0, n, size=(k, n))
        out[pos : pos + k] = a[idx].mean(axis=1)
        pos += k
    return out


def bootstrap_ci(
    a: np.ndarray | list[float],
    *,
    confidence: float = 0.95,
    n_boot: int = N_BOOT,
    seed: int | np.random.Generator = 0,
    chunk: int = _DEFAULT_CHUNK,
) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of the mean of ``a``.

    Args:
        a: sample (1-D).
        confidence: two-sided level, e.g. 0.95.
        n_boot: bootstrap resamples.
        seed: seed or numpy Generator.
        chunk: resamples drawn at a time.

    Returns:
        ``(low, high)``.
    """
    arr = _as_1d(a, "a")
    rng = np.random.default_rng(seed)
    return _percentile_ci(_boot_means(arr, n_boot, rng, chunk), confidence)


def paired_permutation_test(
    x: np.ndarray | list[float],
    y: np.ndarray | list[float],
    *,
    n_resamples: int = N_RESAMPLES,
    seed: int | np.random.Generator = 0,
    confidence: float = 0.95,
    n_boot: int | None = None,
    chunk: int = _DEFAULT_CHUNK,
) -> PermutationResult:
    """Two-sided paired (sign-flip) permutation test of mean(x - y) = 0.

    ``x[i]`` and ``y[i]`` are two conditions' scores on the same keyframe (Methods 4.2: every
    condition sees the same 6,924 keyframes; Fig. 2 / Fig. 5a use 10,000 resamples).

    Args:
        x, y: paired samples of equal length.
        n_resamples: sign-flip resamples (exact enumeration when ``>= 2**n``).
        seed: seed or numpy Generator (the test, then the bootstrap, draw from it).
        confidence: level of the bootstrap CIs.
        n_boot: bootstrap resamples (default :data:`N_BOOT`; 0 skips the CIs, NaN).
        chunk: resamples drawn at a time (memory ~ ``chunk * n`` floats).

    Returns:
        PermutationResult with Cohen's d_z as effect size.
    """
    xa, ya = _as_1d(x, "x"), _as_1d(y, "y")
    if xa.size != ya.size:
        raise ValueError(f"paired test needs equal lengths, got {xa.size} and {ya.size}")
    rng = np.random.default_rng(seed)
    d = xa - ya
    n = d.size
    observed = float(d.mean())
    null, exact = sign_flip_null(d, n_resamples, rng, chunk)
    p = _p_two_sided(null, observed, null.size, exact)
    sd = float(d.std(ddof=1)) if n > 1 else 0.0
    dz = observed / sd if sd > 0 else float("nan")
    # one set of bootstrap indices gives the CIs of both means and of the difference
    nb = N_BOOT if n_boot is None else n_boot
    bx = np.empty(nb)
    by = np.empty(nb)
    pos = 0
    for k in _chunks(nb, chunk):
        idx = rng.integers(0, n, size=(k, n))
        bx[pos : pos + k] = xa[idx].mean(axis=1)
        by[pos : pos + k] = ya[idx].mean(axis=1)
        pos += k
    return _result(observed, p, dz, xa, ya, bx, by, null, exact, paired=True,
                   confidence=confidence)


def unpaired_permutation_test(
    x: np.ndarray | list[float],
    y: np.ndarray | list[float],
    *,
    n_resamples: int = N_RESAMPLES,
    seed: int | np.random.Generator = 0,
    confidence: float = 0.95,
    n_boot: int | None = None,
    chunk: int = _DEFAULT_CHUNK,
) -> PermutationResult:
    """Two-sided two-sample permutation test of mean(x) - mean(y) = 0 (labels exchanged).

    Args:
        x, y: independent samples (lengths may differ).
        n_resamples: random label permutations (exact enumeration when ``>= C(nx+ny, nx)``).
        seed: seed or numpy Generator.
        confidence: level of the bootstrap CIs.
        n_boot: bootstrap resamples (default :data:`N_BOOT`); each group is resampled on
            its own.
        chunk: resamples drawn at a time.

    Returns:
        PermutationResult with Cohen's d (pooled s.d.) as effect size.
    """
    xa, ya = _as_1d(x, "x"), _as_1d(y, "y")
    rng = np.random.default_rng(seed)
    observed = float(xa.mean() - ya.mean())
    null, exact = _independent_null(xa, ya, n_resamples, rng, chunk)
    p = _p_two_sided(null, observed, null.size, exact)
    nx, ny = xa.size, ya.size
    if nx + ny > 2:
        pooled = ((nx - 1) * xa.var(ddof=1 if nx > 1 else 0) + (ny - 1) * ya.var(
            ddof=1 if ny > 1 else 0)) / (nx + ny - 2)
    else:
        pooled = 0.0
    sd = math.sqrt(pooled) if pooled > 0 else 0.0
    d = observed / sd if sd > 0 else float("nan")
    nb = N_BOOT if n_boot is None else n_boot
    bx = _boot_means(xa, nb, rng, chunk)
    by = _boot_means(ya, nb, rng, chunk)
    return _result(observed, p, d, xa, ya, bx, by, null, exact, paired=False,
                   confidence=confidence)


def _result(observed: float, p: float, effect: float, xa: np.ndarray, ya: np.ndarray,
            bx: np.ndarray, by: np.ndarray, null: np.ndarray, exact: bool, *, paired: bool,
            confidence: float) -> PermutationResult:
    """The result of a test from its statistic, p-value, effect size, samples and bootstrap
    means (``bx``, ``by``: one mean per bootstrap resample of x and of y)."""
    lo, hi = _percentile_ci(bx - by, confidence)
    return PermutationResult(
        statistic=observed, p_value=p, effect_size=effect, ci_low=lo, ci_high=hi,
        mean_x=float(xa.mean()), mean_y=float(ya.mean()),
        ci_x=_percentile_ci(bx, confidence), ci_y=_percentile_ci(by, confidence),
        n_x=int(xa.size), n_y=int(ya.size), n_resamples=int(null.size), exact=exact,
        paired=paired, confidence=confidence,
    )
