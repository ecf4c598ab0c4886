"""harness.prompts: prompt templates (loading, rendering, hashing, validation) and answer reading.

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
    PARSER_VERSION,
    TRUNCATED_FINISH_REASONS,
    V_MAX,
    VIOLATION_KINDS,
    AnswerReading,
    ViolationCounter,
    parse_answer,
    read_answer,
    split_think,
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
    "PARSER_VERSION",
    "TRUNCATED_FINISH_REASONS",
    "V_MAX",
    "VIOLATION_KINDS",
    "AnswerReading",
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
    "read_answer",
    "render",
    "repo_templates_dir",
    "resolve_strategies",
    "sample_context",
    "split_think",
    "strip_think",
    "template_dirs",
    "validate",
]
