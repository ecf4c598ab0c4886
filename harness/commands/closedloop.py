"""``harness match``, ``harness tournament``, ``harness humanai``: closed-loop games between
policies (Methods 4.4). Wiring only: :mod:`harness.closedloop` plays, :mod:`harness.stats` and
:mod:`harness.report` summarise."""

from __future__ import annotations

from pathlib import Path

import typer

from harness.closedloop.llm import LLMOptions
from harness.commands import llmopts
from harness.commands.common import choice, print_error
from harness.exitcodes import FAILED as EXIT_FAILED
from harness.exitcodes import USAGE as EXIT_USAGE


def _llm_opts(outcome_model, paper_threshold, **llm_options) -> LLMOptions:
    """The closed loop's :class:`LLMOptions` from the shared LLM options
    (:mod:`harness.commands.llmopts`), a usage error when one is invalid."""
    from pydantic import ValidationError

    try:
        return LLMOptions(outcome_model=outcome_model, paper_threshold=paper_threshold,
                          **llmopts.as_llm_config(llmopts.llm_values(**llm_options)))
    except ValidationError as exc:
        raise _fail(ValueError("; ".join(
            f"--{'-'.join(str(x) for x in e['loc']).replace('_', '-')}: {e['msg']}"
            for e in exc.errors()))) from None


_OUTCOME = typer.Option(None, "--outcome-model", help="Outcome model directory (llm: policies "
                        "need it for the snapshot's cumulative entropy).")
_PAPER_THR = typer.Option(False, "--paper-threshold", help="Render the paper's 5.27 threshold.")
_DRY_RUN = typer.Option(False, "--dry-run", help="Plan only: games, LLM calls (an upper "
                        "bound), tokens, USD and time; nothing played, nothing written.")
_QUIET = typer.Option(False, "--quiet", help="No preflight, progress or usage table.")
#: A command's ``llm`` parameter: :func:`_with_llm_options` puts these options in its place.
_LLM = None
#: The options of the one LLM configuration (:mod:`harness.commands.llmopts`) and the prompts'
#: outcome model: ``(name, type, typer option)``, declared once for every closed-loop command.
_LLM_PARAMS = (
    ("registry", Path | None, llmopts.REGISTRY), ("templates", Path | None, llmopts.TEMPLATES),
    ("cassettes", Path | None, llmopts.CASSETTES), ("record_mode", str, llmopts.RECORD_MODE),
    ("offline", bool, llmopts.OFFLINE), ("no_cache", bool, llmopts.NO_CACHE),
    ("concurrency", int | None, llmopts.CONCURRENCY),
    ("max_cost", float | None, llmopts.MAX_COST),
    ("allow_unpriced", bool, llmopts.ALLOW_UNPRICED),
    ("strict_protocol", bool, llmopts.STRICT_PROTOCOL), ("no_check", bool, llmopts.NO_CHECK),
    ("llm_backend", str | None, llmopts.LLM_BACKEND),
    ("outcome_model", Path | None, _OUTCOME), ("paper_threshold", bool, _PAPER_THR),
)


def _with_llm_options(fn):
    """The command ``fn`` with :data:`_LLM_PARAMS` as options in place of its ``llm``
    parameter, which receives the :class:`LLMOptions` they make (typer reads the signature)."""
    import functools
    import inspect

    sig = inspect.signature(fn, eval_str=True)
    params = [p for p in sig.parameters.values() if p.name != "llm"]
    params += [inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=opt,
                                 annotation=ann) for name, ann, opt in _LLM_PARAMS]

    @functools.wraps(fn)
    def command(*args, **kw):
        llm_kw = {name: kw.pop(name) for name, _ann, _opt in _LLM_PARAMS}
        return fn(*args, llm=_llm_opts(**llm_kw), **kw)

    command.__signature__ = sig.replace(parameters=params)
    command.__annotations__ = {p.name: p.annotation for p in params}
    return command


def _display(quiet: bool):
    """The rich display (preflight, progress and usage on stderr; ``--quiet``: none)."""
    from harness.commands.display import RichDisplay

    return RichDisplay(_console(stderr=True), quiet=quiet)


def _console(stderr: bool = False, quiet: bool = False):
    """A rich console; logs and pipes get a wide one instead of 80 squeezed columns."""
    from rich.console import Console

    c = Console(stderr=stderr, quiet=quiet)
    return c if c.is_terminal else Console(stderr=stderr, quiet=quiet, width=160)


def _fail(exc: BaseException) -> typer.Exit:
    print_error(exc)
    return typer.Exit(EXIT_USAGE)


@_with_llm_options
def match(
    ped: str = typer.Argument(..., help="The pedestrian's policy (e.g. robot-neutral)."),
    veh: str = typer.Argument(..., help="The vehicle's policy."),
    games: int = typer.Option(100, "--games", min=1, help="Games per role assignment."),
    seed: int = typer.Option(0, "--seed", help="Seeds the initial conditions and the policies."),
    conditions: str = typer.Option("paper", "--conditions", help="paper (the nine Table S3 "
                                   "conditions) | uniform (Supp. Note 1.3's ranges)."),
    swap: bool = typer.Option(False, "--swap", help="Also play the swapped role assignment."),
    out: Path | None = typer.Option(None, "--out", help="Write the games as data sets here "
                                    "(one directory per assignment)."),
    llm: LLMOptions = _LLM,
    dry_run: bool = _DRY_RUN, quiet: bool = _QUIET,
) -> None:
    """Play A (pedestrian) against B (vehicle): complete games, written in the data format."""
    from harness.api import PlayFailed
    from harness.api import match as play_match
    from harness.closedloop.matches import CONDITION_SETS
    from harness.locks import DirectoryLocked

    conditions = choice("--conditions", conditions, tuple(CONDITION_SETS))
    display = _display(quiet)
    try:
        res = play_match(ped, veh, games=games, seed=seed, conditions=conditions, swap=swap,
                         out=out, llm=llm, display=display, dry_run=dry_run,
                         log=display.err.print)
    except PlayFailed as exc:  # the play failed: exit 1, as a failed condition of `harness run`
        print_error(exc)
        raise typer.Exit(EXIT_FAILED) from None
    except (ValueError, KeyError, FileNotFoundError, DirectoryLocked) as exc:
        raise _fail(exc) from None
    if dry_run:
        raise typer.Exit(0)
    if res.results:
        _console().print(_match_table(res.results, conditions, seed))
    if res.stats is not None and res.stats.budget_stop is not None:
        raise _stopped(display, res.stats.budget_stop, f"{len(res.results)} of {res.planned} "
                       "role assignments played and kept")


def _match_table(results, conditions: str, seed: int):
    """The summary of every role assignment played (a rich table)."""
    from rich.table import Table

    table = Table(title=f"match ({conditions} initial conditions, seed {seed})")
    for col in ("pedestrian", "vehicle", "games", "ped score", "veh score", "total",
                "collisions", "timeouts", "ped first"):
        table.add_column(col)
    for r in results:
        sm = r.summary()
        table.add_row(r.ped, r.veh, str(sm["games"]), f"{sm['ped_score']:.2f}",
                      f"{sm['veh_score']:.2f}", f"{sm['total_score']:.2f}",
                      f"{100 * sm['collision_share']:.1f}%", f"{100 * sm['timeout_share']:.1f}%",
                      f"{100 * sm['ped_first_share']:.1f}%")
    return table


@_with_llm_options
def tournament(
    policies: list[str] = typer.Argument(..., help="Policies (registry names)."),
    games: int = typer.Option(1000, "--games", min=1, help="Games per ordered pairing "
                              "(Methods 4.4: 1,000)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the initial conditions and policies."),
    conditions: str = typer.Option("uniform", "--conditions", help="uniform | paper."),
    no_self_play: bool = typer.Option(False, "--no-self-play", help="Skip A-vs-A pairings."),
    out: Path | None = typer.Option(None, "--out", help="Output directory (default: derived "
                                    "from the configuration, so the same command resumes)."),
    quiet: bool = _QUIET,
    llm: LLMOptions = _LLM,
    dry_run: bool = _DRY_RUN,
    backend: str = typer.Option("local", "--backend", help="local | ray: every pairing a Ray "
                                "task (pip install 'harness[ray]'; not for LLM policies)."),
    address: str | None = typer.Option(None, "--address", help="Ray cluster to join (e.g. "
                                       "auto; default: a local instance). With --backend ray."),
) -> None:
    """The round robin of Methods 4.4: every ordered pairing, self-play included."""
    from pydantic import ValidationError

    from harness.api import tournament as play_tournament
    from harness.closedloop.matches import CONDITION_SETS
    from harness.closedloop.tournament import TournamentConfig, TournamentError
    from harness.locks import DirectoryLocked
    from harness.openloop.accounting import BudgetExceeded
    from harness.report.closedloop import to_rich_table

    conditions = choice("--conditions", conditions, tuple(CONDITION_SETS))
    backend = choice("--backend", backend, ("local", "ray"))
    names = [p for n in policies for p in n.split(",") if p.strip()]
    display = _display(quiet)
    try:
        cfg = TournamentConfig(policies=tuple(names), games=games, seed=seed,
                               conditions=conditions, self_play=not no_self_play)
        res = play_tournament(cfg, out=out, backend=backend, address=address, llm=llm,
                              display=display, dry_run=dry_run, log=display.err.print)
    except ValidationError as exc:
        raise _fail(ValueError("; ".join(
            f"{'.'.join(str(x) for x in e['loc'])}: {e['msg']}" for e in exc.errors()))) from None
    except BudgetExceeded as exc:
        raise _stopped(display, exc, "the pairings played are kept in the tournament "
                       "directory's games.csv; no report; the same command resumes") from None
    except (ValueError, KeyError, FileNotFoundError, TournamentError, ImportError,
            DirectoryLocked) as exc:
        raise _fail(exc) from None
    if dry_run:
        raise typer.Exit(0)
    if res.report.ranking_pairwise:
        _console().print(to_rich_table(res.report, pairwise=True))
    _console().print(to_rich_table(res.report))
    display.err.print("reports: " + ", ".join(res.paths))


@_with_llm_options
def humanai(
    policies: list[str] = typer.Argument(..., help="Policies (registry names)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the participants and trial orders."),
    data: Path | None = typer.Option(None, "--data", help="Data set of the human-human "
                                     "baseline Hum. (default: the synthetic population)."),
    out: Path | None = typer.Option(None, "--out", help="Output directory."),
    llm: LLMOptions = _LLM,
    dry_run: bool = _DRY_RUN, quiet: bool = _QUIET,
) -> None:
    """Simulated human-AI evaluation (Fig. 4a): 24 new synthetic participants play every
    policy in the full factorial (policy x role x position x speed)."""
    from harness.api import humanai as play_humanai
    from harness.locks import DirectoryLocked
    from harness.openloop.accounting import BudgetExceeded
    from harness.report.closedloop import to_rich_table

    names = [p for n in policies for p in n.split(",") if p.strip()]
    display = _display(quiet)
    try:
        res = play_humanai(names, seed=seed, data=data, out=out, llm=llm, display=display,
                           dry_run=dry_run, log=display.err.print)
    except BudgetExceeded as exc:
        raise _stopped(display, exc, "the evaluation plays as one batch: no trial was "
                       "complete, nothing is written; the answers so far are in the "
                       "cassettes (a rerun replays them)") from None
    except (ValueError, KeyError, FileNotFoundError, DirectoryLocked) as exc:
        raise _fail(exc) from None
    if dry_run:
        raise typer.Exit(0)
    _console().print(to_rich_table(res.report))
    display.err.print("reports: " + ", ".join(res.paths))


def _stopped(display, exc: BaseException, kept: str) -> typer.Exit:
    """``--max-cost`` was reached (the usage table was shown): what is kept, exit 3."""
    from rich.markup import escape

    from harness.exitcodes import BUDGET

    display.err.print(f"[yellow]stopped:[/] {escape(str(exc))}; {escape(kept)}",
                      soft_wrap=True, highlight=False)
    return typer.Exit(BUDGET)
