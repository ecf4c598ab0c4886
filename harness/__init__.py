"""harness: evaluate LLM agents in the pedestrian-vehicle dynamic game of
"Learning social norms enhances compatibility in dynamic human-AI coordination".

The library entry points (:mod:`harness.api`, imported on first use so that ``import harness``
stays cheap):

* ``harness.run(config)`` — the open-loop evaluation (``harness run``);
* ``harness.plan(config)`` — the same run planned, not played (``harness run --dry-run``);
* ``harness.tournament(config)`` — the round robin of Methods 4.4 (``harness tournament``);
* ``harness.match(ped, veh)`` — complete games between two policies (``harness match``);
* ``harness.load_run(dir)`` — a run directory as pandas DataFrames (results, decisions).
"""

from harness.version import __version__ as __version__  # defined once, imports nothing

_API = ("run", "plan", "tournament", "match", "load_run", "RunConfig", "TournamentConfig",
        "LLMConfig")


def __getattr__(name: str):
    if name in ("run", "plan", "tournament", "match", "load_run"):
        from harness import api

        return getattr(api, name)
    if name == "RunConfig":
        from harness.openloop.config import RunConfig

        return RunConfig
    if name == "LLMConfig":
        from harness.runs.llm import LLMConfig

        return LLMConfig
    if name == "TournamentConfig":
        from harness.closedloop.tournament import TournamentConfig

        return TournamentConfig
    raise AttributeError(f"module 'harness' has no attribute {name!r}")


def _register_environments() -> None:
    """``gymnasium.make("harness/PedVeh-v0", opponents=...)`` after ``import harness``
    (docs/rl.md "Gymnasium registration")."""
    from harness.rl.envs import register_gymnasium

    register_gymnasium()


_register_environments()
