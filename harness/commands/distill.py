"""`harness distill ...`: students distilled from a run's decisions or cloned from recorded
games (Supp. Note 5, Methods 4.4; docs/distill.md). Heavy imports stay inside the commands."""

from __future__ import annotations

import json
from pathlib import Path

import typer

app = typer.Typer(help="Distilled students and imitation agents (Supp. Note 5): build a data "
                       "set from a run or from recorded games, train, evaluate, info "
                       "(docs/distill.md).", no_args_is_help=True)

_DATA = typer.Option(None, "--data", help="data directory (default: the default synthetic "
                                          "population, generated once)")


def _fail(msg: str) -> None:
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(2)


def _student_dir_state(out: Path, want: dict) -> str | None:
    """A note when ``out`` already holds the student ``want`` describes (its data set, split
    and training: ``want`` is a subset of ``metadata.json``); ``None`` when ``out`` is new.
    Refuses (exit 2) a directory holding another student or another command's output."""
    from harness.policies.student import METADATA_FILE

    if not out.is_dir() or not [p for p in out.iterdir() if p.name != ".lock"]:
        return None
    try:
        meta = json.loads((out / METADATA_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        meta = None
    if not isinstance(meta, dict) or meta.get("kind") != "student":
        _fail(f"{out} holds another command's output; choose another --out or delete it")
    have = {k: meta.get(a, {}).get(b) if b else meta.get(a) for k, (a, b) in _STUDENT_KEYS.items()}
    if have != want:
        diff = ", ".join(f"{k} {have[k]!r} (asked {want[k]!r})" for k in want if have[k] != want[k])
        _fail(f"{out} holds another student ({diff}); choose another --out or delete it")
    return (f"{out}: complete: holds this student already (model "
            f"{str(meta.get('hashes', {}).get('model', ''))[:12]}); nothing to train")


#: What identifies a trained student: ``name -> (metadata key, sub-key)``.
_STUDENT_KEYS = {"data": ("dataset", "path"), "decisions": ("dataset", "n_decisions"),
                 "seed": ("split", "seed"), "val_frac": ("split", "val_frac"),
                 "epochs": ("training", "epochs"), "weights": ("weights_dtype", None)}


def _load_data(path: Path | None):
    from harness.data import DataFormatError, load_dataset
    from harness.openloop.session import ensure_default_data

    if path is None:
        path = ensure_default_data()
    try:
        return load_dataset(path, cache=True), path
    except (DataFormatError, FileNotFoundError) as exc:
        _fail(str(exc))


def _synthetic_note(synthetic: bool) -> str:
    return " [SYNTHETIC DATA]" if synthetic else ""


@app.command("from-run")
def from_run(
    run_dir: Path = typer.Argument(..., help="an open-loop run directory (harness run)"),
    agent: str = typer.Option(..., "--agent", help="the agent whose decisions to distil, "
                                                   "MODEL/STRATEGY (e.g. deepseek-v4-flash/hsn; "
                                                   "llm:MODEL/STRATEGY too)"),
    out: Path = typer.Option(..., "--out", help="data-set directory to write"),
    data: Path | None = _DATA,
) -> None:
    """Every decision of AGENT in the run's decision log: window, current and target speed."""
    from harness.distill import DistillDataError, dataset_from_run
    from harness.policies.registry import agent_name
    from harness.report.rundir import load_run

    agent = agent_name(agent)  # the closed loop's llm:M/S names the same agent
    ds, data_path = _load_data(data)
    try:
        run = load_run(run_dir)
    except (FileNotFoundError, ValueError) as exc:
        _fail(str(exc))
    try:
        dd, ex = dataset_from_run(run_dir, run, agent, ds)
    except DistillDataError as exc:
        _fail(str(exc))
    dd.meta["data_dir"] = str(data_path)
    dd.save(out)
    typer.echo(f"wrote {out}: {ex.used} decisions of {agent} at {ex.keyframes} keyframes "
               f"({ex.unparseable} unparseable answers left out of {ex.decisions})"
               f"{_synthetic_note(dd.synthetic)}")


@app.command("from-data")
def from_data(
    data_dir: Path | None = typer.Argument(None, help="data directory (default: the default "
                                                      "synthetic population)"),
    categories: str = typer.Option("all", "--categories",
                                   help="games to clone: all (Hum.), C1-C2 (H1-2), C1-C4 "
                                        "(H1-4), C1-C6 (H1-6)"),
    out: Path = typer.Option(..., "--out", help="data-set directory to write"),
    seed: int = typer.Option(0, "--seed", help="keyframe seed (as harness run's)"),
) -> None:
    """Behavioural cloning: the keyframe decisions of the selected games, target = the
    player's speed 1 s later (docs/distill.md)."""
    from harness.distill import DistillDataError, dataset_from_data

    ds, data_path = _load_data(data_dir)
    try:
        dd = dataset_from_data(ds, categories, seed=seed)
    except (DistillDataError, ValueError) as exc:
        _fail(str(exc))
    dd.meta["data_dir"] = str(data_path)
    dd.save(out)
    typer.echo(f"wrote {out}: {len(dd)} decisions of {dd.meta['n_games_selected']} games "
               f"({dd.meta['categories']}) of {ds.name}{_synthetic_note(dd.synthetic)}")


@app.command()
def train(
    datasets: list[Path] = typer.Argument(..., help="one or more data-set directories "
                                                    "(several are mixed)"),
    out: Path = typer.Option(..., "--out", help="student directory to write"),
    epochs: int = typer.Option(100, help="epochs (Supp. Note 5.4: 100)"),
    seed: int = typer.Option(42, help="seed of split, initialisation, shuffling, dropout"),
    val_frac: float = typer.Option(0.2, help="held-out fraction of games"),
    threads: int = typer.Option(2, help="torch.set_num_threads"),
    half: bool = typer.Option(False, "--half/--no-half",
                              help="store the weights as float16 (half the size)"),
    deterministic: bool = typer.Option(True, "--deterministic/--no-deterministic",
                                       help="torch.use_deterministic_algorithms while training"),
) -> None:
    """Train a student (Adam, lr 0.001, batch 256) and report held-out accuracy."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from harness.distill import DistillDataError, load_distill_datasets, train_student
    from harness.locks import DirLock

    console = Console()
    hold = DirLock(out, "student directory")  # one writer, from the start
    try:
        ds = load_distill_datasets(datasets)
    except DistillDataError as exc:
        _fail(str(exc))
    ds.meta.setdefault("path", ", ".join(map(str, datasets)))
    note = _student_dir_state(out, {"data": ds.meta["path"], "decisions": len(ds), "seed": seed,
                                    "val_frac": val_frac, "epochs": epochs,
                                    "weights": "float16" if half else "float32"})
    if note:
        console.print(note)
        return
    console.print(f"{len(ds)} decisions of {len(set(ds.game_id.tolist()))} games"
                  f"{_synthetic_note(ds.synthetic)}; {epochs} epochs")
    with Progress(TextColumn("[bold]epoch"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("loss {task.fields[loss]:.4f}"), TimeElapsedColumn(),
                  console=console) as prog:
        task = prog.add_task("train", total=epochs, loss=float("nan"))
        try:
            model, res = train_student(ds, epochs=epochs, seed=seed, val_frac=val_frac,
                                       threads=threads, deterministic=deterministic, half=half,
                                       on_epoch=lambda e, n, lv: prog.update(task, advance=1,
                                                                             loss=lv))
        except DistillDataError as exc:
            _fail(str(exc))
    model.save(out, half=half)
    hold.release()
    h = res.heldout
    console.print(f"wrote {out} (model {model.hash[:12]}) in {res.seconds:.0f} s")
    if h:
        console.print(f"held-out ({h['n']} decisions): intent accuracy {h['accuracy']:.3f} "
                      f"(majority {h['majority_accuracy']:.3f}), target MAE "
                      f"{h['target_mae']:.3f} m/s (hold {h['hold_mae']:.3f})"
                      f"{_synthetic_note(ds.synthetic)}")


def _student(name: str):
    from harness.policies.student import load_student

    name = name.removeprefix("student:")  # the registry's name takes too (harness policies list)
    try:
        return load_student(name)
    except (FileNotFoundError, ValueError) as exc:
        _fail(str(exc))


def _rebuild(meta: dict, data: Path | None):
    """The training data set of a student trained from recorded games, rebuilt."""
    from harness.distill import DistillDataError, dataset_from_data, load_distill_datasets

    paths = [Path(p.strip()) for p in str((meta.get("dataset") or {}).get("path") or "").split(",")
             if p.strip()]
    if paths and all(p.is_dir() for p in paths):
        try:
            return load_distill_datasets(paths), None
        except DistillDataError:
            pass
    src = meta.get("sources") or []
    if len(src) != 1 or src[0].get("source") != "data":
        return None, ("its training data set is gone and cannot be rebuilt from recorded games: "
                      "pass --dataset DIR")
    s = src[0]
    if data is None and s.get("data_dir") and Path(s["data_dir"]).is_dir():
        data = Path(s["data_dir"])
    ds, _ = _load_data(data)
    if s.get("data_hash") and ds.content_hash() != s["data_hash"]:
        return None, (f"the student was trained on data {s['data_hash'][:12]} "
                      f"({s.get('data_name')}); {ds.name} hashes to {ds.content_hash()[:12]}: "
                      f"pass --data or --dataset")
    return dataset_from_data(ds, s["categories"], seed=int(s.get("keyframe_seed", 0))), None


@app.command()
def evaluate(
    student: str = typer.Argument(..., help="student directory or shipped name (hum, h1-2, ...)"),
    dataset: list[Path] = typer.Option(None, "--dataset", help="data-set directory(ies) "
                                       "(default: the student's own, rebuilt from its data)"),
    data: Path | None = _DATA,
    json_out: Path | None = typer.Option(None, "--json", help="also write the metrics as JSON"),
) -> None:
    """Intent accuracy, confusion matrix and target-speed MAE on the held-out decisions."""
    from rich.console import Console
    from rich.table import Table

    from harness.distill import (
        DistillDataError,
        evaluate_student,
        load_distill_datasets,
        split_by_game,
    )
    from harness.distill.train import ids_hash

    console = Console()
    model = _student(student)
    meta = model.metadata
    if dataset:
        try:
            ds = load_distill_datasets(dataset)
        except DistillDataError as exc:
            _fail(str(exc))
    else:
        ds, why = _rebuild(meta, data)
        if ds is None:
            _fail(f"{student}: {why}")
    which = "all decisions (not the student's training data set)"
    idx = None
    if ds.content_hash() == meta.get("hashes", {}).get("dataset"):
        split = meta.get("split", {})
        _, held = split_by_game(ds.game_id, split.get("seed", 42), split.get("val_frac", 0.2))
        if ids_hash(ds.game_id[held]) == meta["hashes"].get("heldout_games"):
            idx, which = held, "held-out decisions of the training split"
    sub = ds if idx is None else ds.take(idx)
    m = evaluate_student(model, sub)
    console.print(f"{student}: {which}: {m['n']} decisions{_synthetic_note(ds.synthetic)}")
    if m["n"]:
        console.print(f"intent accuracy {m['accuracy']:.3f} (majority class "
                      f"{m['majority_accuracy']:.3f}); target-speed MAE {m['target_mae']:.3f} "
                      f"m/s (holding the current speed: {m['hold_mae']:.3f})")
        tab = Table("true \\ predicted", *m["modes"], "recall")
        for i, mode in enumerate(m["modes"]):
            r = m["recall"][mode]
            tab.add_row(mode, *map(str, m["confusion"][i]), "-" if r is None else f"{r:.3f}")
        console.print(tab)
    if json_out is not None:
        json_out.write_text(json.dumps({"student": student, "decisions": which, **m},
                                       indent=2) + "\n")


@app.command()
def info(student: str = typer.Argument(..., help="student directory, shipped name or policy "
                                     "name (student:hum)")) -> None:
    """Print the student's metadata (JSON): source run or data hash, agent, categories,
    scaler, epochs, hashes, held-out metrics."""
    model = _student(student)
    meta = dict(model.metadata)
    meta["path"] = str(model.path)
    meta["model_hash"] = model.hash
    typer.echo(json.dumps(meta, indent=2, sort_keys=True))
