"""``harness match``, ``harness tournament``, ``harness humanai``: closed-loop games between
policies (Methods 4.4). Wiring only: :mod:`harness.closedloop` plays, :mod:`harness.stats` and
:mod:`harness.report` summarise."""

from __future__ import annotations

import asyncio
import hashlib
import re
from pathlib import Path

import typer

from harness.closedloop.llm import LLMOptions
from harness.commands.common import choice, print_error
from harness.exitcodes import FAILED as EXIT_FAILED
from harness.exitcodes import USAGE as EXIT_USAGE
from harness.locks import DirLock, locked_dir


def _llm_opts(registry, templates, cassettes, record_mode, offline, outcome_model,
              paper_threshold, max_cost, allow_unpriced) -> LLMOptions:
    return LLMOptions(registry, templates, cassettes, record_mode, offline, outcome_model,
                      paper_threshold, max_cost, allow_unpriced)


_REGISTRY = typer.Option(None, "--registry", help="Model registry YAML (llm: policies).")
_TEMPLATES = typer.Option(None, "--templates", help="Extra template directory (llm: policies).")
_CASSETTES = typer.Option(None, "--cassettes", help="Cassette directory (default: the "
                          "user's, with the shipped ones read too).")
_RECORD = typer.Option("new_episodes", "--record-mode", help="none | once | new_episodes | all.")
_OFFLINE = typer.Option(False, "--offline", help="Cassettes only: no network call.")
_OUTCOME = typer.Option(None, "--outcome-model", help="Outcome model directory (llm: policies "
                        "need it for the snapshot's cumulative entropy).")
_PAPER_THR = typer.Option(False, "--paper-threshold", help="Render the paper's 5.27 threshold.")
_MAX_COST = typer.Option(None, "--max-cost", min=0.0, help="Stop live LLM calls beyond this "
                         "many USD (exit 3; the games finished are kept).")
_UNPRICED = typer.Option(False, "--allow-unpriced", help="With --max-cost, play live models "
                         "whose price is unknown anyway (their spend is not counted).")
_DRY_RUN = typer.Option(False, "--dry-run", help="Plan only: games, LLM calls (an upper "
                        "bound), tokens, USD and time; nothing played, nothing written.")
_QUIET = typer.Option(False, "--quiet", help="No preflight, progress or usage table.")


def _display(quiet: bool):
    """The rich display (preflight, progress and usage on stderr; ``--quiet``: none)."""
    from harness.commands.display import RichDisplay

    return RichDisplay(_console(stderr=True), quiet=quiet)


def _prepare(pairs, games: int, opts: LLMOptions, what: str, initial, display,
             dry_run: bool) -> None:
    """The preflight of the ``llm:`` policies (refusing one that cannot play); with
    ``--dry-run`` the estimate, then exit 0 (nothing played, nothing written)."""
    from harness.closedloop.llm import ClosedLoopPlan, decisions_per_game, preflight_play

    plan = preflight_play(pairs, games, opts, what=what, initial=initial, display=display)
    if dry_run:
        display.closed_loop_estimates(plan or ClosedLoopPlan(what, len(pairs) * games, {},
                                                             decisions_per_game()))
        raise typer.Exit(0)


def _budget_stop(exc: BaseException, session, display, kept: str) -> typer.Exit:
    """``--max-cost`` was reached: the usage so far, what is kept, exit 3 (as ``harness run``)."""
    from rich.markup import escape

    from harness.exitcodes import BUDGET

    session.stats.budget_stop = str(exc)
    display.usage(session.stats)
    display.err.print(f"[yellow]stopped:[/] {escape(str(exc))}; {escape(kept)}",
                      soft_wrap=True, highlight=False)
    return typer.Exit(BUDGET)


def _console(stderr: bool = False, quiet: bool = False):
    """A rich console; logs and pipes get a wide one instead of 80 squeezed columns."""
    from rich.console import Console

    c = Console(stderr=stderr, quiet=quiet)
    return c if c.is_terminal else Console(stderr=stderr, quiet=quiet, width=160)


def _fail(exc: BaseException) -> typer.Exit:
    print_error(exc)
    return typer.Exit(EXIT_USAGE)


def _discard_if_empty(d: Path) -> None:
    """Remove a directory this command created when it holds nothing but its lock file and
    empty directories (a failed or refused command leaves nothing behind)."""
    from harness.locks import LOCK_NAME

    if not d.is_dir() or any(p.is_file() and p.name != LOCK_NAME for p in d.rglob("*")):
        return
    for p in sorted(d.rglob("*"), key=lambda p: len(p.parts), reverse=True):
        p.unlink() if p.is_file() else p.rmdir()
    d.rmdir()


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
    max_cost: float | None = _MAX_COST, allow_unpriced: bool = _UNPRICED,
    dry_run: bool = _DRY_RUN, quiet: bool = _QUIET,
) -> None:
    """Play A (pedestrian) against B (vehicle): complete games, written in the data format."""
    from rich.table import Table

    from harness.closedloop.llm import canonical_names, closed_loop_policies
    from harness.closedloop.matches import CONDITION_SETS, initial_conditions
    from harness.openloop.accounting import BudgetExceeded

    conditions = choice("--conditions", conditions, tuple(CONDITION_SETS))
    opts = _llm_opts(registry, templates, cassettes, record_mode, offline, outcome_model,
                     paper_threshold, max_cost, allow_unpriced)
    display = _display(quiet)
    hold = None
    table = Table(title=f"match ({conditions} initial conditions, seed {seed})")
    for col in ("pedestrian", "vehicle", "games", "ped score", "veh score", "total",
                "collisions", "timeouts", "ped first"):
        table.add_column(col)
    created = out is not None and not out.exists()
    playing = False
    try:
        a, b = canonical_names([ped, veh], opts)
        pairs = [(a, b)] + ([(b, a)] if swap else [])
        _prepare(pairs, games, opts, "match", initial_conditions(conditions, games, seed),
                 display, dry_run)
        hold = None if out is None else DirLock(out, "match directory")  # one writer
        with closed_loop_policies([ped, veh], opts) as s:
            pols = s.policies
            pairs = [(pols[0], pols[1])] + ([(pols[1], pols[0])] if swap else [])
            for pa, pb in pairs if out is not None else ():  # checked before any play
                note = _match_dir_state(_assignment_dir(out, pa, pb),
                                        _match_key(pa, pb, games, seed, conditions))
                if note:
                    display.err.print(note)
            try:
                playing = True
                with display.games(len(pairs) * games, s.stats) as update:
                    for k, (pa, pb) in enumerate(pairs):
                        _play_assignment(pa, pb, games, seed, conditions, out, s.predictor,
                                         table, lambda done, k=k: update(k * games + done),
                                         display.err)
            except BudgetExceeded as exc:
                if len(table.rows):
                    _console().print(table)
                raise _budget_stop(exc, s, display, f"{len(table.rows)} of {len(pairs)} "
                                   "role assignments played and kept") from None
            display.usage(s.stats)
        _console().print(table)
    except (ValueError, KeyError, FileNotFoundError) as exc:
        if not playing:
            raise _fail(exc) from None
        print_error(exc)  # the play failed: exit 1, as a failed condition of `harness run`
        raise typer.Exit(EXIT_FAILED) from None
    finally:
        if hold is not None:
            hold.release()
        if created:
            _discard_if_empty(out)


def _match_key(a, b, games: int, seed: int, conditions: str) -> dict:
    return {"ped": a.name, "veh": b.name, "games": games, "seed": seed,
            "conditions": conditions}


def _assignment_dir(out: Path | None, a, b) -> Path | None:
    return None if out is None else out / f"{_slug(a.name)}--{_slug(b.name)}"


def _play_assignment(a, b, games: int, seed: int, conditions: str, out: Path | None,
                     predictor, table, update, err) -> None:
    """One role assignment of ``harness match``: played, summarised into ``table``, written
    under ``out``."""
    from harness.closedloop.matches import play_pairing
    from harness.data.io import write_dataset

    key = _match_key(a, b, games, seed, conditions)
    sub = _assignment_dir(out, a, b)
    res = asyncio.run(play_pairing(a, b, games, seed=seed, conditions=conditions,
                                   predictor=predictor,
                                   on_step=lambda _s, running: update(int((~running).sum()))))
    sm = res.summary()
    table.add_row(a.name, b.name, str(sm["games"]), f"{sm['ped_score']:.2f}",
                  f"{sm['veh_score']:.2f}", f"{sm['total_score']:.2f}",
                  f"{100 * sm['collision_share']:.1f}%", f"{100 * sm['timeout_share']:.1f}%",
                  f"{100 * sm['ped_first_share']:.1f}%")
    if sub is not None:
        d = write_dataset(res.dataset(), sub,
                          info={"description": f"closed-loop games: {a.name} (pedestrian) vs "
                                f"{b.name} (vehicle)", "conditions": conditions, "seed": seed,
                                "match": key})
        err.print(f"games: {d}")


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
    quiet: bool = _QUIET,
    registry: Path | None = _REGISTRY, templates: Path | None = _TEMPLATES,
    cassettes: Path | None = _CASSETTES, record_mode: str = _RECORD, offline: bool = _OFFLINE,
    outcome_model: Path | None = _OUTCOME, paper_threshold: bool = _PAPER_THR,
    max_cost: float | None = _MAX_COST, allow_unpriced: bool = _UNPRICED,
    dry_run: bool = _DRY_RUN,
    backend: str = typer.Option("local", "--backend", help="local | ray: every pairing a Ray "
                                "task (pip install 'harness[ray]'; not for LLM policies)."),
    address: str | None = typer.Option(None, "--address", help="Ray cluster to join (e.g. "
                                       "auto; default: a local instance). With --backend ray."),
) -> None:
    """The round robin of Methods 4.4: every ordered pairing, self-play included."""
    from pydantic import ValidationError

    from harness.closedloop.llm import canonical_names, closed_loop_policies
    from harness.closedloop.matches import CONDITION_SETS, initial_conditions
    from harness.closedloop.tournament import (
        TournamentConfig,
        TournamentError,
        pairings_left,
        run_tournament,
    )
    from harness.openloop.accounting import BudgetExceeded
    from harness.report.closedloop import (
        build_report,
        synthetic_note,
        to_rich_table,
        write_reports,
    )

    conditions = choice("--conditions", conditions, tuple(CONDITION_SETS))
    backend = choice("--backend", backend, ("local", "ray"))
    names = [p for n in policies for p in n.split(",") if p.strip()]
    opts = _llm_opts(registry, templates, cassettes, record_mode, offline, outcome_model,
                     paper_threshold, max_cost, allow_unpriced)
    display = _display(quiet)
    err = display.err
    try:
        cfg = TournamentConfig(policies=tuple(canonical_names(names, opts)), games=games,
                               seed=seed, conditions=conditions, self_play=not no_self_play)
    except ValidationError as exc:
        raise _fail(ValueError("; ".join(
            f"{'.'.join(str(x) for x in e['loc'])}: {e['msg']}" for e in exc.errors()))) from None
    except (ValueError, KeyError, FileNotFoundError) as exc:
        raise _fail(exc) from None
    out = out or _default_out("tournament", cfg.model_dump_json())
    hold = None
    try:
        left = pairings_left(cfg, out)
        _prepare(left, games, opts, "tournament", initial_conditions(conditions, games, seed),
                 display, dry_run)
        hold = DirLock(out, "tournament directory")  # games and reports: one writer
        with closed_loop_policies(names, opts) as s:
            pols = s.policies
            cfg = cfg.model_copy(update={"policies": tuple(p.name for p in pols)})
            err.print(f"tournament directory: {out}")
            try:
                with display.games(len(cfg.pairings()) * games, s.stats) as update:
                    res = asyncio.run(run_tournament(
                        cfg, pols, out, predictor=s.predictor, backend=backend,
                        address=address, log=err.print,
                        on_games=lambda done, _total: update(done)))
            except BudgetExceeded as exc:
                n = len(cfg.pairings()) - len(pairings_left(cfg, out))
                raise _budget_stop(exc, s, display, f"{n} of {len(cfg.pairings())} pairings "
                                   f"played and kept in {out / 'games.csv'}; no report; the "
                                   "same command resumes") from None
            display.usage(s.stats)
    except (ValueError, KeyError, FileNotFoundError, TournamentError, ImportError) as exc:
        if hold is not None:
            hold.release()
        raise _fail(exc) from None
    except typer.Exit:
        if hold is not None:
            hold.release()
        raise
    names = list(cfg.policies)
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
    max_cost: float | None = _MAX_COST, allow_unpriced: bool = _UNPRICED,
    dry_run: bool = _DRY_RUN, quiet: bool = _QUIET,
) -> None:
    """Simulated human-AI evaluation (Fig. 4a): 24 new synthetic participants play every
    policy in the full factorial (policy x role x position x speed)."""
    from harness.closedloop.humanai import human_baseline_slots, humanai_games, run_humanai
    from harness.closedloop.llm import canonical_names, closed_loop_policies
    from harness.closedloop.matches import initial_conditions
    from harness.data.io import load_dataset
    from harness.openloop.accounting import BudgetExceeded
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
                     paper_threshold, max_cost, allow_unpriced)
    display = _display(quiet)
    err = display.err
    hold = None
    try:
        per_policy = humanai_games(1)  # every participant x role x 3 x 3 conditions
        _prepare([(n, "participant") for n in canonical_names(names, opts)], per_policy, opts,
                 "humanai", initial_conditions("paper", 9, seed), display, dry_run)
        hold = None if out is None else DirLock(out, "humanai directory")  # one writer
        if data is None:
            if not (default_data_path() / "frames.csv").exists():
                err.print("generating the default synthetic population (seed 0) ...")
            data = ensure_default_data()
        ds = load_dataset(data)
        with closed_loop_policies(names, opts) as s:
            pols = s.policies
            note = None if out is None else _humanai_dir_state(out, [p.name for p in pols], seed)
            if note:
                err.print(note)
            try:
                with display.games(humanai_games(len(pols)), s.stats) as update:
                    res = asyncio.run(run_humanai(pols, seed=seed, predictor=s.predictor,
                                                  on_games=lambda done, _n: update(done)))
            except BudgetExceeded as exc:
                raise _budget_stop(exc, s, display, "the evaluation plays as one batch: no "
                                   "trial was complete, nothing is written; the answers so "
                                   "far are in the cassettes (a rerun replays them)") from None
            display.usage(s.stats)
    except (ValueError, KeyError, FileNotFoundError) as exc:
        if hold is not None:
            hold.release()
        raise _fail(exc) from None
    except typer.Exit:
        if hold is not None:
            hold.release()
        raise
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
