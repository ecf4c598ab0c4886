import math

import numpy as np
import pytest

from harness.norms.entropy import (
    cumulative_entropy,
    entropy_threshold,
    game_entropy,
    game_totals,
)


def test_game_entropy_hand_values():
    p = np.array([[1 / 3, 1 / 3, 1 / 3], [1, 0, 0], [0.5, 0.5, 0], [0.7, 0.2, 0.1]])
    h = game_entropy(p)
    expect = -(0.7 * math.log2(0.7) + 0.2 * math.log2(0.2) + 0.1 * math.log2(0.1))
    np.testing.assert_allclose(h, [math.log2(3), 0.0, 1.0, expect])


def test_cumulative_entropy_ragged_and_start():
    h = np.array([1.0, 1.0, 0.5, 2.0, 2.0])
    offsets = np.array([0, 3, 5])
    c = cumulative_entropy(h, offsets, dt=0.05)
    np.testing.assert_allclose(c, [0.05, 0.1, 0.125, 0.1, 0.2])
    np.testing.assert_allclose(game_totals(c, offsets), [0.125, 0.2])
    c2 = cumulative_entropy(h, offsets, dt=0.05, start=[1.0, 2.0])
    np.testing.assert_allclose(c2, [1.05, 1.1, 1.125, 2.1, 2.2])
    np.testing.assert_allclose(cumulative_entropy(np.ones(4)), [0.05, 0.1, 0.15, 0.2])


def test_threshold_rule():
    # C1-C2 (codes 0, 1): 1, 2, 3, 4 -> Q3 = 3.25; C3-C4 (codes 2, 3): 5, 6, 7, 8 -> Q1 = 5.75
    h = np.array([1, 2, 3, 4, 5, 6, 7, 8, 100, 100])
    cats = np.array([0, 1, 0, 1, 2, 3, 2, 3, 6, -1])
    assert entropy_threshold(h, cats) == pytest.approx((3.25 + 5.75) / 2)
    with pytest.raises(ValueError, match="C1-C2"):
        entropy_threshold(h[4:], cats[4:])
