"""``harness match``, ``harness tournament``, ``harness humanai``: closed-loop games between
policies (Methods 4.4). Wiring only: :mod:`harness.closedloop` plays, :mod:`harness.stats` and
:mod:`harness.report` summarise."""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import typer

from harness.commands.common import choice, print_error
from harness.exitcodes import USAGE as EXIT_USAGE
from harness.locks import DirLock, locked_dir


@dataclass
class LLMOptions:
    """Options for ``llm:`` policies (ignored when none is named)."""

    registry: Path | None = None
    templates: Path | None = None
    cassettes: Path | None = None
    record_mode: str = "new_episodes"
    offline: bool = False
    outcome_model: Path | None = None
    paper_threshold: bool = False
    max_cost: float | None = None


def _llm_opts(registry, templates, cassettes, record_mode, offline, outcome_model,
              paper_threshold, max_cost) -> LLMOptions:
    return LLMOptions(registry, templates, cassettes, record_mode, offline, outcome_model,
                      paper_threshold, max_cost)


_REGISTRY = typer.Option(None, "--registry", help="Model registry YAML (llm: policies).")
_TEMPLATES = typer.Option(None, "--templates", help="Extra template directory (llm: policies).")
_CASSETTES = typer.Option(None, "--cassettes", help="Cassette directory (default: the "
                          "user's, with the shipped ones read too).")
_RECORD = typer.Option("new_episodes", "--record-mode", help="none | once | new_episodes | all.")
_OFFLINE = typer.Option(False, "--offline", help="Cassettes only: no network call.")
_OUTCOME = typer.Option(None, "--outcome-model", help="Outcome model directory (llm: policies "
                        "need it for the snapshot's cumulative entropy).")
_PAPER_THR = typer.Option(False, "--paper-threshold", help="Render the paper's 5.27 threshold.")
_MAX_COST = typer.Option(None, "--max-cost", min=0.0, help="Stop live calls beyond this many "
                         "USD.")


@contextlib.contextmanager
def policy_context(names: list[str], opts: LLMOptions) -> Iterator[tuple[list, Any, Any]]:
    """Resolve policy names; set up the provider client and outcome model only when an
    ``llm:`` policy is named. Yields ``(policies, predictor, llm setup or None)``."""
    from harness.policies import PolicyContext, resolve

    needs_llm = any(n.strip().lower().startswith("llm:") for n in names)
    ctx = PolicyContext()
    client = setup = predictor = None
    try:
        if needs_llm:
            from harness.norms.outcome_model import load_outcome_model
            from harness.openloop.accounting import LLMSetup
            from harness.openloop.session import make_predictor
            from harness.prompts import load_registry as load_templates
            from harness.providers.cassette import default_cassette_dir, normalize_mode
            from harness.providers.client import ProviderClient
            from harness.providers.registry import load_registry

            reg = load_registry(opts.registry)
            model = load_outcome_model(opts.outcome_model)
            mode = "none" if opts.offline else normalize_mode(opts.record_mode)
            client = ProviderClient(reg, cassette_dir=opts.cassettes or default_cassette_dir(),
                                    record_mode=mode, offline=opts.offline)
            setup = LLMSetup.for_model(load_templates(opts.templates), client, model,
                                       paper_threshold=opts.paper_threshold,
                                       max_cost=opts.max_cost)
            ctx.llm = setup
            predictor = make_predictor(model)
        policies = [resolve(n, ctx) for n in names]
        for p in policies:
            if getattr(p, "reproduces_recording", False):
                raise ValueError(f"policy {p.name!r} replays a recording; closed-loop games "
                                 "have none")
        yield policies, predictor, setup
    finally:
        if client is not None:
            client.close()


def _console(stderr: bool = False, quiet: bool = False):
    """A rich console; logs and pipes get a wide one instead of 80 squeezed columns."""
    from rich.console import Console

    c = Console(stderr=stderr, quiet=quiet)
    return c if c.is_terminal else Console(stderr=stderr, quiet=quiet, width=160)


def _fail(exc: BaseException) -> typer.Exit:
    print_error(exc)
    return typer.Exit(EXIT_USAGE)


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("_") or "policy"


def _match_dir_state(d: Path, match: dict) -> str | None:
    """A note when ``d`` already holds this match's games; ``None`` when new.

    Raises:
        ValueError: ``d`` holds something else (other games, another command's output).
    """
    import json

    from harness.data.io import INFO_FILE

    if not d.exists() or not any(d.iterdir()):
        return None
    try:
        have = json.loads((d / INFO_FILE).read_text(encoding="utf-8")).get("match")
    except (OSError, ValueError, AttributeError):
        have = None
    if have != match:
        what = f"the games of another match ({have})" if have else "another command's output"
        raise ValueError(f"{d} holds {what}; choose another --out or delete it")
    return f"{d}: complete: holds these games already; writing the same games again"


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
    registry: Path | None = _REGISTRY, templates: Path | None = _TEMPLATES,
    cassettes: Path | None = _CASSETTES, record_mode: str = _RECORD, offline: bool = _OFFLINE,
    outcome_model: Path | None = _OUTCOME, paper_threshold: bool = _PAPER_THR,
    max_cost: float | None = _MAX_COST,
) -> None:
    """Play A (pedestrian) against B (vehicle): complete games, written in the data format."""
    from rich.table import Table

    from harness.closedloop.matches import CONDITION_SETS, play_pairing
    from harness.data.io import write_dataset

    conditions = choice("--conditions", conditions, tuple(CONDITION_SETS))
    opts = _llm_opts(registry, templates, cassettes, record_mode, offline, outcome_model,
                     paper_threshold, max_cost)
    hold = None if out is None else DirLock(out, "match directory")  # one writer
    try:
        with policy_context([ped, veh], opts) as (pols, predictor, _):
            pairs = [(pols[0], pols[1])] + ([(pols[1], pols[0])] if swap else [])
            table = Table(title=f"match ({conditions} initial conditions, seed {seed})")
            for col in ("pedestrian", "vehicle", "games", "ped score", "veh score", "total",
                        "collisions", "timeouts", "ped first"):
                table.add_column(col)
            for a, b in pairs:
                key = {"ped": a.name, "veh": b.name, "games": games, "seed": seed,
                       "conditions": conditions}
                sub = None if out is None else out / f"{_slug(a.name)}--{_slug(b.name)}"
                note = None if sub is None else _match_dir_state(sub, key)  # before playing
                if note:
                    _console(stderr=True).print(note)
                res = asyncio.run(play_pairing(a, b, games, seed=seed, conditions=conditions,
                                               predictor=predictor))
                s = res.summary()
                table.add_row(a.name, b.name, str(s["games"]), f"{s['ped_score']:.2f}",
                              f"{s['veh_score']:.2f}", f"{s['total_score']:.2f}",
                              f"{100 * s['collision_share']:.1f}%",
                              f"{100 * s['timeout_share']:.1f}%",
                              f"{100 * s['ped_first_share']:.1f}%")
                if sub is not None:
                    d = write_dataset(res.dataset(), sub,
                                      info={"description": f"closed-loop games: {a.name} "
                                            f"(pedestrian) vs {b.name} (vehicle)",
                                            "conditions": conditions, "seed": seed,
                                            "match": key})
                    _console(stderr=True).print(f"games: {d}")
            _console().print(table)
    except (ValueError, KeyError, FileNotFoundError) as exc:
        raise _fail(exc) from None
    finally:
        if hold is not None:
            hold.release()


def _humanai_dir_state(d: Path, names: list[str], seed: int) -> str | None:
    """Before playing: a note when ``d`` already holds the report of this evaluation (the same
    policies and seed); ``None`` when new.

    Raises:
        typer.Exit: ``d`` holds another evaluation's report or another command's output
            (checked before anything is played; nothing is overwritten).
    """
    import json

    known = {".lock", "report.md", "report.csv", "report.json", "report.html"}
    present = {p.name for p in d.iterdir()} if d.is_dir() else set()
    if present - known:
        raise _fail(ValueError(f"{d} holds another command's output "
                               f"({', '.join(sorted(present - known)[:3])}); choose another "
                               "--out or delete it"))
    if "report.json" not in present:
        return None
    try:
        have = json.loads((d / "report.json").read_text(encoding="utf-8"))
        key = (have["settings"]["seed"], sorted(r["name"] for r in have["ranking"]))
    except (OSError, ValueError, KeyError, TypeError):
        key = None
    if key != (seed, sorted(names)):
        was = f" (seed {key[0]}, policies {', '.join(key[1])})" if key else ""
        raise _fail(ValueError(f"{d} holds the report of another evaluation{was}; choose "
                               "another --out or delete it"))
    return f"{d}: complete: holds this evaluation's report already; writing it again"


def _default_out(kind: str, payload: str) -> Path:
    from harness.paths import runs_dir

    return runs_dir() / f"{kind}-{hashlib.sha256(payload.encode()).hexdigest()[:12]}"


def tournament(
    policies: list[str] = typer.Argument(..., help="Policies (registry names)."),
    games: int = typer.Option(1000, "--games", min=1, help="Games per ordered pairing "
                              "(Methods 4.4: 1,000)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the initial conditions and policies."),
    conditions: str = typer.Option("uniform", "--conditions", help="uniform | paper."),
    no_self_play: bool = typer.Option(False, "--no-self-play", help="Skip A-vs-A pairings."),
    out: Path | None = typer.Option(None, "--out", help="Output directory (default: derived "
                                    "from the configuration, so the same command resumes)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    registry: Path | None = _REGISTRY, templates: Path | None = _TEMPLATES,
    cassettes: Path | None = _CASSETTES, record_mode: str = _RECORD, offline: bool = _OFFLINE,
    outcome_model: Path | None = _OUTCOME, paper_threshold: bool = _PAPER_THR,
    max_cost: float | None = _MAX_COST,
    backend: str = typer.Option("local", "--backend", help="local | ray: every pairing a Ray "
                                "task (pip install 'harness[ray]'; not for LLM policies)."),
    address: str | None = typer.Option(None, "--address", help="Ray cluster to join (e.g. "
                                       "auto; default: a local instance). With --backend ray."),
) -> None:
    """The round robin of Methods 4.4: every ordered pairing, self-play included."""
    from pydantic import ValidationError
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from harness.closedloop.matches import CONDITION_SETS
    from harness.closedloop.tournament import TournamentConfig, TournamentError, run_tournament
    from harness.report.closedloop import (
        build_report,
        synthetic_note,
        to_rich_table,
        write_reports,
    )

    conditions = choice("--conditions", conditions, tuple(CONDITION_SETS))
    backend = choice("--backend", backend, ("local", "ray"))
    names = [p for n in policies for p in n.split(",") if p.strip()]
    try:
        cfg = TournamentConfig(policies=tuple(names), games=games, seed=seed,
                               conditions=conditions, self_play=not no_self_play)
    except ValidationError as exc:
        raise _fail(ValueError("; ".join(
            f"{'.'.join(str(x) for x in e['loc'])}: {e['msg']}" for e in exc.errors()))) from None
    out = out or _default_out("tournament", cfg.model_dump_json())
    opts = _llm_opts(registry, templates, cassettes, record_mode, offline, outcome_model,
                     paper_threshold, max_cost)
    err = _console(stderr=True, quiet=quiet)
    hold = DirLock(out, "tournament directory")  # games and reports: one writer
    try:
        with policy_context(names, opts) as (pols, predictor, _):
            names = [p.name for p in pols]
            cfg = cfg.model_copy(update={"policies": tuple(names)})
            err.print(f"tournament directory: {out}")
            with Progress(TextColumn("{task.description:<40}"), BarColumn(),
                          MofNCompleteColumn(), console=err, disable=quiet) as prog:
                task = prog.add_task("pairings", total=len(cfg.pairings()))

                def on_pairing(done, total, a, b):
                    prog.update(task, completed=done, description=f"{a} vs {b}"[:40])

                res = asyncio.run(run_tournament(cfg, pols, out, predictor=predictor,
                                                 on_pairing=on_pairing, backend=backend,
                                                 address=address, log=err.print))
    except (ValueError, KeyError, FileNotFoundError, TournamentError, ImportError) as exc:
        raise _fail(exc) from None
    rep = build_report(
        "Round-robin tournament (Methods 4.4)",
        "Closed-loop games between policies in simulation. " + synthetic_note(pols),
        {"games per ordered pairing": cfg.games, "initial conditions": cfg.conditions,
         "seed": cfg.seed, "pairings": len(cfg.pairings()), "games": len(res),
         "directory": str(out)},
        names, res.ped, res.veh, res.ped_score, res.veh_score, res.outcome)
    paths = write_reports(rep, out)
    hold.release()
    if rep.ranking_pairwise:
        _console().print(to_rich_table(rep, pairwise=True))
    _console().print(to_rich_table(rep))
    err.print("reports: " + ", ".join(paths))


def humanai(
    policies: list[str] = typer.Argument(..., help="Policies (registry names)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the participants and trial orders."),
    data: Path | None = typer.Option(None, "--data", help="Data set of the human-human "
                                     "baseline Hum. (default: the synthetic population)."),
    out: Path | None = typer.Option(None, "--out", help="Output directory."),
    registry: Path | None = _REGISTRY, templates: Path | None = _TEMPLATES,
    cassettes: Path | None = _CASSETTES, record_mode: str = _RECORD, offline: bool = _OFFLINE,
    outcome_model: Path | None = _OUTCOME, paper_threshold: bool = _PAPER_THR,
    max_cost: float | None = _MAX_COST,
) -> None:
    """Simulated human-AI evaluation (Fig. 4a): 24 new synthetic participants play every
    policy in the full factorial (policy x role x position x speed)."""
    from harness.closedloop.humanai import human_baseline_slots, run_humanai
    from harness.data.io import load_dataset
    from harness.openloop.session import default_data_path, ensure_default_data
    from harness.report.closedloop import (
        build_report,
        synthetic_note,
        to_rich_table,
        write_reports,
    )
    from harness.stats.closedloop import summarise

    names = [p for n in policies for p in n.split(",") if p.strip()]
    opts = _llm_opts(registry, templates, cassettes, record_mode, offline, outcome_model,
                     paper_threshold, max_cost)
    err = _console(stderr=True)
    hold = None if out is None else DirLock(out, "humanai directory")  # one writer
    try:
        if data is None:
            if not (default_data_path() / "frames.csv").exists():
                err.print("generating the default synthetic population (seed 0) ...")
            data = ensure_default_data()
        ds = load_dataset(data)
        with policy_context(names, opts) as (pols, predictor, _):
            note = None if out is None else _humanai_dir_state(out, [p.name for p in pols], seed)
            if note:
                err.print(note)
            res = asyncio.run(run_humanai(pols, seed=seed, predictor=predictor))
    except (ValueError, KeyError, FileNotFoundError) as exc:
        raise _fail(exc) from None
    base = summarise("Hum.", *human_baseline_slots(ds))
    ped, veh, ps, vs, outcome = res.columns()
    names = [p.name for p in pols]
    n_trials = len(res.trial) // 24
    synth = "synthetic" if ds.synthetic else "recorded"
    rep = build_report(
        "Simulated human-AI evaluation (Fig. 4a)",
        "SYNTHETIC PARTICIPANTS: the 24 players are simulated human proxies "
        "(docs/population.md), not people; Hum. is the human-human baseline of the "
        f"{synth} data set {ds.name!r}. " + synthetic_note(pols),
        {"participants": 24, "trials per participant": n_trials, "blocks": 6, "seed": seed,
         "baseline data": ds.name,
         "participants' mean score per policy": ", ".join(
             f"{n}: {res.participant_score[res.policy == n].mean():.2f}" for n in names)},
        names, ped, veh, ps, vs, outcome, tournament=False, baseline=base)
    out = out or _default_out("humanai", f"{names}|{seed}|{ds.content_hash()}")
    with locked_dir(out, "humanai directory"):  # (nested when --out was given)
        paths = write_reports(rep, out)
    if hold is not None:
        hold.release()
    _console().print(to_rich_table(rep))
    err.print("reports: " + ", ".join(paths))
