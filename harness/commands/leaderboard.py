"""``harness leaderboard RUN_DIR [RUN_DIR ...]``: rank the conditions of open-loop runs.

Heavy imports (numpy, scipy, matplotlib, rich) happen inside the command.
"""

from __future__ import annotations

from pathlib import Path

import typer

app = typer.Typer(
    help="Leaderboard of open-loop runs: p̄C / p̄F vs the human baseline (Fig. 2), "
    "ablation tests (Fig. 5a), action shares (Fig. S9), usage.",
    no_args_is_help=True,
    # options may follow the run directories (the group has no sub-commands)
    context_settings={"allow_interspersed_args": True},
)

_FORMATS = ("table", "md", "csv", "json", "html")


@app.callback(invoke_without_command=True)
def leaderboard(
    run_dirs: list[Path] = typer.Argument(..., help="Run directories (combined, deduplicated), or tournament directories (their rankings, with and without self-play)."),
    sort: str | None = typer.Option(None, "--sort", help="Sort by this column (default: rank): "
                                    "rank, agent, n, pC, pF, dpC, dpF, acc, con, dec, "
                                    "violations, calls, tokens, cost, p50, p95 (or any field of "
                                    "the JSON rows)."),
    fmt: str = typer.Option("table", "--format", help="table | md | csv | json | html."),
    out: Path | None = typer.Option(None, "--out", help="Write to this file instead of stdout."),
    holm: bool = typer.Option(False, "--holm", help="Holm-Bonferroni correction."),
    unpaired: bool = typer.Option(False, "--unpaired", help="Unpaired tests (default: paired)."),
    baseline: str = typer.Option("human", "--baseline", help="Reference agent."),
    n_resamples: int = typer.Option(10_000, "--n-resamples", help="Permutation resamples."),
    seed: int = typer.Option(0, "--seed", help="Seed of every resampling draw."),
) -> None:
    """Rank every model × strategy and reference agent of the given runs."""
    if fmt not in _FORMATS:
        raise typer.BadParameter(f"--format must be one of {', '.join(_FORMATS)}, got {fmt!r}")
    from harness.report import COLUMNS, build_leaderboard, render
    from harness.report.rundir import load_runs
    from harness.report.tournament_dir import is_tournament_dir

    tournaments = [d for d in run_dirs if is_tournament_dir(d)]
    if tournaments:
        if len(tournaments) != len(run_dirs):
            raise typer.BadParameter("give either open-loop run directories or tournament "
                                     f"directories, not both (tournaments: "
                                     f"{', '.join(map(str, tournaments))})")
        _tournaments(tournaments, fmt, out)
        return

    if sort is not None:
        sort = sort_column(sort, COLUMNS)
    try:
        results, decisions, info = load_runs(run_dirs)
        lb = build_leaderboard(
            results, decisions, run_info=info, baseline=baseline, seed=seed,
            n_resamples=n_resamples, holm=holm, paired=not unpaired,
        )
    except (FileNotFoundError, ValueError) as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    if fmt == "table" and out is None:
        from rich.console import Console

        from harness.report.formats import to_rich_table

        console = Console()
        if not console.is_terminal:  # piped: do not squeeze the table into 80 columns
            console = Console(width=220)
        if lb.disclaimer:
            console.print(f"[bold yellow]!! {lb.disclaimer}[/]")
        console.print(to_rich_table(lb, sort, width=console.width))
        return
    text = render(lb, fmt, sort)
    if out is None:
        typer.echo(text, nl=False)
    else:
        out.write_text(text, encoding="utf-8")
        typer.echo(f"wrote {out} ({fmt})", err=True)


#: The ``--sort`` names of the leaderboard's columns (any JSON field name works too).
SORT_NAMES = {"rank": "rank", "agent": "agent", "n": "n_keyframes", "pC": "p_c", "pF": "p_f",
              "dpC": "p_c_diff", "dpF": "p_f_diff", "acc": "acc", "con": "con", "dec": "dec",
              "violations": "violation_rate", "calls": "calls", "tokens": "tokens",
              "cost": "cost_usd", "p50": "latency_p50_s", "p95": "latency_p95_s"}


def sort_column(value: str, columns) -> str:
    """The leaderboard field ``--sort`` names: a :data:`SORT_NAMES` name, spelt loosely
    (``pC``, ``p̄C``, ``p_c``, ``PC``), or a field name; else the usage error with the closest
    name and the list of the names above."""
    import re

    from harness.commands.common import did_you_mean, fail

    if value in columns:
        return value

    def norm(x: str) -> str:
        return re.sub(r"[^a-z0-9]", "", x.lower())

    for name, field_ in SORT_NAMES.items():
        if norm(value) in (norm(name), norm(field_)):
            return field_
    fail(f"--sort {value!r}: not a column{did_you_mean(value, [*SORT_NAMES, *columns])}; "
         f"sort by one of {', '.join(SORT_NAMES)} (or a field of the JSON rows)")


def _tournaments(dirs: list[Path], fmt: str, out: Path | None) -> None:
    """Print (or write) the rankings of tournament directories, rebuilt from their games."""
    from rich.console import Console

    from harness.closedloop.tournament import TournamentError
    from harness.report.closedloop import to_csv, to_html, to_json, to_markdown, to_rich_table
    from harness.report.tournament_dir import tournament_report

    try:
        reps = [tournament_report(d) for d in dirs]
    except TournamentError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    if fmt == "table" and out is None:
        console = Console()
        if not console.is_terminal:
            console = Console(width=160)
        for rep in reps:
            if rep.ranking_pairwise:
                console.print(to_rich_table(rep, pairwise=True))
            console.print(to_rich_table(rep))
        return
    render = {"table": to_markdown, "md": to_markdown, "csv": to_csv, "json": to_json,
              "html": to_html}[fmt]
    text = "\n".join(render(rep) for rep in reps)
    if out is None:
        typer.echo(text, nl=False)
    else:
        out.write_text(text, encoding="utf-8")
        typer.echo(f"wrote {out} ({fmt})", err=True)


def merge(
    run_dirs: list[Path] = typer.Argument(..., help="Run directories: the shards of one run "
                                          "(harness run --shard K/N), or runs of other "
                                          "conditions on the same data and keyframes."),
    out: Path = typer.Option(..., "--out", help="The merged run directory (new)."),
    allow_incomplete: bool = typer.Option(False, "--allow-incomplete", help="Merge a shard "
                                          "set with shards missing (their keyframes are not "
                                          "in the merged run)."),
) -> None:
    """Combine run directories (shards) into one run directory; its leaderboard is that of one
    unsharded run."""
    from harness.api import command_line
    from harness.openloop.merge import merge_run_dirs
    from harness.openloop.rundir import RunDirError

    try:
        path, notes = merge_run_dirs(run_dirs, out, command=command_line(),
                                     allow_incomplete=allow_incomplete)
    except (RunDirError, FileNotFoundError, ValueError) as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    for n in notes:
        typer.echo(f"note: {n}", err=True)
    typer.echo(f"merged {len(run_dirs)} run directories into {path}; "
               f"harness leaderboard {path}", err=True)
