"""Versioned prompt templates: the public entry points (Supp. Note 3; docs/prompts.md).

A strategy is one file ``<id>.md.j2``: YAML front matter (:mod:`harness.prompts.header`), then a
Jinja2 body rendered in a bounded sandbox (:mod:`harness.prompts.environment`) from files found
in the template directories (:mod:`harness.prompts.loader`, :mod:`harness.prompts.registry`).
Numbers are formatted by :mod:`harness.prompts.formatting`, the text is split into chat
messages by :mod:`harness.prompts.rendering`; selectors live in
:mod:`harness.prompts.selectors`, checks in :mod:`harness.prompts.validate`. This module keeps
the names other stages import.
"""

from __future__ import annotations

from harness.prompts.environment import RenderLimits
from harness.prompts.errors import TemplateError, TemplateIssue, UnknownTemplateError
from harness.prompts.header import AUGMENTED_FIELDS, TEMPLATE_SUFFIX, TemplateInfo
from harness.prompts.registry import (
    ENV_VAR,
    TemplateRegistry,
    load_registry,
    repo_templates_dir,
    template_dirs,
)
from harness.prompts.selectors import ABLATION_STRATEGIES, PAPER_STRATEGIES, resolve_strategies
from harness.prompts.validate import validate
from harness.types import PromptContext, RenderedPrompt


def render(
    template_id: str, context: PromptContext, *, registry: TemplateRegistry | None = None
) -> RenderedPrompt:
    """Render a strategy's prompt for one decision (Supp. Note 3, Figs. S2-S8).

    Args:
        template_id: strategy id, e.g. ``"hsn"``.
        context: the decision's context; a template whose header asks for augmented fields
            needs them non-null in every frame.
        registry: where to find templates; default :func:`load_registry` ().

    Returns:
        RenderedPrompt with the messages (system = task context, user = snapshot + decision
        task + output specification), id, version and the sha256 of the template and all its
        partials.

    Raises:
        TemplateError: any template problem with file and line (:class:`UnknownTemplateError`,
            also a KeyError, for an unknown id). ValueError: context lacks a field the template
            needs.
    """
    return (registry or load_registry()).render(template_id, context)


__all__ = [
    "ABLATION_STRATEGIES", "AUGMENTED_FIELDS", "ENV_VAR", "PAPER_STRATEGIES", "TEMPLATE_SUFFIX",
    "RenderLimits", "TemplateError", "TemplateInfo", "TemplateIssue", "TemplateRegistry",
    "UnknownTemplateError", "load_registry", "render", "repo_templates_dir", "resolve_strategies",
    "template_dirs", "validate",
]
