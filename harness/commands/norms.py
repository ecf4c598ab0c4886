"""`harness norms ...`: per-frame norm metrics and the Fig. 3 analysis (Methods 4.3,
Results 2.3). Heavy imports stay inside the command functions."""

from __future__ import annotations

from pathlib import Path

import typer

from harness.commands.common import fail

app = typer.Typer(help="Norm metrics (entropy, cumulative entropy, SVO) per frame and the "
                       "Fig. 3 analysis (docs/norms.md).", no_args_is_help=True)

_MODEL = typer.Option(None, "--model", help="outcome model directory (default: shipped model)")
_CACHE = typer.Option(None, "--cache-dir",
                      help="cache of recorded frames' outcome probabilities (per data + model "
                           "hash; default: the user cache directory, shared with harness run)")
_NO_CACHE = typer.Option(False, "--no-cache", help="do not read or write the cache")


def recorded_outcomes(ds, model, cache_dir: Path | None, no_cache: bool = False):
    """The recorded frames' outcome probabilities, from the one cache location (the user cache
    directory unless given), with a progress bar when they must be computed."""
    from harness.commands.common import outcome_progress
    from harness.norms.metrics import RecordedOutcomes
    from harness.paths import cache_dir as user_cache

    d = None if no_cache else (cache_dir or user_cache() / "outcomes")
    with outcome_progress(ds, model, d) as update:
        return RecordedOutcomes(ds, model, d, progress=update)


def _load(data_dir: Path, model_dir: Path | None):
    from harness.data import DataFormatError, load_dataset
    from harness.norms.outcome_model import load_outcome_model
    from harness.ui import console

    try:  # a spinner (nothing is left on the screen, so a refusal stays one line)
        with console().status(f"reading {data_dir} ..."):
            ds = load_dataset(data_dir)
    except (DataFormatError, OSError) as exc:
        fail(exc)
    try:
        model = load_outcome_model(model_dir)
    except (OSError, ValueError) as exc:
        fail(f"--model: {exc}")
    return ds, model


@app.command()
def frames(
    data_dir: Path = typer.Argument(..., help="data directory (games.csv + frames.csv)"),
    out: Path = typer.Option(..., "--out", help="CSV file to write"),
    games: str | None = typer.Option(None, "--games", help="comma-separated game ids "
                                                           "(default: all)"),
    model_dir: Path | None = _MODEL,
    cache_dir: Path | None = _CACHE,
    no_cache: bool = _NO_CACHE,
) -> None:
    """Write p_ped, p_veh, p_col, entropy, cum_entropy, svo_ped, svo_veh, svo_sum per frame."""
    import numpy as np

    from harness.norms.metrics import RecordedOutcomes, frames_table, write_frames_csv
    from harness.ui import console, progress_task

    ds, model = _load(data_dir, model_dir)
    ids = [g.strip() for g in games.split(",") if g.strip()] if games else None
    if ids:
        try:
            ds = ds.subset(np.array([ds.index_of(g) for g in ids], np.int64))
        except KeyError as exc:
            fail(f"--games: {data_dir}: {exc.args[0]}")
        with progress_task(console(), f"outcome model on {len(ids)} games",
                           unit="windows") as update:
            rec = RecordedOutcomes(ds, model, None, progress=update)
    else:
        rec = recorded_outcomes(ds, model, cache_dir, no_cache)
    table = frames_table(ds, model, None, recorded=rec)
    with console().status(f"writing {out} ({len(table['frame']):,} frames) ..."):
        write_frames_csv(table, out)
    typer.echo(f"wrote {out}: {len(table['frame'])} frames of "
               f"{len(ids) if ids else len(ds)} games (model {model.hash[:12]})")


@app.command()
def analyze(
    data_dir: Path = typer.Argument(..., help="data directory (games.csv + frames.csv)"),
    out: Path = typer.Option(..., "--out", help="output directory"),
    model_dir: Path | None = _MODEL,
    points: int = typer.Option(50, help="normalised-time resampling points"),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="write the PNG figures"),
    cache_dir: Path | None = _CACHE,
    no_cache: bool = _NO_CACHE,
) -> None:
    """The analysis of Fig. 3: curves per category, cumulative entropy, vehicle-first shares."""
    from harness.norms.analysis import ANALYZE_STEPS, DATA_FILES, PLOT_FILES, write_analysis
    from harness.norms.analysis import analyze as run_analysis
    from harness.ui import console, progress_task

    ds, model = _load(data_dir, model_dir)
    rec = recorded_outcomes(ds, model, cache_dir, no_cache)
    con = console()
    with progress_task(con, "Fig. 3 analysis", ANALYZE_STEPS, "steps") as update:
        a = run_analysis(ds, model, points, recorded=rec, progress=update)
    n_files = len(DATA_FILES) + (len(PLOT_FILES) if plots else 0)
    with progress_task(con, f"writing {out}", n_files, "files") as update:
        files = write_analysis(a, out, plots, progress=update)
    from harness.norms.analysis import FINDING_TITLES

    for k, v in a.findings.items():
        typer.echo(f"{'yes' if v.get('holds') else 'no ':>3}  "
                   f"{FINDING_TITLES.get(k, k.replace('_', ' '))}")
    typer.echo(f"wrote {len(files)} files to {out}"
               + (" (data are SYNTHETIC)" if ds.synthetic else ""))
