"""Strategy selectors: ``paper``, ``ablations``, ``all`` and ids (Supp. Note 3, Fig. 5a)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from harness.prompts.strategies import ABLATION_STRATEGIES, PAPER_STRATEGIES, order_ids

__all__ = ["ABLATION_STRATEGIES", "PAPER_STRATEGIES", "canonical_id", "order_ids",
           "resolve_strategies"]

if TYPE_CHECKING:
    from harness.prompts.registry import TemplateRegistry


def canonical_id(template_id: str, available: Sequence[str]) -> str:
    """The id of ``available`` that ``template_id`` names: itself, else the one id equal to it
    ignoring case (strategy ids are case-insensitive: ``HSN`` is ``hsn``).

    Raises:
        UnknownTemplateError: none (the message suggests the closest ids and lists them all).
    """
    if template_id in available:
        return template_id
    same = [t for t in available if t.lower() == template_id.lower()]
    if len(same) == 1:
        return same[0]
    from harness.prompts.errors import UnknownTemplateError

    raise UnknownTemplateError(template_id, list(available))


def resolve_strategies(spec: str, registry: TemplateRegistry | None = None) -> list[str]:
    """Expand a comma-separated strategy selector into template ids (duplicates dropped).

    Tokens: a template id (case-insensitive); ``paper`` = base, scot, ra, hsn (Supp. Note 3); ``ablations`` = Fig. 5a's
    order base, a, v, p, va, pa, pv, hsn (Base and HSN are the ends of the ladder); ``all`` =
    every discovered template (paper, then ablations, then the rest by name).

    Raises:
        ValueError: empty selector or unknown id (the message suggests the closest ids and lists
            the available ones).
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
            if t not in available and len([a for a in available if a.lower() == t.lower()]) == 1:
                t = canonical_id(t, available)
            if t not in available:
                from harness.prompts.errors import suggest

                src = f" (from {tok!r})" if tok != t else ""
                raise ValueError(f"unknown strategy {t!r}{src}"
                                 f"{suggest(t, [*available, 'paper', 'ablations', 'all'])}; "
                                 f"available: {', '.join(available)} (or paper, ablations, all)")
            if t not in out:
                out.append(t)
    return out
