"""`harness rl ...`: train RL-Base / RL-HSN (Supp. Note 7), plot Fig. S12, inspect an agent.

Heavy imports (torch, Stable-Baselines3) stay inside the command functions.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from harness import exitcodes
from harness.commands.common import fail

app = typer.Typer(help="RL agents with social norms as rewards (Supp. Note 7; docs/rl.md).",
                  no_args_is_help=True)


def _fail(msg: str) -> None:
    fail(msg)


@app.command()
def train(
    reward: str = typer.Option(..., "--reward", help="base (RL-Base, eq. S12) or hsn "
                                                     "(RL-HSN, eq. S16)"),
    out: Path = typer.Option(..., "--out", help="agent directory to write (the same command "
                                                "resumes an interrupted run)"),
    steps: int = typer.Option(256_000, help="decision steps (Supp. Note 7.1: 256,000); a "
                                            "multiple of 256"),
    seed: int = typer.Option(0, help="seed, set once at entry"),
    init: str | None = typer.Option(None, "--init", help="student to start from: a directory "
                                    "or shipped name (default: the shipped Hum. student); "
                                    "'none' for random weights"),
    opponents: list[str] | None = typer.Option(
        None, "--opponents", help="opponent pool, registry names, comma-separated or "
        "repeated; 'default' = the shipped imitation students (fallback: robots and "
        "proxies, see docs/rl.md)"),
    paper_threshold: bool = typer.Option(False, "--paper-threshold",
                                         help="E_0 = 5.27 (paper) instead of the outcome "
                                              "model's recomputed threshold"),
    outcome_model: Path | None = typer.Option(None, "--outcome-model",
                                              help="outcome model directory (default: the "
                                                   "shipped model)"),
    role: str = typer.Option("random", help="learner's role: random (per episode), ped, veh"),
    population_seed: int = typer.Option(0, help="seed of the population proxy: opponents "
                                                "come from"),
    checkpoint_every: int = typer.Option(50, help="updates between checkpoints"),
    threads: int = typer.Option(1, help="torch threads (1 is fastest for the per-step "
                                        "forward passes on a shared 2-core machine)"),
    seeds: str | None = typer.Option(None, "--seeds", help="several seeds, comma-separated "
                                     "(e.g. 0,1,2): one agent each in OUT/seed-K (instead of "
                                     "--seed)"),
    backend: str = typer.Option("local", "--backend", help="with --seeds: local (one after "
                                "the other) | ray (one Ray task per seed; pip install "
                                "'harness[ray]')"),
    address: str | None = typer.Option(None, "--address", help="Ray cluster to join (e.g. "
                                       "auto; default: a local instance). With --backend ray."),
) -> None:
    """Train an agent with PPO (Table S8) against randomised opponents; writes the agent
    (``rl:DIR``), Fig. S12 metrics (training.csv / training.png) and checkpoints."""
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from harness.norms.outcome_model import load_outcome_model
    from harness.policies.registry import PolicyContext, UnknownPolicy, resolve_all
    from harness.policies.rl import weights_hash
    from harness.rl.train import TrainConfig, expand_opponents, resolve_init, train_agent

    console = Console(stderr=True)
    if reward not in ("base", "hsn"):
        _fail(f"--reward {reward!r}: expected base or hsn")
    if role not in ("random", "ped", "veh"):
        _fail(f"--role {role!r}: expected random, ped or veh")
    try:
        om = load_outcome_model(outcome_model)
        init_dir = resolve_init(init)
        ctx = PolicyContext(population_seed=population_seed)
        names, note = expand_opponents(opponents, ctx)
        resolve_all(names, ctx)  # fail early on a bad name
    except (FileNotFoundError, ValueError, UnknownPolicy) as exc:
        _fail(str(exc))
    if note:
        console.print(f"[yellow]note:[/] {note}")
    e0 = om.paper_entropy_threshold if paper_threshold else om.entropy_threshold
    cfg = TrainConfig(
        reward=reward, steps=steps, seed=seed,
        init=str(init_dir) if init_dir else None,
        init_weights_sha256=weights_hash(init_dir / "weights.npz") if init_dir else None,
        opponents=names, opponents_note=note, role=role, entropy_threshold=e0,
        entropy_threshold_source="paper" if paper_threshold else "model",
        outcome_model=str(outcome_model) if outcome_model else None,
        outcome_model_hash=om.hash, v_mean=om.v_mean, population_seed=population_seed,
        checkpoint_every=checkpoint_every, threads=threads)
    if seeds is not None:
        _train_seeds(cfg, out, seeds, backend, address, console)
        return
    ds = om.metadata.get("dataset", {})
    console.print(f"{reward}: {steps} steps, seed {seed}, init {cfg.init or 'random'}, "
                  f"E_0 {e0:.3f} ({cfg.entropy_threshold_source}), outcome model "
                  f"{om.hash[:12]}{' [SYNTHETIC data]' if ds.get('synthetic') else ''}; "
                  f"opponents {', '.join(names)}")
    n_updates = steps // 256
    with Progress(TextColumn("[bold]update"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("pC {task.fields[pc]}  SVO {task.fields[svo]}  "
                             "H {task.fields[h]}  score {task.fields[score]}"),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=console) as prog:
        task = prog.add_task("train", total=n_updates, pc="-", svo="-", h="-", score="-")

        def fmt(v, spec):
            return "-" if v != v else format(v, spec)

        def on_update(row: dict) -> None:
            prog.update(task, completed=row["update"] + 1,
                        pc=fmt(row["collision_probability"], ".3f"),
                        svo=fmt(row["svo_sum"], ".1f"), h=fmt(row["cum_entropy"], ".2f"),
                        score=fmt(row["score"], ".1f"))

        try:
            train_agent(cfg, out, on_update=on_update, log=console.print)
        except ValueError as exc:
            _fail(str(exc))
        except KeyboardInterrupt:
            console.print(f"interrupted: rerun the same command to resume from the last "
                          f"checkpoint in {out / 'checkpoints'}")
            raise typer.Exit(exitcodes.INTERRUPTED) from None
    _print_trained(out, console)


def _print_trained(out: Path, console) -> None:
    """One line: the trained agent and its last 50 updates' metrics."""
    meta = json.loads((out / "metadata.json").read_text())
    fm = meta["final_metrics_last_50_updates"]

    def show(v, spec):
        return "-" if v is None else format(v, spec)

    console.print(f"wrote {out} ({meta['name']}, {meta['steps']} steps, {meta['wall_s']:.0f} s)"
                  f"{' [SYNTHETIC]' if meta.get('synthetic') else ''}; last 50 updates: "
                  f"pC {show(fm['collision_probability'], '.3f')}, SVO sum "
                  f"{show(fm['svo_sum'], '.1f')}, cumulative entropy "
                  f"{show(fm['cum_entropy'], '.2f')}, score {show(fm['score'], '.1f')}")


def _train_seeds(cfg, out: Path, seeds: str, backend: str, address: str | None,
                 console) -> None:
    from harness.rl.train import train_seeds

    try:
        ks = [int(k) for k in seeds.split(",") if k.strip()]
    except ValueError:
        _fail(f"--seeds {seeds!r}: expected integers, comma-separated (e.g. 0,1,2)")
    if not ks or len(set(ks)) != len(ks):
        _fail(f"--seeds {seeds!r}: expected distinct integers, comma-separated")
    if backend not in ("local", "ray"):
        _fail(f"--backend {backend!r}: expected local or ray")
    console.print(f"{cfg.reward}: {cfg.steps} steps for each of the seeds {ks} ({backend}) "
                  f"into {out}/seed-K")
    try:
        dirs = train_seeds(cfg, out, ks, backend=backend, address=address, log=console.print)
    except (ValueError, ImportError) as exc:
        _fail(str(exc))
    for d in dirs:
        fm = json.loads((d / "metadata.json").read_text())["final_metrics_last_50_updates"]
        show = {k: "-" if v is None else f"{v:.3f}" for k, v in fm.items()}
        console.print(f"{d}: pC {show['collision_probability']}, SVO sum {show['svo_sum']}, "
                      f"score {show['score']}")


@app.command()
def figure(
    agents: list[str] = typer.Argument(..., help="agent directories (training.csv each) or "
                                       "shipped names (base, hsn)"),
    out: Path = typer.Option(..., "--out", help="PNG to write"),
) -> None:
    """Fig. S12 for several agents side by side (e.g. RL-Base and RL-HSN)."""
    from harness.policies.registry import UnknownPolicy
    from harness.policies.rl import agent_dir
    from harness.rl.metrics import plot_training, read_rows

    runs, e0, synthetic = [], None, False
    for spec in agents:
        try:
            d = agent_dir(spec)
        except UnknownPolicy as exc:
            _fail(str(exc))
        csv = d / "training.csv"
        if not csv.is_file():
            _fail(f"{d}: no training.csv")
        try:
            rows = read_rows(csv)
        except ValueError as exc:
            _fail(str(exc))
        label = d.name
        meta_path = d / "metadata.json"
        cfg_path = d / "config.json"
        if meta_path.is_file():
            meta = json.loads(meta_path.read_text())
            label = meta.get("name", label)
            synthetic = synthetic or bool(meta.get("synthetic"))
            if meta.get("reward") == "hsn":
                e0 = meta.get("entropy_threshold")
        elif cfg_path.is_file():  # a run in progress
            from harness.norms.outcome_model import load_outcome_model
            from harness.rl.train import AGENT_NAMES

            c = json.loads(cfg_path.read_text())
            label = f"{AGENT_NAMES.get(c.get('reward'), label)} (in progress)"
            if c.get("reward") == "hsn":
                e0 = c.get("entropy_threshold")
            try:
                om_synth = load_outcome_model(c.get("outcome_model")).metadata.get(
                    "dataset", {}).get("synthetic", False)
            except (FileNotFoundError, ValueError):
                om_synth = False
            synthetic = synthetic or bool(om_synth) or any(
                str(n).startswith("proxy:") for n in c.get("opponents", []))
        runs.append((label, rows))
    title = "Training dynamics (moving average 50, Fig. S12)" + (" — SYNTHETIC" if synthetic
                                                                  else "")
    out.parent.mkdir(parents=True, exist_ok=True)
    plot_training(runs, out, entropy_threshold=e0, title=title)
    typer.echo(f"wrote {out}")


@app.command()
def info(agent: str = typer.Argument(..., help="agent directory, shipped name or policy "
                                   "name (rl:hsn)")) -> None:
    """Print an agent's metadata (JSON)."""
    from harness.policies.registry import UnknownPolicy
    from harness.policies.rl import agent_dir, load_rl_agent

    try:
        pol = load_rl_agent(agent_dir(agent.removeprefix("rl:")))
    except (FileNotFoundError, ValueError, UnknownPolicy) as exc:
        _fail(str(exc))
    typer.echo(json.dumps(pol.metadata, indent=2, sort_keys=True))
