"""Where the harness keeps generated data, caches and run directories.

Never inside the installed package: the user's data and cache directories (platformdirs),
each overridable by an environment variable.

| what | variable | default |
|---|---|---|
| generated data sets | ``HARNESS_DATA_DIR`` | ``user_data_dir("harness")/data`` |
| run directories | ``HARNESS_RUNS_DIR`` | ``user_data_dir("harness")/runs`` |
| caches (responses, outcome-model outputs) | ``HARNESS_CACHE_DIR`` | ``user_cache_dir("harness")`` |
| recorded LLM exchanges (cassettes) | ``HARNESS_CASSETTE_DIR`` | ``user_data_dir("harness")/cassettes`` |

The cassettes shipped with the repository (``cassettes/``, the demo) are read-only inputs:
they are read beside the user's (``harness.providers.cassette``), never written.
"""

from __future__ import annotations

import os
from pathlib import Path


def _dirs():
    import platformdirs

    return platformdirs.PlatformDirs("harness", appauthor=False)


def data_dir() -> Path:
    """Root of generated data sets."""
    env = os.environ.get("HARNESS_DATA_DIR")
    return Path(env) if env else Path(_dirs().user_data_dir) / "data"


def runs_dir() -> Path:
    """Root of default run directories."""
    env = os.environ.get("HARNESS_RUNS_DIR")
    return Path(env) if env else Path(_dirs().user_data_dir) / "runs"


def cassettes_dir() -> Path:
    """Where new recordings of LLM exchanges go by default (the user's cassettes)."""
    env = os.environ.get("HARNESS_CASSETTE_DIR")
    return Path(env) if env else Path(_dirs().user_data_dir) / "cassettes"


def cache_dir() -> Path:
    """Root of caches."""
    env = os.environ.get("HARNESS_CACHE_DIR")
    return Path(env) if env else Path(_dirs().user_cache_dir)


def resources_dir() -> Path:
    """The package's shipped resources (``harness/resources``: outcome model, students, RL
    agents)."""
    return Path(__file__).resolve().parent / "resources"


def repo_root() -> Path:
    """The source checkout (where ``scenarios/``, ``prompt_templates/``, ``cassettes/`` live)."""
    return Path(__file__).resolve().parent.parent


def code_fingerprint() -> str:
    """A hash of the package's source files: the code version of caches whose content
    depends on the code (reference agents' results), finer than ``__version__``."""
    global _FINGERPRINT
    if _FINGERPRINT is None:
        import hashlib

        h = hashlib.sha256()
        root = Path(__file__).resolve().parent
        for p in sorted(root.rglob("*.py")):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
        _FINGERPRINT = h.hexdigest()[:16]
    return _FINGERPRINT


_FINGERPRINT: str | None = None
