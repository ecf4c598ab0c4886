"""The paper's strategy ids and the order strategies are listed in (Supp. Note 3, Fig. 5a).

The template registry (:mod:`harness.prompts.registry`) lists its ids in this order and the
selectors (:mod:`harness.prompts.selectors`) expand ``paper`` and ``ablations`` to these ids;
both import this module, which imports neither.
"""

from __future__ import annotations

from collections.abc import Iterable

#: The paper's four strategies (Supp. Note 3).
PAPER_STRATEGIES: tuple[str, ...] = ("base", "scot", "ra", "hsn")
#: Fig. 5a order: Base -> +A/+V/+P -> +AV/+AP/+PV -> HSN (ids: va = +AV, pa = +AP, pv = +PV).
ABLATION_STRATEGIES: tuple[str, ...] = ("base", "a", "v", "p", "va", "pa", "pv", "hsn")


def order_ids(ids: Iterable[str]) -> list[str]:
    """``ids`` in ``all`` order: paper strategies, then ablations, then the rest by name."""
    ids = set(ids)
    known = [t for t in dict.fromkeys(PAPER_STRATEGIES + ABLATION_STRATEGIES) if t in ids]
    return known + sorted(ids - set(known))
