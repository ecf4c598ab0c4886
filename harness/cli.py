"""The ``harness`` command line: wiring only.

Each command group lives in :mod:`harness.commands` and imports its heavy dependencies (torch,
litellm, scipy, matplotlib) inside the commands, so ``harness --help`` and the data commands
answer fast.
"""

from __future__ import annotations

import os

import typer

# litellm must never fetch its price map from the network: users are offline too, sometimes.
os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")

from harness.commands import data as data_cmds  # noqa: E402
from harness.commands import distill as distill_cmds  # noqa: E402
from harness.commands import leaderboard as leaderboard_cmds  # noqa: E402
from harness.commands import models as models_cmds  # noqa: E402
from harness.commands import norms as norms_cmds  # noqa: E402
from harness.commands import outcome as outcome_cmds  # noqa: E402
from harness.commands import run as run_cmds  # noqa: E402
from harness.commands import templates as templates_cmds  # noqa: E402

app = typer.Typer(
    name="harness",
    help="Evaluate LLM agents in the pedestrian-vehicle dynamic game "
    "(Learning social norms enhances compatibility in dynamic human-AI coordination).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.add_typer(data_cmds.app, name="data", help="Recorded games: synthesise, verify, summarise, keyframes.")
app.add_typer(outcome_cmds.app, name="outcome", help="The outcome LSTM (Supp. Note 6): train, evaluate, info.")
app.add_typer(norms_cmds.app, name="norms", help="Norm metrics per frame and the Fig. 3 analysis.")
app.add_typer(templates_cmds.app, name="templates", help="Prompt templates: list, show, render, validate.")
app.add_typer(models_cmds.app, name="models", help="The model registry: list, check.")
app.command("run")(run_cmds.run)
app.add_typer(distill_cmds.app, name="distill", help="Distilled students and imitation agents (Supp. Note 5): from-run, from-data, train, evaluate, info.")
app.add_typer(leaderboard_cmds.app, name="leaderboard")


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
