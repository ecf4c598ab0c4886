"""Reading one litellm answer: text, reasoning, finish reason, tool calls, usage.

An answer that cannot be used raises :class:`~harness.providers.errors.ProviderResponseError`
(a per-call error, never retried): an empty ``choices`` list, a choice without a message,
content that is neither text nor a list of text parts. :func:`litellm_failure_reason` turns
litellm's own "Invalid response object ..." (a traceback and the whole body, which it reports
as HTTP 500) into one short sentence.
"""

from __future__ import annotations

import re
from typing import Any

from harness.providers.accounting import usage_of
from harness.providers.errors import ProviderResponseError


def _text_parts(content: list[Any]) -> str:
    out = []
    for part in content:
        if isinstance(part, str):
            out.append(part)
        elif isinstance(part, dict) and part.get("type") in ("text", "output_text") \
                and isinstance(part.get("text"), str):
            out.append(part["text"])
        else:
            raise ProviderResponseError(f"the message content holds a non-text part ({str(part)[:80]})")
    return "".join(out)


def _tool_calls(msg: Any) -> list[dict[str, str]]:
    calls: list[dict[str, str]] = []
    for tc in getattr(msg, "tool_calls", None) or []:
        fn = getattr(tc, "function", None)
        if fn is None and isinstance(tc, dict):
            fn = tc.get("function")
        name = getattr(fn, "name", None) if not isinstance(fn, dict) else fn.get("name")
        args = getattr(fn, "arguments", None) if not isinstance(fn, dict) else fn.get("arguments")
        calls.append({"name": str(name or ""), "arguments": str(args or "")})
    fc = getattr(msg, "function_call", None)
    if fc is not None and not calls:
        calls.append({"name": str(getattr(fc, "name", "") or ""),
                      "arguments": str(getattr(fc, "arguments", "") or "")})
    return calls


def read_answer(resp: Any) -> dict[str, Any]:
    """The fields of an answer record from a litellm ``ModelResponse``.

    Returns:
        ``response`` (text, "" when the model sent none), ``reasoning`` (or ``None``),
        ``finish_reason`` (or ``None``), ``tool_call`` (bool), ``tool_calls`` (name/arguments),
        ``usage`` (prompt / completion tokens).

    Raises:
        ProviderResponseError: the answer has no usable first choice.
    """
    choices = getattr(resp, "choices", None)
    if not choices:
        raise ProviderResponseError("the answer has no choices (an empty 'choices' list; a "
                                    "content filter or a proxy dropping the body?)")
    choice = choices[0]
    msg = getattr(choice, "message", None)
    if msg is None:
        raise ProviderResponseError("the answer's first choice has no message")
    content = getattr(msg, "content", None)
    if content is None:
        text = ""
    elif isinstance(content, str):
        text = content
    elif isinstance(content, list):
        text = _text_parts(content)
    else:
        raise ProviderResponseError(f"the message content is a {type(content).__name__}, not text")
    reasoning = getattr(msg, "reasoning_content", None)
    if not isinstance(reasoning, str) or not reasoning.strip():
        reasoning = None
    calls = _tool_calls(msg)
    finish = getattr(choice, "finish_reason", None)
    pt, ct = usage_of(resp)
    return {"response": text, "reasoning": reasoning,
            "finish_reason": str(finish) if finish is not None else None,
            "tool_call": bool(calls), "tool_calls": calls or None,
            "usage": {"prompt_tokens": pt, "completion_tokens": ct}}


_PYDANTIC_FIELD = re.compile(r"validation error for (\w+)\s+(\w+)\s+(Input should be [^\[\n]+)")


def litellm_failure_reason(text: str) -> str:
    """One sentence for litellm's failure to convert a 200 answer (its messages are long)."""
    m = _PYDANTIC_FIELD.search(text)
    if m:
        model, fld, what = m.group(1), m.group(2), m.group(3).strip()
        if fld == "content" and "valid string" in what:
            return ("the message content is not a string (a list of content parts?), which "
                    "litellm cannot read")
        return f"litellm cannot read the answer: {model}.{fld}: {what}"
    for pat, say in (("'choices' that is not a list", "the answer's 'choices' is not a list"),
                     ("no 'choices'", "the answer has no 'choices'"),
                     ("Empty or invalid response", "the body is JSON but not a chat completion "
                      "object (check the endpoint or the reverse proxy)")):
        if pat in text:
            return say
    head = text.split("Traceback", 1)[0]
    return "litellm cannot read the answer: " + " ".join(head.split())[:200]
