"""Game entropy, cumulative entropy and the predictability threshold (Methods 4.3, eq. 1;
Results 2.3, Fig. 3b).

* game entropy h(t) = -sum_i p_i log2 p_i over the temperature-scaled outcome distribution
  (bits; 0 <= h <= log2 3 = 1.585);
* cumulative entropy H_cum(t) = integral of h from the game's start, discretised as a
  rectangle sum over the 20 Hz frames: H_cum(f) = dt * sum_{j=0..f} h_j (bit·s; dt = 0.05 s).
  The per-game total is H_cum at the terminal frame;
* threshold (5.27 in the paper): mean of the upper quartile (Q3) of the per-game totals of
  C1-C2 and the lower quartile (Q1) of those of C3-C4: (Q3(C1-C2) + Q1(C3-C4)) / 2.
"""

from __future__ import annotations

import numpy as np

#: The paper's cumulative-entropy threshold (Fig. 3b; Supp. Note 3.3; Table S9 E_0), bit·s.
PAPER_ENTROPY_THRESHOLD = 5.27
DT = 0.05


def game_entropy(probs) -> np.ndarray:
    """Shannon entropy in bits of outcome distributions (eq. 1).

    Args:
        probs: ``(..., 3)`` probabilities (p_P, p_V, p_C); 0 log 0 = 0.

    Returns:
        ``(...)`` float64 entropies in bits.
    """
    p = np.asarray(probs, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(p > 0, -p * np.log2(np.where(p > 0, p, 1.0)), 0.0)
    return terms.sum(axis=-1)


def cumulative_entropy(entropy, offsets=None, dt: float = DT, start=0.0) -> np.ndarray:
    """Running cumulative entropy dt * sum_{j<=f} h_j within each game (bit·s).

    Args:
        entropy: (M,) per-frame game entropy, games back to back.
        offsets: (N + 1,) frame-row offsets; ``None`` means one game.
        dt: frame step, s.
        start: (N,) or scalar cumulative entropy already accumulated before each game's first
            row (e.g. a recorded prefix before simulated frames), bit·s.

    Returns:
        (M,) float64 cumulative entropy.
    """
    h = np.asarray(entropy, np.float64)
    if offsets is None:
        offsets = np.array([0, h.shape[0]])
    offsets = np.asarray(offsets, np.int64)
    lens = np.diff(offsets)
    c = np.cumsum(h) * dt
    before = np.concatenate([[0.0], c])[offsets[:-1]]  # cumulative sum before each game
    start = np.broadcast_to(np.asarray(start, np.float64), lens.shape)
    return c - np.repeat(before - start, lens)


def game_totals(values, offsets) -> np.ndarray:
    """Last value per game of a per-row array (e.g. the total cumulative entropy)."""
    offsets = np.asarray(offsets, np.int64)
    v = np.asarray(values)
    lens = np.diff(offsets)
    out = np.full(lens.shape, np.nan)
    ok = lens > 0
    out[ok] = v[offsets[1:][ok] - 1]
    return out


def entropy_threshold(cum_entropy_per_game, categories) -> float:
    """Predictability threshold by the paper's rule (Fig. 3b caption).

    ``(Q3 of C1-C2 + Q1 of C3-C4) / 2`` of the per-game cumulative entropies, quartiles by
    linear interpolation (numpy's default). Categories are codes 0..6 (C1..C7,
    :func:`harness.game.category_codes`); -1 is ignored.

    Raises:
        ValueError: if C1-C2 or C3-C4 has no game.
    """
    h = np.asarray(cum_entropy_per_game, np.float64)
    c = np.asarray(categories)
    top = h[(c == 0) | (c == 1)]
    mid = h[(c == 2) | (c == 3)]
    if top.size == 0 or mid.size == 0:
        raise ValueError(f"entropy threshold needs games in C1-C2 and C3-C4 "
                         f"(got {top.size} and {mid.size})")
    return float((np.quantile(top, 0.75) + np.quantile(mid, 0.25)) / 2.0)
