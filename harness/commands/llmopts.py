"""The command-line options of the one LLM configuration, declared once (issue 30).

Every command that plays LLMs (``run``, ``match``, ``tournament``, ``humanai``) takes these
options; :func:`llm_values` turns them into the fields of
:class:`~harness.runs.llm.LLMConfig` (``RunConfig``'s flat names, which are the same but for
``llm_backend``).
"""

from __future__ import annotations

import typer

REGISTRY = typer.Option(None, "--registry", help="Model registry YAML (default: "
                        "scenarios/models.yaml; HARNESS_MODELS).")
TEMPLATES = typer.Option(None, "--templates", help="Extra template directory (also "
                         "HARNESS_TEMPLATES).")
CASSETTES = typer.Option(None, "--cassettes", help="Cassette directory (default: the user's, "
                         "with the shipped ones read too; new recordings never go into the "
                         "package).")
RECORD_MODE = typer.Option("new_episodes", "--record-mode", help="Cassette mode: none | once "
                           "| new_episodes | all.")
OFFLINE = typer.Option(False, "--offline", help="Cassettes only: no network call.")
NO_CACHE = typer.Option(False, "--no-cache", help="Do not use the response cache.")
CONCURRENCY = typer.Option(None, "--concurrency", help="Requests in flight per model "
                           "(default: the registry's).")
MAX_COST = typer.Option(None, "--max-cost", min=0.0, help="The budget in USD: live calls "
                        "stop when it is reached (exit 3; what was played is kept). It is the "
                        "run's, over every invocation of its directory (what it already spent "
                        "counts): rerun with a larger value to continue.")
ALLOW_UNPRICED = typer.Option(False, "--allow-unpriced", help="With --max-cost, play live "
                              "models whose price is unknown anyway (their spend is not "
                              "counted).")
STRICT_PROTOCOL = typer.Option(False, "--strict-protocol", help="Read only bare numbers (the "
                               "paper's output protocol, Fig. S8).")
NO_CHECK = typer.Option(False, "--no-check", help="Do not check each live model's endpoint "
                        "and key before playing (by default: GET /models with its "
                        "credentials, or one 1-token call; an unreachable endpoint or a "
                        "rejected key refuses the command, exit 2).")
LLM_BACKEND = typer.Option(None, "--llm-backend", help="Send every model's requests through "
                           "this backend (default: each registry entry's `backend`, litellm; "
                           "docs/providers.md \"Backends\").")


def llm_values(*, registry, templates, cassettes, record_mode, offline, no_cache, concurrency,
               max_cost, allow_unpriced, strict_protocol, no_check, llm_backend) -> dict:
    """The options as :class:`~harness.runs.llm.LLMConfig` fields (``backend`` as
    ``llm_backend``, RunConfig's name; :func:`as_llm_config` renames it)."""
    return {"registry": registry, "templates": templates, "cassettes": cassettes,
            "record_mode": record_mode, "offline": offline, "use_cache": not no_cache,
            "concurrency": concurrency, "max_cost": max_cost, "allow_unpriced": allow_unpriced,
            "strict_protocol": strict_protocol, "check_endpoints": not no_check,
            "llm_backend": llm_backend}


def as_llm_config(values: dict) -> dict:
    """:func:`llm_values` with ``backend`` under LLMConfig's name."""
    out = dict(values)
    out["backend"] = out.pop("llm_backend", None)
    return out
