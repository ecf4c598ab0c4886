"""From a decision context to template variables, and from rendered text to chat messages.

The variables a template sees are documented in docs/prompts.md "Variables"; the rendered
text is split into messages at lines ``<|message:system|>`` / ``<|message:user|>`` /
``<|message:assistant|>`` (docs/prompts.md "Rendered text").
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from harness.prompts.errors import TemplateError
from harness.prompts.formatting import frames_text
from harness.prompts.header import TemplateInfo
from harness.types import ROLE_NAMES, PromptContext, other_role

# no leading ``^`` (it defeats the regex engine's literal-prefix search); line start checked in code
_MESSAGE_RE = re.compile(r"<\|message:(system|user|assistant)\|>[ \t]*$", re.MULTILINE)
_BLANK_RUN_RE = re.compile(r"\n\n\n+")


def check_context(context: PromptContext, info: TemplateInfo) -> None:
    """Raise ValueError if ``context`` lacks what the template ``info`` shows."""
    if context.role not in ROLE_NAMES:
        raise ValueError(f"context.role must be 'ped' or 'veh', got {context.role!r}")
    if not context.frames:
        raise ValueError(f"template {info.id!r}: the snapshot has no frames")
    for attr in info.frame_attrs:
        for i, f in enumerate(context.frames):
            if getattr(f, attr) is None:
                raise ValueError(
                    f"template {info.id!r} shows augmented field {attr!r} (snapshot: "
                    f"{sorted(info.snapshot_fields)}) but snapshot frame {i + 1} has it null"
                )


def template_variables(context: PromptContext, info: TemplateInfo) -> dict[str, Any]:
    """The variables a template sees (documented in docs/prompts.md)."""
    role = context.role
    fields = info.snapshot_fields
    return {
        "role": role,
        "self_role": ROLE_NAMES[role],
        "opponent_role": ROLE_NAMES[other_role(role)],
        "ped_initial_x": context.ped_x0,
        "veh_initial_y": context.veh_y0,
        "ped_initial_speed": context.ped_v0,
        "veh_initial_speed": context.veh_v0,
        "frames": list(context.frames),
        "frames_text": frames_text(context.frames),
        "n_frames": len(context.frames),
        "opening_advantage": bool(context.opening_advantage),
        "entropy_threshold": context.entropy_threshold,
        "snapshot_fields": sorted(fields),
        "show_svo": "svo" in fields,
        "show_cum_entropy": "cum_entropy" in fields,
        "show_svo_sum": "svo_sum" in fields,
        "template_id": info.id,
        "template_version": info.version,
    }


def _normalise(text: str) -> str:
    out = "\n".join([ln.rstrip() for ln in text.split("\n")])
    return _BLANK_RUN_RE.sub("\n\n", out).strip()


def split_messages(text: str, file: str | Path = "<template>") -> tuple[dict[str, str], ...]:
    """Split rendered text at ``<|message:ROLE|>`` lines into chat messages.

    Text without markers is one user message. Each message is normalised: trailing spaces cut,
    runs of blank lines collapsed to one, leading/trailing blank lines removed.

    Raises:
        TemplateError: empty text, text before the first marker, or an empty message.
    """
    marks = [m for m in _MESSAGE_RE.finditer(text) if m.start() == 0 or text[m.start() - 1] == "\n"]
    if not marks:
        body = _normalise(text)
        if not body:
            raise TemplateError(file, 0, "template rendered to empty text")
        return ({"role": "user", "content": body},)
    if _normalise(text[: marks[0].start()]):
        raise TemplateError(file, 0, "text before the first <|message:...|> marker")
    messages = []
    for i, m in enumerate(marks):
        end = marks[i + 1].start() if i + 1 < len(marks) else len(text)
        body = _normalise(text[m.end() : end])
        if not body:
            raise TemplateError(file, 0, f"message {i + 1} ({m.group(1)}) rendered empty")
        messages.append({"role": m.group(1), "content": body})
    return tuple(messages)
