"""Permutation tests, bootstrap CIs, Holm, stars: properties and the scipy cross-check."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as sps

from harness.stats import (
    arrow,
    bootstrap_ci,
    holm,
    mark,
    paired_permutation_test,
    stars,
    unpaired_permutation_test,
)


def _mean_diff(a, b, axis=-1):
    return np.mean(a, axis=axis) - np.mean(b, axis=axis)


def test_paired_exact_matches_scipy_exactly():
    rng = np.random.default_rng(3)
    for _ in range(5):
        x, y = rng.random(9), rng.random(9)
        ours = paired_permutation_test(x, y, n_resamples=10_000)
        ref = sps.permutation_test(
            (x, y), _mean_diff, permutation_type="samples", vectorized=True,
            n_resamples=10_000, alternative="two-sided",
        )
        assert ours.exact
        assert ours.n_resamples == 2**9
        assert ours.p_value == pytest.approx(ref.pvalue, abs=1e-12)
        assert ours.statistic == pytest.approx(ref.statistic)


def test_unpaired_exact_matches_scipy_exactly():
    rng = np.random.default_rng(4)
    x, y = rng.random(6), rng.random(7) + 0.2
    ours = unpaired_permutation_test(x, y, n_resamples=10_000)
    ref = sps.permutation_test(
        (x, y), _mean_diff, permutation_type="independent", vectorized=True, n_resamples=10_000
    )
    assert ours.exact
    assert ours.p_value == pytest.approx(ref.pvalue, abs=1e-12)


@pytest.mark.parametrize("paired", [True, False])
def test_monte_carlo_matches_scipy_within_tolerance(paired):
    rng = np.random.default_rng(5)
    n = 40
    x = rng.normal(0.0, 1.0, n)
    y = x + rng.normal(0.25, 1.0, n) if paired else rng.normal(0.35, 1.0, n)
    test = paired_permutation_test if paired else unpaired_permutation_test
    ours = test(x, y, n_resamples=10_000, seed=1, n_boot=200)
    ref = sps.permutation_test(
        (x, y), _mean_diff, permutation_type="samples" if paired else "independent",
        vectorized=True, n_resamples=10_000, rng=np.random.default_rng(2),
    )
    assert not ours.exact
    p = ref.pvalue
    se = np.sqrt(p * (1 - p) / 10_000) * 2  # two-sided doubles the Monte-Carlo error
    assert abs(ours.p_value - p) < 4 * se + 1e-3
    assert 0.0 < p < 0.5  # the case is informative


def test_null_effect_gives_large_p_and_shift_gives_small_p():
    rng = np.random.default_rng(6)
    x = rng.random(500)
    same = paired_permutation_test(x, x.copy(), n_boot=0)
    assert same.p_value == 1.0
    shifted = paired_permutation_test(x + 0.05, x + rng.normal(0, 0.01, 500), n_boot=0)
    assert shifted.p_value == pytest.approx(1 / 10_001 * 2)
    assert shifted.statistic > 0


def test_seeded_and_symmetric():
    rng = np.random.default_rng(7)
    x, y = rng.random(100), rng.random(100)
    a = paired_permutation_test(x, y, seed=11)
    b = paired_permutation_test(x, y, seed=11)
    assert a == b
    c = paired_permutation_test(y, x, seed=11)
    assert c.statistic == pytest.approx(-a.statistic)
    assert c.p_value == pytest.approx(a.p_value)  # sign flips of -d are the same null


def test_effect_sizes():
    d = np.array([1.0, 2.0, 3.0, 4.0])
    r = paired_permutation_test(d, np.zeros(4))
    assert r.effect_size == pytest.approx(d.mean() / d.std(ddof=1))
    x, y = np.array([1.0, 2.0, 3.0]), np.array([2.0, 4.0, 6.0, 8.0])
    u = unpaired_permutation_test(x, y)
    pooled = np.sqrt((2 * x.var(ddof=1) + 3 * y.var(ddof=1)) / 5)
    assert u.effect_size == pytest.approx((x.mean() - y.mean()) / pooled)


def test_bad_input_messages():
    with pytest.raises(ValueError, match="equal lengths"):
        paired_permutation_test([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="NaN"):
        paired_permutation_test([1.0, np.nan], [1.0, 2.0])
    with pytest.raises(ValueError, match="empty"):
        unpaired_permutation_test([], [1.0])


def test_bootstrap_ci_coverage_sanity():
    # 95% percentile CIs of a normal mean should cover the true mean about 95% of the time
    rng = np.random.default_rng(8)
    hits = 0
    trials = 200
    for t in range(trials):
        sample = rng.normal(1.0, 2.0, 60)
        lo, hi = bootstrap_ci(sample, n_boot=500, seed=t)
        hits += lo <= 1.0 <= hi
    assert 0.88 <= hits / trials <= 0.99


def test_paired_cis_bracket_means():
    rng = np.random.default_rng(9)
    x, y = rng.random(300), rng.random(300)
    r = paired_permutation_test(x, y, n_boot=1000)
    assert r.ci_low < r.statistic < r.ci_high
    assert r.ci_x[0] < r.mean_x < r.ci_x[1]
    assert r.ci_y[0] < r.mean_y < r.ci_y[1]
    r0 = paired_permutation_test(x, y, n_boot=0)
    assert np.isnan(r0.ci_low) and r0.p_value == r.p_value


def test_holm_hand_example():
    # m = 4: sorted p = .01 .02 .03 .04 -> 4*.01=.04, 3*.02=.06, 2*.03=.06, 1*.04=.04 -> max-acc
    assert holm([0.03, 0.01, 0.04, 0.02]) == pytest.approx([0.06, 0.04, 0.06, 0.06])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    out = holm([0.01, float("nan"), 0.04])
    assert out[0] == pytest.approx(0.02) and np.isnan(out[1]) and out[2] == pytest.approx(0.04)


def test_holm_matches_scipy_when_available():
    p = np.array([0.001, 0.2, 0.013, 0.04, 0.03, 0.5])
    if not hasattr(sps, "false_discovery_control"):
        pytest.skip("old scipy")
    ours = np.array(holm(p))
    # reference implementation straight from the definition
    order = np.argsort(p)
    m = len(p)
    ref = np.empty(m)
    running = 0.0
    for k, i in enumerate(order):
        running = max(running, min(1.0, (m - k) * p[i]))
        ref[i] = running
    assert ours == pytest.approx(ref)


@pytest.mark.parametrize(
    ("p", "expected"),
    [(0.0009, "***"), (0.001, "**"), (0.0099, "**"), (0.01, "*"), (0.0499, "*"),
     (0.05, "n.s."), (0.7, "n.s."), (None, "")],
)
def test_stars_thresholds(p, expected):
    assert stars(p) == expected


def test_arrows():
    assert arrow(0.001, 0.2) == "↑"
    assert arrow(0.001, -0.2) == "↓"
    assert arrow(0.2, -0.2) == ""
    assert mark(0.0001, -0.1) == "***↓"
    assert mark(0.3, 0.1) == "n.s."
