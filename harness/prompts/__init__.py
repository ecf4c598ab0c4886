"""harness.prompts: prompt templates (loading, rendering, hashing, validation) and answer parsing.

Supp. Note 3 of the paper: strategies Base, SCoT, RA, HSN and the ablations of Fig. 5a, one
template file each under prompt_templates/. See docs/prompts.md. Every template problem raises
:class:`TemplateError` (file:line); an unknown id :class:`UnknownTemplateError` (also a KeyError).
"""

from harness.prompts.context import (
    PAPER_ENTROPY_THRESHOLD,
    context_from_dict,
    context_to_dict,
    load_context,
    sample_context,
)
from harness.prompts.parse import (
    V_MAX,
    VIOLATION_KINDS,
    ViolationCounter,
    parse_answer,
    strip_think,
)
from harness.prompts.templates import (
    ABLATION_STRATEGIES,
    AUGMENTED_FIELDS,
    PAPER_STRATEGIES,
    RenderLimits,
    TemplateError,
    TemplateInfo,
    TemplateIssue,
    TemplateRegistry,
    UnknownTemplateError,
    load_registry,
    render,
    repo_templates_dir,
    resolve_strategies,
    template_dirs,
    validate,
)

__all__ = [
    "ABLATION_STRATEGIES",
    "AUGMENTED_FIELDS",
    "PAPER_ENTROPY_THRESHOLD",
    "PAPER_STRATEGIES",
    "V_MAX",
    "VIOLATION_KINDS",
    "RenderLimits",
    "TemplateError",
    "TemplateInfo",
    "TemplateIssue",
    "TemplateRegistry",
    "UnknownTemplateError",
    "ViolationCounter",
    "context_from_dict",
    "context_to_dict",
    "load_context",
    "load_registry",
    "parse_answer",
    "render",
    "repo_templates_dir",
    "resolve_strategies",
    "sample_context",
    "strip_think",
    "template_dirs",
    "validate",
]
