"""Strategy selectors: ``paper``, ``ablations``, ``all`` and ids (Supp. Note 3, Fig. 5a)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from harness.prompts.registry import TemplateRegistry

#: The paper's four strategies (Supp. Note 3).
PAPER_STRATEGIES: tuple[str, ...] = ("base", "scot", "ra", "hsn")
#: Fig. 5a order: Base -> +A/+V/+P -> +AV/+AP/+PV -> HSN (ids: va = +AV, pa = +AP, pv = +PV).
ABLATION_STRATEGIES: tuple[str, ...] = ("base", "a", "v", "p", "va", "pa", "pv", "hsn")


def order_ids(ids: Iterable[str]) -> list[str]:
    """``ids`` in ``all`` order: paper strategies, then ablations, then the rest by name."""
    ids = set(ids)
    known = [t for t in dict.fromkeys(PAPER_STRATEGIES + ABLATION_STRATEGIES) if t in ids]
    return known + sorted(ids - set(known))


def resolve_strategies(spec: str, registry: TemplateRegistry | None = None) -> list[str]:
    """Expand a comma-separated strategy selector into template ids (duplicates dropped).

    Tokens: a template id; ``paper`` = base, scot, ra, hsn (Supp. Note 3); ``ablations`` = Fig. 5a's
    order base, a, v, p, va, pa, pv, hsn (Base and HSN are the ends of the ladder); ``all`` =
    every discovered template (paper, then ablations, then the rest by name).

    Raises:
        ValueError: empty selector or unknown id (the message lists the available ids).
    """
    if registry is None:
        from harness.prompts.registry import load_registry

        registry = load_registry()
    available = registry.ids()
    out: list[str] = []
    tokens = [t.strip() for t in spec.split(",") if t.strip()]
    if not tokens:
        raise ValueError("empty strategy selector")
    for tok in tokens:
        if tok.lower() == "paper":
            ids: Sequence[str] = PAPER_STRATEGIES
        elif tok.lower() == "ablations":
            ids = ABLATION_STRATEGIES
        elif tok.lower() == "all":
            ids = available
        else:
            ids = (tok,)
        for t in ids:
            if t not in available:
                raise ValueError(f"unknown strategy {t!r} (from {tok!r}); available: {', '.join(available)}")
            if t not in out:
                out.append(t)
    return out
