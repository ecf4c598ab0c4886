"""`harness outcome ...`: train, evaluate and inspect the outcome model (Supp. Note 6).

Heavy imports (torch, numpy, rich) stay inside the command functions.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from harness.commands.common import fail

app = typer.Typer(help="Outcome prediction model (Supp. Note 6): train, evaluate, info "
                       "(docs/outcome-model.md).", no_args_is_help=True)

_MODEL = typer.Option(None, "--model", help="model directory (default: the shipped model)")


def _load_data(path: Path):
    from harness.data import DataFormatError, load_dataset

    try:
        return load_dataset(path)
    except (DataFormatError, OSError) as exc:
        fail(exc)


def _load_model(path: Path | None):
    from harness.norms.outcome_model import load_outcome_model

    try:
        return load_outcome_model(path)
    except (OSError, ValueError) as exc:
        fail(f"--model: {exc}")


def _default_data() -> Path | None:
    """The default synthetic population (in the user data directory) if it is generated."""
    from harness.openloop.session import default_data_path

    path = default_data_path()
    return path if (path / "frames.csv").is_file() else None


@app.command()
def train(
    data_dir: Path = typer.Argument(..., help="data directory (games.csv + frames.csv)"),
    out: Path = typer.Option(..., "--out", help="model directory to write"),
    epochs: int = typer.Option(25, help="training epochs (paper: 25)"),
    thin: int = typer.Option(8, help="keep every k-th frame of each training game as a window "
                                     "end (1 = all frames; see docs/outcome-model.md)"),
    seed: int = typer.Option(42, help="seed of split, shuffling, init and dropout"),
    val_frac: float = typer.Option(0.2, help="held-out fraction of games"),
    threads: int = typer.Option(2, help="torch.set_num_threads"),
    deterministic: bool = typer.Option(
        True, "--deterministic/--no-deterministic",
        help="torch.use_deterministic_algorithms(True) while training"),
) -> None:
    """Train on a data set's games (timeouts excluded) and write weights, scaler, metadata."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from harness.norms.training import train_outcome_model

    console = Console()
    ds = _load_data(data_dir)
    console.print(f"data: {ds.name}{' [SYNTHETIC]' if ds.synthetic else ''}: {len(ds)} games, "
                  f"{int(ds.offsets[-1])} frames; epochs {epochs}, thin {thin}")
    with Progress(TextColumn("[bold]epoch {task.fields[ep]}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("loss {task.fields[loss]:.4f}"), TimeElapsedColumn(),
                  TimeRemainingColumn(), console=console) as prog:
        task = prog.add_task("train", total=None, ep=0, loss=float("nan"))

        def on_step(ep: int, step: int, steps: int, loss: float) -> None:
            if step == 0 and ep == 0:
                prog.update(task, total=steps * epochs)
            prog.update(task, advance=1, ep=f"{ep + 1}/{epochs}", loss=loss)

        model, res = train_outcome_model(ds, epochs=epochs, thin=thin, seed=seed,
                                         val_frac=val_frac, threads=threads, on_step=on_step,
                                         deterministic=deterministic)
    model.metadata["data_dir"] = str(data_dir)
    model.save(out)
    m = model.metadata["metrics"]
    console.print(f"wrote {out} (model hash {model.hash[:12]}) in {res.seconds:.0f} s")
    if m:
        console.print(f"held-out: accuracy {m['overall']['accuracy']:.3f}, log-loss (T=4) "
                      f"{m['overall']['log_loss_T4']:.3f}, last 1 s accuracy "
                      f"{m['last_1s']['accuracy']:.3f}")
    console.print(f"v_mean {model.v_mean:.3f} m/s; entropy threshold "
                  f"{model.metadata['entropy_threshold']} (paper 5.27)")


@app.command()
def evaluate(
    data_dir: Path | None = typer.Argument(None, help="data directory (default: the model's "
                                                      "training data / the synthetic data)"),
    model_dir: Path | None = _MODEL,
    json_out: Path | None = typer.Option(None, "--json", help="also write the metrics as JSON"),
    cache_dir: Path | None = typer.Option(None, "--cache-dir", help="cache of recorded frames' "
                                          "outcome probabilities (default: the user cache "
                                          "directory, shared with harness run)"),
    no_cache: bool = typer.Option(False, "--no-cache", help="do not read or write the cache"),
) -> None:
    """Held-out accuracy, log-loss and calibration (ECE) by time before the end of the game."""
    import numpy as np
    from rich.console import Console
    from rich.table import Table

    from harness.norms.training import evaluate_probs, ids_hash, outcome_labels, split_games

    console = Console()
    model = _load_model(model_dir)
    if data_dir is None:
        d = model.metadata.get("data_dir")
        data_dir = Path(d) if d and Path(d).is_dir() else _default_data()
        if data_dir is None:
            fail("no DATA_DIR given and none known (the model's metadata names none and the "
                 "default synthetic population is not generated)")
    ds = _load_data(data_dir)
    labels = outcome_labels(ds.simulate().outcome)
    split = model.metadata.get("split", {})
    same = model.metadata.get("dataset", {}).get("content_hash") == ds.content_hash()
    which = "all games (not the training data set)"
    games = np.flatnonzero(labels >= 0)
    if same and split:
        _, held = split_games(ds.game_id, labels >= 0, split["seed"], split["val_frac"])
        if ids_hash(ds.game_id[held]) == split.get("heldout_ids_hash"):
            games, which = held, "held-out games of the training split"
    from harness.commands.norms import recorded_outcomes

    # the recorded frames' probabilities at T = 4 (model.predict_dataset), from the one cache
    # that harness run and harness norms fill; a progress bar when they must be computed
    probs = recorded_outcomes(ds, model, cache_dir, no_cache).probs
    res = evaluate_probs(probs, ds, games, labels)
    console.print(f"{ds.name}{' [SYNTHETIC]' if ds.synthetic else ''}: {which} "
                  f"({games.size} games); model {model.hash[:12]}")
    tab = Table("time to end", "frames", "accuracy", "log-loss T=4", "log-loss T=1", "ECE T=4",
                "ECE T=1")
    rows = [("all", res["overall"])] + list(res["by_time_to_end"].items()) + \
        [("last 1 s", res["last_1s"])]
    for name, m in rows:
        if m.get("n", 0) == 0:
            tab.add_row(name, "0", "-", "-", "-", "-", "-")
            continue
        tab.add_row(name, str(m["n"]), f"{m['accuracy']:.3f}", f"{m['log_loss_T4']:.3f}",
                    f"{m['log_loss_T1']:.3f}", f"{m['ece_T4']:.3f}", f"{m['ece_T1']:.3f}")
    console.print(tab)
    if json_out is not None:
        json_out.write_text(json.dumps({"data": str(data_dir), "games": which, **res},
                                       indent=2) + "\n")


@app.command()
def info(model_dir: Path | None = _MODEL) -> None:
    """Print the loaded model's metadata (JSON)."""
    model = _load_model(model_dir)
    meta = dict(model.metadata)
    meta["path"] = str(model.path)
    for k in ("path", "data_dir"):  # never another machine's directories
        if isinstance(meta.get(k), str):
            meta[k] = shown_path(meta[k])
    typer.echo(json.dumps(meta, indent=2, sort_keys=True))


def shown_path(p: str) -> str:
    """A recorded path as ``info`` shows it: relative to the package (``<package>/...``) or
    the user's home (``~/...``); a path of the machine the model was trained on keeps only
    its last two parts (``<training machine>/synth-v4/human-human``)."""
    from harness.paths import repo_root

    path = Path(p)
    for base, label in ((repo_root(), "<package>"), (Path.home(), "~")):
        try:
            return f"{label}/{path.resolve().relative_to(base.resolve())}"
        except ValueError:
            continue
    return f"<training machine>/{'/'.join(path.parts[-2:])}" if path.is_absolute() else p
