"""The ``harness`` command line: wiring only.

Each command group lives in :mod:`harness.commands` and imports its heavy dependencies (torch,
litellm, scipy, matplotlib) inside the commands, so ``harness --help`` and the data commands
answer fast.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import typer
from typer.core import TyperGroup, TyperOption

try:  # typer >= 0.22 vendors click as typer._click: its exceptions are not click's
    from typer._click import exceptions as cx
except ImportError:  # pragma: no cover - an older typer on plain click
    from click import exceptions as cx
_ABORT = tuple({typer.Abort, getattr(cx, "Abort", typer.Abort)})

# litellm must never fetch its price map from the network: users are offline too, sometimes.
os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")

from harness import exitcodes  # noqa: E402
from harness.commands import cassettes as cassettes_cmds  # noqa: E402
from harness.commands import closedloop as closedloop_cmds  # noqa: E402
from harness.commands import data as data_cmds  # noqa: E402
from harness.commands import distill as distill_cmds  # noqa: E402
from harness.commands import leaderboard as leaderboard_cmds  # noqa: E402
from harness.commands import models as models_cmds  # noqa: E402
from harness.commands import norms as norms_cmds  # noqa: E402
from harness.commands import outcome as outcome_cmds  # noqa: E402
from harness.commands import parse as parse_cmds  # noqa: E402
from harness.commands import policies as policies_cmds  # noqa: E402
from harness.commands import rl as rl_cmds  # noqa: E402
from harness.commands import run as run_cmds  # noqa: E402
from harness.commands import runs as runs_cmds  # noqa: E402
from harness.commands import templates as templates_cmds  # noqa: E402
from harness.commands import web as web_cmds  # noqa: E402
from harness.commands.common import debug, load_env_file, print_error, set_debug  # noqa: E402
from harness.locks import DirectoryLocked  # noqa: E402


class HarnessGroup(TyperGroup):
    """The root command: every refusal is one line ``error: ...`` with an exit code of
    :mod:`harness.exitcodes`, never a traceback unless ``--debug``."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True,
             **extra):
        plain_help(self)
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except cx.NoArgsIsHelpError as exc:  # the help, already printed by rich
            if exc.format_message().strip():
                typer.echo(exc.format_message(), err=True)
            sys.exit(exc.exit_code)
        except cx.UsageError as exc:
            where = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
            print_error(exc.format_message() + where)
            sys.exit(exitcodes.USAGE)
        except cx.ClickException as exc:
            print_error(exc.format_message())
            sys.exit(exc.exit_code)
        except DirectoryLocked as exc:  # another process writes the output directory
            print_error(exc)
            sys.exit(exitcodes.USAGE)
        except _ABORT:
            print_error("aborted")
            sys.exit(exitcodes.INTERRUPTED)
        except Exception as exc:  # noqa: BLE001 - the last line of defence: one line, no traceback
            if debug():
                raise
            print_error(f"{type(exc).__name__}: {exc} (run 'harness --debug ...' for the "
                        "traceback)")
            sys.exit(exit_code_of(exc))
        sys.exit(rv if isinstance(rv, int) and not isinstance(rv, bool) else exitcodes.OK)


#: A bracketed word of a help text that rich would read as a markup tag (``harness[ray]``).
_TAG = re.compile(r"\[(?=[A-Za-z0-9_,.-]*\])")


def plain_help(cmd, done: set | None = None) -> None:
    """The help texts as written: a ``[word]`` is shown, not taken as rich markup
    (``pip install 'harness[ray]'``), and a flag shows no ``<bool>`` type (it takes no
    value). Applied once to every command and option of the tree."""
    done = set() if done is None else done
    if id(cmd) in done:
        return
    done.add(id(cmd))
    if cmd.help:
        cmd.help = _TAG.sub(r"\\[", cmd.help)
    for p in cmd.params:
        if getattr(p, "help", None):
            p.help = _TAG.sub(r"\\[", p.help)
    for sub in getattr(cmd, "commands", {}).values():
        plain_help(sub, done)


def _flag_type(self, ctx):
    """No ``<bool>`` beside a flag (``--offline``, ``--help``) in the help: it takes no value."""
    if getattr(self, "is_flag", False) and self.metavar is None:
        return ""
    return _TYPE_RICH(self, ctx)


_TYPE_RICH = TyperOption.display_type_rich
TyperOption.display_type_rich = _flag_type


def exit_code_of(exc: BaseException) -> int:
    """The exit code of an exception no command handled: invalid input (a value, a key, a
    missing or unreadable file) is a usage error, anything else a failure."""
    if isinstance(exc, ValueError | LookupError | FileNotFoundError | IsADirectoryError
                  | NotADirectoryError | PermissionError):
        return exitcodes.USAGE
    return exitcodes.FAILED


def _version(value: bool) -> None:
    if value:
        from harness import __version__

        typer.echo(f"harness {__version__}")
        raise typer.Exit(exitcodes.OK)


app = typer.Typer(
    name="harness",
    cls=HarnessGroup,
    help="Evaluate LLM agents in the pedestrian-vehicle dynamic game "
    "(Learning social norms enhances compatibility in dynamic human-AI coordination).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", is_eager=True, callback=_version,
                                 help="Print the version and exit."),
    debug_: bool = typer.Option(False, "--debug", help="Show the traceback of an error "
                                "(also HARNESS_DEBUG=1); without it an error is one line."),
    env_file: Path | None = typer.Option(None, "--env-file", help="Read variables (API keys) "
                                         "from this file instead of ./.env; the environment "
                                         "wins over the file."),
) -> None:
    """Evaluate LLM agents in the pedestrian-vehicle dynamic game (Learning social norms
    enhances compatibility in dynamic human-AI coordination).

    Exit codes: 0 ok, 1 a run or check failed, 2 usage error or invalid input, 3 budget stop
    (--max-cost), 130 interrupted. A .env file in the working directory is read at start
    (python-dotenv; HARNESS_NO_DOTENV=1 skips it); its keys are masked like any other.
    """
    set_debug(debug_)
    if env_file is not None:
        load_env_file(env_file, required=True)
    elif os.environ.get("HARNESS_NO_DOTENV", "").strip().lower() not in ("1", "true", "yes"):
        load_env_file(Path.cwd() / ".env")
app.add_typer(data_cmds.app, name="data", help="Recorded games: synthesise, verify, summarise, keyframes.")
app.add_typer(outcome_cmds.app, name="outcome", help="The outcome LSTM (Supp. Note 6): train, evaluate, info.")
app.add_typer(norms_cmds.app, name="norms", help="Norm metrics per frame and the Fig. 3 analysis.")
app.add_typer(templates_cmds.app, name="templates", help="Prompt templates: list, show, render, validate.")
app.add_typer(models_cmds.app, name="models", help="The model registry: list, check.")
app.add_typer(cassettes_cmds.app, name="cassettes", help="Cassettes: check, repair damaged ones.")
app.command("run")(run_cmds.run)
app.add_typer(runs_cmds.app, name="runs", help="Past runs: list (newest first: id, date, data, agents, status, spend), show one.")
app.command("match")(closedloop_cmds.match)
app.command("tournament")(closedloop_cmds.tournament)
app.command("humanai")(closedloop_cmds.humanai)
app.command("parse")(parse_cmds.parse)
app.add_typer(distill_cmds.app, name="distill", help="Distilled students and imitation agents (Supp. Note 5): from-run, from-data, train, evaluate, info.")
app.command("leaderboard", help=leaderboard_cmds.app.info.help)(leaderboard_cmds.leaderboard)
app.command("merge")(leaderboard_cmds.merge)
app.command("play")(web_cmds.play)
app.command("view")(web_cmds.view)
app.add_typer(policies_cmds.app, name="policies", help="The policy registry: list every agent name.")
app.add_typer(rl_cmds.app, name="rl", help="RL-Base / RL-HSN (Supp. Note 7): train, figure, info.")


def main() -> None:
    """Console-script entry point."""
    app(prog_name="harness")


if __name__ == "__main__":
    main()
