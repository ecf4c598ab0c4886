"""A model registry file whose models the fake server serves (tests, benchmarks).

One model per file, the fields tests vary as arguments; the rest as the fake server wants
them (no key unless ``key_env``, temperature 0, 64 tokens at most).
"""

from __future__ import annotations

from pathlib import Path


def write_registry(path: Path, base_url: str, *, name: str = "mock-assertive",
                   litellm_model: str = "openai/mock-assertive",
                   prices: tuple[float, float] | None = None, key_env: str | None = None,
                   concurrency: int | None = 8, timeout_s: float = 10,
                   mock: bool = True) -> Path:
    """Write a registry with one model ``name`` (``litellm_model`` at ``base_url``; USD per
    1M input / output tokens ``prices``, else unpriced) to ``path``; returns ``path``."""
    lines = ["models:", f"  - name: {name}", f"    litellm_model: {litellm_model}",
             f"    api_base: {base_url}", f"    api_key_env: {key_env or 'null'}",
             "    params: {temperature: 0.0, max_tokens: 64}"]
    if prices is not None:
        lines.append(f"    prices: {{input: {prices[0]}, output: {prices[1]}}}")
    if concurrency is not None:
        lines.append(f"    concurrency: {concurrency}")
    lines.append(f"    timeout_s: {timeout_s}")
    if mock:
        lines.append("    mock: true")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
