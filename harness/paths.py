"""Where the harness keeps generated data, caches and run directories.

Never inside the installed package: the user's data and cache directories (platformdirs),
each overridable by an environment variable.

| what | variable | default |
|---|---|---|
| generated data sets | ``HARNESS_DATA_DIR`` | ``user_data_dir("harness")/data`` |
| run directories | ``HARNESS_RUNS_DIR`` | ``user_data_dir("harness")/runs`` |
| caches (responses, outcome-model outputs) | ``HARNESS_CACHE_DIR`` | ``user_cache_dir("harness")`` |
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


def cache_dir() -> Path:
    """Root of caches."""
    env = os.environ.get("HARNESS_CACHE_DIR")
    return Path(env) if env else Path(_dirs().user_cache_dir)


def repo_root() -> Path:
    """The source checkout (where ``scenarios/``, ``prompt_templates/``, ``cassettes/`` live)."""
    return Path(__file__).resolve().parent.parent
