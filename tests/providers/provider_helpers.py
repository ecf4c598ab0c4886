"""Helpers of the provider tests: prompts, registries, fast retries."""

from __future__ import annotations

import os

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")

from harness.providers.registry import registry_from_dict
from harness.providers.retry import RetryPolicy
from harness.types import RenderedPrompt

FAST_RETRY = RetryPolicy(max_attempts=4, initial_s=0.001, max_s=0.01, jitter_s=0.001)


def cassette_file(tmp_path, model: str = "mock-assertive"):
    return tmp_path / "cassettes" / f"{model}.jsonl.gz"

GAME_PROMPT = (
    "You are a game-theoretic decision-making agent in a 2D physical environment, playing the "
    "role of pedestrian. You are at a perpendicular intersection...\n"
    "Frame 1 | Time: 0.00 | Pedestrian: [Position: -4.00, Speed: 1.50, Distance to intersection: "
    "4.00, Estimated time to intersection: 2.67] | Vehicle: [Position: -12.00, Speed: 3.00, "
    "Distance to intersection: 12.00, Estimated time to intersection: 4.00]\n"
    "Frame 2 (Current frame) | Time: 0.05 | Pedestrian: [Position: -3.93, Speed: 1.50, Distance "
    "to intersection: 3.93, Estimated time to intersection: 2.62] | Vehicle: [Position: -11.85, "
    "Speed: 3.00, Distance to intersection: 11.85, Estimated time to intersection: 3.95]\n"
)


def make_prompt(i: int = 0, template_hash: str = "h" * 64, template_id: str = "base") -> RenderedPrompt:
    return RenderedPrompt(
        template_id=template_id, template_version="1", template_hash=template_hash,
        messages=({"role": "user", "content": GAME_PROMPT + f"\n[decision {i}]"},),
    )


def make_registry(base_url: str, **overrides):
    entry = {
        "name": "mock-assertive", "litellm_model": "openai/mock-assertive", "api_base": base_url,
        "api_key_env": None, "params": {"temperature": 0.0, "max_tokens": 16},
        "prices": {"input": 1.0, "output": 2.0}, "concurrency": 8, "timeout_s": 5.0, "mock": True,
    }
    entry.update(overrides)
    return registry_from_dict({"models": [entry]}, source="<test>")


