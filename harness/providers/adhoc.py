"""Ad-hoc models: ``harness run --models openai/gpt-4o-mini`` without a registry entry
(docs/providers.md "Ad-hoc models").

A litellm id ``<provider>/<model>`` that no registry name matches becomes a
:class:`~harness.providers.registry.ModelSpec` the way litellm itself reaches the provider:

* the key from the provider's usual variable (``OPENAI_API_KEY``, ``DEEPSEEK_API_KEY``, ...;
  :data:`KEY_VARS` where it is not ``<PROVIDER>_API_KEY``; none for local servers);
* the endpoint from ``--model-base-url``, else the provider's base-URL variable
  (``OPENAI_BASE_URL`` / ``OPENAI_API_BASE``, ``<PROVIDER>_API_BASE``), else the provider's
  default;
* request parameters from ``-M key=value`` (values read as YAML scalars: ``0.5``, ``true``);
* prices from litellm's price map (:mod:`.pricemap`), unknown (``?``) where it has none.

Its name is the id with ``/`` written ``.`` (``openai.gpt-4o-mini``): cassette files and
condition names (``openai.gpt-4o-mini/hsn``) take it, and its identity (litellm id, endpoint,
parameters) is built as for a registry model, so the same command resumes and replays.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from typing import Any

from harness.providers.errors import RegistryError

#: Key variables litellm reads that are not ``<PROVIDER>_API_KEY``; ``None``: keyless (local).
KEY_VARS: dict[str, str | None] = {
    "together_ai": "TOGETHERAI_API_KEY", "gemini": "GEMINI_API_KEY",
    "volcengine": "VOLCENGINE_API_KEY", "fireworks_ai": "FIREWORKS_AI_API_KEY",
    "ollama": None, "ollama_chat": None, "hosted_vllm": None, "lm_studio": None,
    "llamafile": None,
}
#: Base-URL variables per provider, first found wins (others: ``<PROVIDER>_API_BASE``,
#: ``<PROVIDER>_BASE_URL``).
BASE_URL_VARS: dict[str, tuple[str, ...]] = {"openai": ("OPENAI_BASE_URL", "OPENAI_API_BASE")}


def is_adhoc(token: str) -> bool:
    """Whether a ``--models`` token is a litellm id (``provider/model``), not a name or glob."""
    provider, sep, model = token.partition("/")
    return bool(sep and model and re.fullmatch(r"[A-Za-z0-9_.-]+", provider)
                and not any(ch in token for ch in "*?[") and token == token.strip())


def key_var(provider: str) -> str | None:
    """The variable holding ``provider``'s key (``None``: a keyless local server)."""
    if provider in KEY_VARS:
        return KEY_VARS[provider]
    return f"{re.sub(r'[^A-Za-z0-9]', '_', provider).upper()}_API_KEY"


def base_url_vars(provider: str) -> tuple[str, ...]:
    """The variables naming ``provider``'s endpoint, in the order they are read."""
    up = re.sub(r"[^A-Za-z0-9]", "_", provider).upper()
    return BASE_URL_VARS.get(provider, (f"{up}_API_BASE", f"{up}_BASE_URL"))


def adhoc_name(litellm_id: str) -> str:
    """The harness's name of an ad-hoc model: ``openai/gpt-4o-mini`` -> ``openai.gpt-4o-mini``
    (characters a name cannot hold become ``-``)."""
    return re.sub(r"[^A-Za-z0-9._-]", "-", litellm_id.replace("/", "."))[:100]


def parse_params(items: Iterable[str]) -> dict[str, Any]:
    """``-M key=value`` options as request parameters; a value is read as a YAML scalar.

    Raises:
        RegistryError: an item without ``=`` or with an empty key (named).
    """
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise RegistryError(f"-M {item!r}: expected key=value, e.g. -M temperature=0.5")
        try:
            out[key.strip()] = yaml.safe_load(value) if value.strip() else ""
        except yaml.YAMLError:
            out[key.strip()] = value
    return out


def adhoc_fields(litellm_id: str, *, base_url: str | None = None,
                 params: dict[str, Any] | None = None) -> dict[str, Any]:
    """The registry fields of an ad-hoc model (validated by
    :func:`harness.providers.registry.adhoc_model`)."""
    provider = litellm_id.split("/", 1)[0]
    url = base_url or next((os.environ[v] for v in base_url_vars(provider)
                            if os.environ.get(v)), None)
    return {"name": adhoc_name(litellm_id), "litellm_model": litellm_id, "api_base": url,
            "api_key_env": key_var(provider), "params": dict(params or {}),
            "description": f"ad-hoc model {litellm_id} (--models)"}


def adhoc_error(litellm_id: str, exc: Any) -> str:
    """The one-line refusal of an invalid ad-hoc model (a pydantic ``ValidationError``),
    naming the option at fault."""
    e = exc.errors()[0]
    field = {"api_base": "--model-base-url", "params": "-M"}.get(str(e["loc"][0]), "--models")
    return f"{field} (ad-hoc model {litellm_id}): {e['msg'].removeprefix('Value error, ')}"
