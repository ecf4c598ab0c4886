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

from harness import exitcodes
from harness.commands.common import fail

app = typer.Typer(help="Trajectory data: verify, summary, keyframes (docs/data-format.md).",
                  no_args_is_help=True)

_DIR = typer.Argument(..., help="data directory with games.csv and frames.csv",
                      exists=False, file_okay=False)
_CONFIG = typer.Option(None, "--game-config", help="game configuration YAML (default: paper)")
#: Accepted and ignored: the loader keeps no cache any more (docs/decisions.md "Data").


def _load(path: Path, config=None):
    """The data set at ``path``, checked against ``config`` (default: the paper's game)."""
    from harness.data import DataFormatError, load_dataset
    from harness.game import DEFAULT_CONFIG

    try:
        return load_dataset(path, config=config or DEFAULT_CONFIG)
    except (DataFormatError, OSError) as exc:
        fail(exc)


def _config(path: Path | None):
    from harness.game import load_game_config

    try:
        return load_game_config(path)
    except (ValueError, OSError) as exc:
        fail(f"--game-config: {exc}")


def _label(ds) -> str:
    return f"{ds.name}{' [SYNTHETIC]' if ds.synthetic else ''}"


@app.command()
def verify(
    path: Path = _DIR,
    tol: float = typer.Option(1e-4, help="absolute tolerance on recorded states (m, m/s)"),
    score_tol: float = typer.Option(1e-3, help="absolute tolerance on recorded scores"),
    max_show: int = typer.Option(50, help="mismatches to print (all are counted)"),
    game_config: Path | None = _CONFIG,
) -> None:
    """Re-simulate every game and report each one whose recorded states, terminal frame,
    outcome or scores disagree. Exit code 1 if any mismatch, 2 on a format error."""
    from rich.console import Console

    from harness.data import verify_dataset

    console = Console(highlight=False)
    cfg = _config(game_config)
    ds = _load(path, cfg)
    rep = verify_dataset(ds, cfg, tol=tol, score_tol=score_tol)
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
    raise typer.Exit(exitcodes.FAILED)


def _fmt(x: float, nd: int = 3) -> str:
    return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


@app.command()
def summary(
    path: Path = _DIR,
    as_json: bool = typer.Option(False, "--json",
                                 help="JSON lines: one per game, then one {\"summary\": ...}"),
    head: int = typer.Option(10, help="games to list in the table (-1 all, 0 none)"),
    game_config: Path | None = _CONFIG,
) -> None:
    """Per-game outcome, scores, duration and category (C1-C7), and the population summary
    with the chi-square tests of Methods 4.1."""
    from rich.console import Console
    from rich.table import Table

    from harness.data import game_table, population_summary

    cfg = _config(game_config)
    ds = _load(path, cfg)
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
    t.add_row("abandoned (counted, not analysed)", str(pop.n_abandoned))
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
) -> None:
    """Sample acc / dec / con keyframes 1:1:1 (Methods 4.2) in ONE seeded interleaved order,
    so the first N rows are a 1:1:1 prefix. Exit code 1 if the data cannot supply --count."""
    from harness.data import (
        KeyframeShortageError,
        extract_candidates,
        sample_keyframes,
        write_keyframes,
    )

    ds = _load(path)
    cands = extract_candidates(ds, seed)
    c = cands.counts()
    typer.echo(f"{_label(ds)}: candidates acc {c['acc']}, dec {c['dec']}, con {c['con']}")
    try:
        kfs = sample_keyframes(cands, count, seed, allow_fewer=allow_fewer)
    except KeyframeShortageError as exc:
        fail(f"{exc}; use --allow-fewer to write {exc.available}", exitcodes.FAILED)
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


def _population_dirs(path: Path) -> tuple[Path, Path | None]:
    """(human-human dir, human-robot dir or None) of a `synth` output or a single data dir."""
    if (path / "human-human" / "games.csv").is_file():
        hr = path / "human-robot"
        return path / "human-human", hr if (hr / "games.csv").is_file() else None
    return path, None


@app.command()
def synth(
    out: Path = typer.Option(..., "--out", help="output directory (gets human-human/ and "
                                                "human-robot/ data sets)"),
    seed: int = typer.Option(0, help="seed of the whole population (traits, schedule, noise)"),
    groups: int = typer.Option(32, min=1, help="groups of three participants (paper: 32)"),
    states: bool = typer.Option(True, "--states/--no-states",
                                help="write the recorded states ped_x, ped_v, veh_y, veh_v"),
) -> None:
    """Play the full protocol of Methods 4.1 with the synthetic human-proxy population
    (docs/population.md): 32 groups x 108 trials, one human-human and one human-robot game
    per trial. Writes OUT/human-human (the default data set) and OUT/human-robot, each with
    dataset.json marked synthetic, and OUT/participants.csv (latent traits)."""
    import csv

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from harness.data import write_dataset
    from harness.population import generate_population

    console = Console(stderr=True, highlight=False)
    n_games = 2 * 108 * groups
    with Progress("[progress.description]{task.description}", BarColumn(),
                  MofNCompleteColumn(), TimeElapsedColumn(), console=console,
                  transient=False) as bar:
        task = bar.add_task(f"playing {n_games} games", total=n_games)
        pop = generate_population(seed, groups,
                                  progress=lambda done, total: bar.update(task, completed=done))
        bar.update(task, completed=n_games)
        wtask = bar.add_task("writing", total=2)
        for sub, ds in (("human-human", pop.human_human), ("human-robot", pop.human_robot)):
            write_dataset(ds, out / sub, include_states=states, info=ds.info)
            bar.advance(wtask)
    with (out / "participants.csv").open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        tr = pop.traits.as_dict()
        w.writerow(["participant", "cohort", *tr])
        for i, pid in enumerate(pop.participants.tolist()):
            w.writerow([pid, pop.cohorts[i], *(f"{float(v[i]):.6g}" for v in tr.values())])
    typer.echo(f"wrote {len(pop.human_human)} human-human games to {out / 'human-human'} and "
               f"{len(pop.human_robot)} human-robot games to {out / 'human-robot'} "
               f"(SYNTHETIC, seed {seed})")


@app.command()
def calibrate(
    path: Path | None = typer.Argument(None, help="a `synth` output directory (or one data "
                                                  "set); omit with --synth"),
    in_process: bool = typer.Option(False, "--synth", help="generate in memory instead"),
    seed: int = typer.Option(0, help="seed for --synth"),
    groups: int = typer.Option(32, min=1, help="groups for --synth (paper: 32)"),
    loose: bool | None = typer.Option(None, "--loose/--strict",
                                      help="wider bounds (default: loose below 32 groups)"),
    as_json: bool = typer.Option(False, "--json", help="print the report as JSON"),
) -> None:
    """Compare a population with the paper's figures (docs/population.md "Calibration"): each
    target beside the achieved value. Exit code 1 if any target misses."""
    from rich.console import Console
    from rich.table import Table

    from harness.population.calibrate import calibration_report, format_report

    if in_process:
        from harness.population import generate_population
        from harness.ui import console, progress_task

        with progress_task(console(), f"playing {2 * 108 * groups:,} games",
                           unit="games") as update:
            pop = generate_population(seed, groups, progress=update)
        hh, hr = pop.human_human, pop.human_robot
    elif path is None:
        fail("give a data directory or --synth")
    else:
        hh_dir, hr_dir = _population_dirs(path)
        hh = _load(hh_dir)
        hr = _load(hr_dir) if hr_dir is not None else None
    if loose is None:
        loose = len(hh) < 3456
    rep = calibration_report(hh, hr, loose=loose)
    if as_json:
        typer.echo(json.dumps({"ok": rep.ok, "targets": [
            {"name": t.name, "paper": t.paper, "lo": t.lo, "hi": t.hi, "value": t.value,
             "ok": t.ok} for t in rep.targets], "stats": rep.stats}, default=float))
    else:
        console = Console(highlight=False)
        t = Table(title=f"calibration: {_label(hh)} ({len(hh)} games"
                        f"{', loose bounds' if loose else ''})")
        for c in ("target", "paper", "bounds", "achieved", ""):
            t.add_column(c, justify="left" if c in ("target", "") else "right")
        for name, paper, bounds, val, ok in format_report(rep):
            t.add_row(name, paper, bounds, val, "[green]ok[/green]" if ok == "ok"
                      else "[red]MISS[/red]")
        console.print(t)
        if rep.ok:
            console.print("[green]all targets met[/green]")
        else:
            console.print(f"[red]{len(rep.misses)} target(s) missed:[/red] "
                          + "; ".join(m.name for m in rep.misses))
    if not rep.ok:
        raise typer.Exit(exitcodes.FAILED)
