"""Multiple-comparison correction and the significance marks of Fig. 2 / Fig. 5a."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Fig. 2 / Fig. 5a: *** P < 0.001, ** P < 0.01, * P < 0.05, else n.s.
STAR_THRESHOLDS: tuple[tuple[float, str], ...] = ((0.001, "***"), (0.01, "**"), (0.05, "*"))
NOT_SIGNIFICANT = "n.s."
ALPHA = 0.05


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm-Bonferroni step-down adjusted p-values (family-wise error control).

    Sort ascending, ``adj_(i) = max_{j<=i} min(1, (m - j) * p_(j))`` (0-based ``j``), returned in
    the input order. NaN p-values are passed through and do not count in ``m``.

    Args:
        p_values: raw p-values of one family of tests.

    Returns:
        Adjusted p-values, same order as the input.
    """
    p = np.asarray(p_values, dtype=np.float64)
    out = np.full(p.shape, np.nan)
    ok = ~np.isnan(p)
    pv = p[ok]
    m = pv.size
    if m == 0:
        return out.tolist()
    order = np.argsort(pv, kind="stable")
    scaled = np.minimum(1.0, (m - np.arange(m)) * pv[order])
    adj_sorted = np.maximum.accumulate(scaled)
    adj = np.empty(m)
    adj[order] = adj_sorted
    out[ok] = adj
    return out.tolist()


def stars(p: float | None) -> str:
    """Significance stars of Fig. 2: ``***`` P<0.001, ``**`` P<0.01, ``*`` P<0.05, ``n.s.``.

    ``None`` / NaN gives ``""`` (no test, e.g. the baseline itself).
    """
    if p is None or np.isnan(p):
        return ""
    for threshold, mark in STAR_THRESHOLDS:
        if p < threshold:
            return mark
    return NOT_SIGNIFICANT


def arrow(p: float | None, diff: float | None, alpha: float = ALPHA) -> str:
    """``↑`` / ``↓`` when significant (P < alpha) and the condition is higher / lower, else ``""``.

    For Fig. 2 the difference is condition − human; for Fig. 5a it is right − left.
    """
    if p is None or diff is None or np.isnan(p) or not p < alpha or diff == 0:
        return ""
    return "↑" if diff > 0 else "↓"


def mark(p: float | None, diff: float | None, alpha: float = ALPHA) -> str:
    """Stars followed by the arrow, e.g. ``***↓``, ``n.s.``, or ``""`` without a test."""
    return stars(p) + arrow(p, diff, alpha)
