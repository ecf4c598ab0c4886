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
    from harness.norms.metrics import RecordedOutcomes
    from harness.paths import cache_dir as user_cache
    from harness.ui import console, progress_task

    d = None if no_cache else (cache_dir or user_cache() / "outcomes")
    if RecordedOutcomes.cached(ds, model, d):
        return RecordedOutcomes(ds, model, d)
    con = console()
    con.print(f"outcome model on the {int(ds.offsets[-1]):,} recorded frames of {ds.name} "
              f"(once; cached in {d})" if d else "outcome model on the recorded frames")
    with progress_task(con, "recorded frames", unit="windows") as update:
        return RecordedOutcomes(ds, model, d, progress=update)


def _load(data_dir: Path, model_dir: Path | None):
    from harness.data import DataFormatError, load_dataset
    from harness.norms.outcome_model import load_outcome_model

    try:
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
    from harness.norms.metrics import frames_table, write_frames_csv

    ds, model = _load(data_dir, model_dir)
    ids = [g.strip() for g in games.split(",") if g.strip()] if games else None
    rec = None if (no_cache or ids) else recorded_outcomes(ds, model, cache_dir)
    try:
        table = frames_table(ds, model, ids, recorded=rec)
    except KeyError as exc:
        fail(f"{data_dir}: {exc.args[0]}")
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
    from harness.norms.analysis import analyze as run_analysis
    from harness.norms.analysis import write_analysis

    ds, model = _load(data_dir, model_dir)
    rec = recorded_outcomes(ds, model, cache_dir, no_cache)
    a = run_analysis(ds, model, points, recorded=rec)
    files = write_analysis(a, out, plots)
    for k, v in a.findings.items():
        typer.echo(f"{'yes' if v.get('holds') else 'no ':>3}  {k.replace('_', ' ')}")
    typer.echo(f"wrote {len(files)} files to {out}"
               + (" (data are SYNTHETIC)" if ds.synthetic else ""))
