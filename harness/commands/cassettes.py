"""`harness cassettes`: check and repair recorded exchanges (docs/providers.md, "Damaged
cassettes"). Wiring only: :mod:`harness.providers.cassette_repair` does the work."""

from __future__ import annotations

from pathlib import Path

import typer

from harness import exitcodes

app = typer.Typer(help="Cassettes: check them, repair damaged ones.", no_args_is_help=True)


def _files(paths: list[Path]) -> list[Path]:
    """The cassettes named: files as given, directories' *.jsonl.gz (and plain *.jsonl)."""
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            names = {f.name.removesuffix(".gz").removesuffix(".jsonl")
                     for f in [*p.glob("*.jsonl.gz"), *p.glob("*.jsonl")]}
            out += [p / f"{n}.jsonl.gz" for n in sorted(names)]
        elif not p.name.endswith((".jsonl.gz", ".jsonl")):
            typer.echo(f"error: {p}: not a cassette (a cassette is MODEL.jsonl.gz, or a "
                       "directory of them)", err=True)
            raise typer.Exit(exitcodes.USAGE)
        elif p.exists() or p.with_name(p.name.removesuffix(".gz")).exists():
            out.append(p)
        else:
            typer.echo(f"error: {p}: no such cassette", err=True)
            raise typer.Exit(exitcodes.USAGE)
    return out


@app.command("check")
def check(
    paths: list[Path] = typer.Argument(None, help="Cassette files or directories (default: "
                                       "$HARNESS_CASSETTE_DIR or the user's cassettes)"),
) -> None:
    """Read every record of the cassettes; exit 1 when one is damaged (nothing is changed)."""
    from harness.providers.cassette import default_cassette_dir
    from harness.providers.cassette_repair import check_cassette

    bad = 0
    for f in _files(paths or [default_cassette_dir()]):
        report = check_cassette(f)
        bad += bool(report.dropped or report.plain_dropped)
        for line in report.lines():
            typer.echo(line)
    if bad:
        typer.echo(f"{bad} damaged cassette(s): run 'harness cassettes repair FILE'", err=True)
        raise typer.Exit(exitcodes.FAILED)


@app.command("repair")
def repair(
    paths: list[Path] = typer.Argument(..., help="Cassette files (or directories) to repair"),
) -> None:
    """Keep the sound records of damaged cassettes, drop the rest and say which; the original
    is kept beside it as <name>.damaged."""
    from harness.providers.cassette_repair import repair_cassette

    for f in _files(paths):
        report = repair_cassette(f)
        if report.sound and report.backup is None:
            typer.echo(f"{f}: sound ({report.kept} records); nothing to repair")
            continue
        for line in report.lines():
            typer.echo(line.replace(" sound", " kept", 1) if line.startswith(str(f)) else line)
