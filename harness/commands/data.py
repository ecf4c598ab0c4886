"""`harness data ...`: check, summarise and sample keyframes from a trajectory data set.

Commands: ``verify``, ``summary``, ``keyframes`` (this module's owner: the data stage) and
``synth``, ``calibrate`` (the synthetic population; added below, in their marked section).
Heavy imports stay inside the command functions.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import typer

app = typer.Typer(help="Trajectory data: verify, summary, keyframes (docs/data-format.md).",
                  no_args_is_help=True)

_DIR = typer.Argument(..., help="data directory with games.csv and frames.csv",
                      exists=False, file_okay=False)
_CONFIG = typer.Option(None, "--game-config", help="game configuration YAML (default: paper)")
_CACHE = typer.Option(True, "--cache/--no-cache",
                      help="use / write the columnar .cache.npz beside the CSVs")


def _load(path: Path, cache: bool):
    from rich.console import Console

    from harness.data import DataFormatError, load_dataset

    try:
        return load_dataset(path, cache=cache)
    except DataFormatError as exc:
        Console(stderr=True).print(f"[red]data format error:[/red] {exc}", highlight=False)
        raise typer.Exit(2) from None


def _config(path: Path | None):
    from harness.game import load_game_config

    try:
        return load_game_config(path)
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


def _label(ds) -> str:
    return f"{ds.name}{' [SYNTHETIC]' if ds.synthetic else ''}"


@app.command()
def verify(
    path: Path = _DIR,
    tol: float = typer.Option(1e-4, help="absolute tolerance on recorded states (m, m/s)"),
    score_tol: float = typer.Option(1e-3, help="absolute tolerance on recorded scores"),
    max_show: int = typer.Option(50, help="mismatches to print (all are counted)"),
    game_config: Path | None = _CONFIG,
    cache: bool = _CACHE,
) -> None:
    """Re-simulate every game and report each one whose recorded states, terminal frame,
    outcome or scores disagree. Exit code 1 if any mismatch, 2 on a format error."""
    from rich.console import Console

    from harness.data import verify_dataset

    console = Console(highlight=False)
    ds = _load(path, cache)
    rep = verify_dataset(ds, _config(game_config), tol=tol, score_tol=score_tol)
    console.print(f"{_label(ds)}: {rep.n_games} games, checked {', '.join(rep.checked)}")
    if rep.ok:
        console.print("[green]OK[/green]: every game re-simulates exactly as recorded")
        return
    for m in rep.mismatches[:max_show]:
        console.print(f"  {m}")
    if len(rep.mismatches) > max_show:
        console.print(f"  ... {len(rep.mismatches) - max_show} more")
    console.print(f"[red]MISMATCH[/red]: {len(rep.bad_games)} of {rep.n_games} games "
                  f"({len(rep.mismatches)} mismatches)")
    raise typer.Exit(1)


def _fmt(x: float, nd: int = 3) -> str:
    return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


@app.command()
def summary(
    path: Path = _DIR,
    as_json: bool = typer.Option(False, "--json",
                                 help="JSON lines: one per game, then one {\"summary\": ...}"),
    head: int = typer.Option(10, help="games to list in the table (-1 all, 0 none)"),
    game_config: Path | None = _CONFIG,
    cache: bool = _CACHE,
) -> None:
    """Per-game outcome, scores, duration and category (C1-C7), and the population summary
    with the chi-square tests of Methods 4.1."""
    from rich.console import Console
    from rich.table import Table

    from harness.data import game_table, population_summary

    ds = _load(path, cache)
    cfg = _config(game_config)
    table = game_table(ds, cfg)
    pop = population_summary(ds, cfg, table)
    if as_json:
        out = typer.get_text_stream("stdout")
        for row in table.rows():
            out.write(json.dumps(row) + "\n")
        out.write(json.dumps({"summary": pop.to_dict()}) + "\n")
        return
    console = Console(highlight=False)
    rows = table.rows() if head < 0 else table.rows()[:head]
    if rows:
        t = Table(title=f"games ({len(rows)} of {len(ds)})")
        for c in ("game_id", "outcome", "ped_score", "veh_score", "duration_s", "category"):
            t.add_column(c, justify="left" if c in ("game_id", "outcome") else "right")
        for r in rows:
            t.add_row(r["game_id"], r["outcome"], _fmt(r["ped_score"], 2),
                      _fmt(r["veh_score"], 2), _fmt(r["duration_s"], 2), r["category"])
        console.print(t)
    t = Table(title=f"population: {_label(pop)}", show_header=False)
    t.add_column("statistic")
    t.add_column("value", justify="right")
    t.add_row("games", str(pop.n_games))
    t.add_row("synthetic", "yes" if pop.synthetic else "no")
    t.add_row("duration (s)", f"{_fmt(pop.duration_mean_s, 2)} ± {_fmt(pop.duration_sd_s, 2)}")
    t.add_row("mean ped score", _fmt(pop.ped_score_mean, 2))
    t.add_row("mean veh score", _fmt(pop.veh_score_mean, 2))
    for k, v in pop.outcome_shares.items():
        t.add_row(f"outcome {k}", f"{100 * v:.1f}%")
    for k, v in pop.category_shares.items():
        t.add_row(f"category {k}", f"{100 * v:.1f}%")
    for name, res in pop.tests.items():
        if res is None:
            t.add_row(f"{name} vs outcome", "n/a")
        else:
            t.add_row(f"{name} vs outcome",
                      f"χ²({res.dof}) = {res.chi2:.2f}, P = {res.p_value:.3g}, "
                      f"V = {res.cramers_v:.3f} (n = {res.n})")
    console.print(t)


@app.command()
def keyframes(
    path: Path = _DIR,
    count: int = typer.Option(6924, help="keyframes to sample, 1:1:1 (paper: 6,924)"),
    seed: int = typer.Option(0, help="seed of the constant-speed frame choice and the order"),
    out: Path = typer.Option(..., "--out", help="output CSV (game_id, frame, role, kind, ...)"),
    allow_fewer: bool = typer.Option(False, help="write the largest 1:1:1 sample if short"),
    cache: bool = _CACHE,
) -> None:
    """Sample acc / dec / con keyframes 1:1:1 (Methods 4.2) in ONE seeded interleaved order,
    so the first N rows are a 1:1:1 prefix. Exit code 1 if the data cannot supply --count."""
    from harness.data import (
        KeyframeShortageError,
        extract_candidates,
        sample_keyframes,
        write_keyframes,
    )

    ds = _load(path, cache)
    cands = extract_candidates(ds, seed)
    c = cands.counts()
    typer.echo(f"{_label(ds)}: candidates acc {c['acc']}, dec {c['dec']}, con {c['con']}")
    try:
        kfs = sample_keyframes(cands, count, seed, allow_fewer=allow_fewer)
    except KeyframeShortageError as exc:
        typer.echo(f"error: {exc}; use --allow-fewer to write {exc.available}", err=True)
        raise typer.Exit(1) from None
    if len(kfs) < count:
        typer.echo(f"warning: only {len(kfs)} of {count} keyframes available at 1:1:1",
                   err=True)
    write_keyframes(kfs, out)
    per = {k: sum(1 for kf in kfs if kf.kind == k) for k in ("acc", "dec", "con")}
    typer.echo(f"wrote {len(kfs)} keyframes (acc {per['acc']}, dec {per['dec']}, "
               f"con {per['con']}) to {out}")


# ---------------------------------------------------------------------------------------------
# synthetic population: `synth` and `calibrate` are added here by the population contributor
# (they reuse harness.data.summary.population_summary / contingency_test for the targets).
# ---------------------------------------------------------------------------------------------
