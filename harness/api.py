"""The library entry points: what the commands run, callable from a notebook.

* :func:`run` — the open-loop evaluation of Methods 4.2 (``harness run``) from a
  :class:`~harness.openloop.config.RunConfig`;
* :func:`tournament` — the round robin of Methods 4.4 (``harness tournament``) from a
  :class:`~harness.closedloop.tournament.TournamentConfig`;
* :func:`load_run` — a run directory as pandas DataFrames.

Like ``cli.py`` this module only wires the stages together; it is imported lazily by
``harness/__init__.py`` so that ``import harness`` stays cheap.
"""

from __future__ import annotations

import asyncio
import fnmatch
import hashlib
import json
import os
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from harness import exitcodes
from harness.openloop.config import ConfigError, RunConfig, make_config


@dataclass
class RunOutcome:
    """What :func:`run` returns.

    Attributes:
        exit_code: :mod:`harness.exitcodes`: ``OK``, ``FAILED`` (a condition failed or the
            run was interrupted), ``USAGE`` (invalid input) or ``BUDGET`` (``--max-cost``
            stopped the live calls).
        run_dir: the run directory (``None`` if the run never started).
        leaderboard: the ranked leaderboard (``None`` on failure before it).
        stats: the run's counters.
        preflight: the preflight rows (one per selected model).
        messages: what went wrong, one line each.
    """

    exit_code: int
    run_dir: Path | None = None
    leaderboard: Any = None
    stats: Any = None
    preflight: list = field(default_factory=list)
    messages: list[str] = field(default_factory=list)


def _references(spec: str) -> list[str]:
    from harness.policies import REFERENCE_NAMES

    if spec.strip().lower() == "all":
        return list(REFERENCE_NAMES)
    if spec.strip().lower() == "none":
        return []
    out: list[str] = []
    for part in (p.strip().lower() for p in spec.split(",") if p.strip()):
        hits = [r for r in REFERENCE_NAMES if fnmatch.fnmatchcase(r, part)]
        if not hits:
            import difflib

            close = difflib.get_close_matches(part, REFERENCE_NAMES, n=2)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise ConfigError(f"--references: unknown reference agent {part!r}{hint} (known: "
                              f"{', '.join(REFERENCE_NAMES)})")
        out += [h for h in hits if h not in out]
    return out


def default_run_id(identity: dict[str, Any], conditions: dict[str, dict[str, Any]],
                   shard: tuple[int, int] | None = None) -> str:
    """The default run directory's id: the run-level identity and every condition's identity
    (models, strategies, templates, parameters, references), so the same command resumes and
    another configuration never shares the directory; a shard's id ends in ``-shardKofN``."""
    key = json.dumps({"run": identity,
                      "conditions": sorted((a, c["identity"]) for a, c in conditions.items())},
                     sort_keys=True, default=str)
    rid = "run-" + hashlib.sha256(key.encode()).hexdigest()[:12]
    return rid if shard is None else f"{rid}-shard{shard[0]}of{shard[1]}"


def run(config: RunConfig | None = None, *, console=None, command: str | None = None,
        **options: Any) -> RunOutcome:
    """Run the open-loop evaluation (Methods 4.2) and build its leaderboard.

    Args:
        config: the run configuration (or give its fields as keyword ``options``).
        console: a rich console for the preflight, progress and leaderboard (``None``: a
            quiet run that prints nothing).
        command: the command line recorded in the manifest.

    Returns:
        The :class:`RunOutcome`; results and reports are in ``outcome.run_dir``.

    Raises:
        ConfigError: invalid options (only when ``config`` is built from ``options``).
    """
    cfg = config if config is not None else make_config(options, "harness.run")
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    from harness.openloop.execute import restore_torch_threads

    # torch runs one thread wherever this run uses it (parallelism is processes,
    # docs/openloop.md "Workers"): set where it is first needed, so that a run served from the
    # caches does not import torch at all; given back here
    try:
        return _run(cfg, console, command)
    finally:
        restore_torch_threads()


def _run(cfg: RunConfig, console, command: str | None) -> RunOutcome:
    from rich.console import Console

    from harness.ui import progress_task

    # errors always go to the given console; progress, tables and notes only without --quiet
    err = console if console is not None else Console(quiet=True)
    con = err if not cfg.quiet else Console(quiet=True)
    t0 = time.monotonic()
    out = RunOutcome(exitcodes.OK)
    command = command or "harness.run(" + ", ".join(
        f"{k}={v!r}" for k, v in cfg.model_dump(exclude_defaults=True).items()) + ")"

    from harness.data.io import load_dataset
    from harness.openloop import session
    from harness.openloop.rundir import RunDir, RunDirError
    from harness.openloop.runner import (
        LLMCondition,
        Runner,
        chunks_for_concurrency,
        llm_chunk_size,
    )
    from harness.paths import cache_dir, runs_dir
    from harness.prompts import PARSER_VERSION, resolve_strategies
    from harness.prompts import load_registry as load_templates
    from harness.providers.cassette import default_cassette_dir
    from harness.providers.registry import load_registry, select_models

    def fail(msg: str, code: int = exitcodes.USAGE) -> RunOutcome:
        out.exit_code = code
        out.messages.append(msg)
        from rich.markup import escape

        # one line however long (soft_wrap), and a message's brackets are not markup
        err.print(f"[red]error:[/] {escape(msg)}", highlight=False, soft_wrap=True)
        return out

    # ---- selections (fail fast on typos, before any heavy work) ----------------------------
    try:
        refs = _references(cfg.references)
        if "human" not in refs:  # the baseline of every comparison (Fig. 2) is always played
            refs.insert(0, "human")
        reg = load_registry(cfg.registry)
        specs = [] if cfg.models.strip().lower() == "none" else select_models(reg, cfg.models)
        treg = load_templates(cfg.templates)
        strats = resolve_strategies(cfg.strategies, treg)  # a typo is refused even with no models
        if not specs:
            strats = []
    except (ValueError, KeyError, FileNotFoundError, OSError) as exc:
        return fail(str(exc).strip("'\""))
    cassette_dir = Path(cfg.cassettes) if cfg.cassettes else default_cassette_dir()
    mode = cfg.effective_record_mode()
    parser = {"parser_version": PARSER_VERSION, "strict_protocol": cfg.strict_protocol}

    # ---- data, outcome model, keyframes ----------------------------------------------------
    data = cfg.data
    from harness.game import load_game_config

    try:
        game = load_game_config(cfg.game_path())
    except (ValueError, FileNotFoundError, OSError) as exc:
        return fail(f"--game: {exc}")
    cadence = cfg.cadence()
    try:
        if data is None:
            path = session.default_data_path()
            if not (path / "frames.csv").exists():
                con.print(f"generating the default synthetic population (seed 0) into "
                          f"{path.parent} ...")
                with progress_task(con, "playing 6,912 games", unit="games") as update:
                    session.ensure_default_data(progress=update)
            data = path
        dataset = load_dataset(data, config=game)  # checked against the scenario's ranges
    except (ValueError, FileNotFoundError, OSError) as exc:
        return fail(str(exc))
    from harness.norms.metrics import RecordedOutcomes
    from harness.norms.outcome_model import load_outcome_model

    try:
        model = load_outcome_model(cfg.outcome_model)
    except (ValueError, FileNotFoundError, OSError) as exc:
        return fail(f"--outcome-model: {exc}")
    if cfg.backend == "local":  # the recorded frames' outputs too are spread over processes
        model.workers = cfg.effective_workers()
    ocache = cache_dir() / "outcomes"
    if not RecordedOutcomes.cached(dataset, model, ocache):
        from harness.openloop.execute import set_torch_threads

        set_torch_threads(1)
        con.print(f"outcome model on the {int(dataset.offsets[-1]):,} recorded frames (once "
                  f"per data set and model; cached in {ocache})")
    with progress_task(con, "recorded frames", unit="windows") as update:
        open_loop_data = session.prepare_data(dataset, model, paper_threshold=cfg.paper_threshold,
                                              cache=ocache, progress=update, config=game,
                                              cadence=cadence)
    try:
        kfs = session.select_keyframes(dataset, cfg.n_keyframes(), cfg.seed, cfg.keyframes_file)
    except (ValueError, FileNotFoundError, OSError) as exc:
        return fail(str(exc))

    # ---- preflight -------------------------------------------------------------------------
    from harness.providers.limits import LocalCassettes

    store = LocalCassettes(cassette_dir)  # each cassette read once: preflight, then play
    conditions: list[LLMCondition] = []
    skipped: dict[str, str] = {}
    if specs:
        from rich.table import Table

        from harness.openloop.rollout import keyframe_context
        from harness.openloop.runner import keyframe_batch

        sample = keyframe_context(open_loop_data, keyframe_batch(kfs[:1], dataset.index_of)) \
            if kfs else None
        try:
            rows = session.preflight(specs, strats, treg, cassette_dir=cassette_dir,
                                     offline=cfg.offline, n_keyframes=len(kfs),
                                     sample_context=sample, cassettes=store)
        except Exception as exc:  # a broken template: name it, never a traceback
            return fail(f"preflight: {type(exc).__name__}: {exc}")
        out.preflight = rows
        table = Table(title="preflight", title_justify="left")
        for col in ("model", "credentials", "cassette", "mode", "planned calls", "est. cost",
                    "note"):
            table.add_column(col)
        for r in rows:
            cost = "?" if r.estimated_cost_usd is None else f"${r.estimated_cost_usd:,.2f}"
            style = {"skip": "yellow", "replay": "cyan", "live": "green"}[r.mode]
            table.add_row(r.model, r.credentials, str(r.coverage), f"[{style}]{r.mode}[/]",
                          f"{r.planned_calls:,}", cost, r.reason)
        con.print(table)
        unbounded = []
        if cfg.max_cost is not None:  # docs/openloop.md "Preflight"
            from harness.providers.accounting import price_known

            live_models = {r.model for r in rows if r.mode == "live"}
            unbounded = [s.name for s in specs if s.name in live_models and not price_known(s)]
        if unbounded:
            out.messages.append(f"--max-cost cannot bound {', '.join(unbounded)}")
            err.print(f"[yellow]warning:[/] --max-cost {cfg.max_cost:g} USD cannot bound "
                      f"{', '.join(unbounded)}: the price is unknown (in neither the registry's "
                      "prices nor litellm's price map), so those calls' cost is not counted",
                      highlight=False, soft_wrap=True)
        skipped = {r.model: r.reason for r in rows if r.mode == "skip"}
        if skipped and cfg.strict:
            return fail(f"--strict and {len(skipped)} model(s) skipped: "
                        + ", ".join(f"{m} ({why})" for m, why in skipped.items()))
        for r in rows:
            if r.mode != "skip":
                conditions += [LLMCondition(r.model, s, r.mode) for s in strats]

    # ---- run directory ---------------------------------------------------------------------
    used = [s for s in specs if any(c.model == s.name for c in conditions)]
    identity = session.run_identity(dataset=dataset, model=model, keyframe_seed=cfg.seed,
                                    keyframes_file=cfg.keyframes_file,
                                    entropy_threshold=open_loop_data.entropy_threshold,
                                    parser=parser, config=game, cadence=cadence)
    from harness.prompts import TemplateError

    try:
        entries = session.condition_entries(conditions, refs, templates=treg, specs=used,
                                            parser=parser)
    except TemplateError as exc:
        return fail(str(exc))
    man = session.manifest(command=command, dataset=dataset, model=model, keyframes=kfs,
                           identity=identity, conditions=entries, skipped=skipped,
                           record_mode=mode, offline=cfg.offline, data_path=Path(data),
                           models={s.name: s for s in used})
    shard = cfg.shard_spec()
    if shard is not None:  # a shard's directory holds its part only; merged by leaderboard
        man["shard"] = cfg.shard
    run_dir = cfg.run_dir or runs_dir() / default_run_id(identity, entries, shard)
    try:
        rd = RunDir(Path(run_dir), man)
    except RunDirError as exc:
        return fail(str(exc))
    out.run_dir = rd.path
    con.print(f"run directory: {rd.path}")
    if dataset.synthetic:
        con.print("[yellow]data: synthetic human-proxy population "
                  f"({dataset.name}); figures are not the paper's human data.[/]")

    # ---- play ------------------------------------------------------------------------------
    if cfg.concurrency is not None:
        reg = reg.with_overrides(concurrency=cfg.concurrency)
    per_model = max((s.concurrency for s in reg.models if any(c.model == s.name
                                                               for c in conditions)), default=32)
    live = any(c.mode == "live" for c in conditions)
    chunk = llm_chunk_size(per_model) if live else 128
    if live and cfg.backend == "local":
        # litellm's import (about 3 s) and its first-call work here, once: before the play
        # clock starts and before any worker is forked (workers inherit both instead of each
        # doing them again)
        from harness.providers.lite import warm_up

        live_models = {c.model for c in conditions if c.mode == "live"}
        warm_up(sorted({m for s in reg.models if s.name in live_models
                        for m in (s.litellm_model, *(d.litellm_model or s.litellm_model
                                                     for d in s.deployments))}))
    from harness.openloop.execute import LLMOptions, play_local
    from harness.policies import PolicyContext, resolve

    pctx = PolicyContext(config=game, dataset=dataset,
                         decision_interval=cadence.decision_interval)
    runner = Runner(open_loop_data, kfs, session.make_predictor(model), rd,
                    references=[resolve(r, pctx) for r in refs], conditions=conditions,
                    chunk_size=chunk, chunks_in_flight=chunks_for_concurrency(per_model, chunk),
                    max_failures=cfg.max_failures,
                    reference_cache=cache_dir() / "reference-results", shard=shard)
    out.stats = runner.stats
    llm = LLMOptions(reg, treg, cassette_dir, mode, cfg.offline, cfg.use_cache, cfg.max_cost,
                     cfg.strict_protocol, store, cfg.templates) if conditions else None
    agents = [*refs, *(c.agent for c in conditions)]
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    progress = Progress(TextColumn("{task.description:<28}"), BarColumn(), MofNCompleteColumn(),
                        TimeElapsedColumn(), TextColumn("{task.fields[info]}"), console=con,
                        disable=cfg.quiet)
    tasks = {a: progress.add_task(a, total=len(runner.planned[a]),
                                  completed=runner.stats.keyframes_done.get(a, 0), info="")
             for a in agents}

    def on_progress(stats) -> None:
        rate = f"{stats.calls_per_s():.1f} calls/s"
        for a in agents:
            c = stats.per_agent.get(a)
            info = ""
            if c is not None:
                info = (f"{rate}  calls {c.calls}  retries {c.retries}  violations "
                        f"{c.violations}  failed {c.failed}  "
                        + ("$?" if c.cost_unknown else f"${c.cost_usd:.4f}"))
            progress.update(tasks[a], completed=stats.keyframes_done.get(a, 0), info=info)

    runner.on_progress = on_progress
    try:
        if cfg.backend == "ray":
            from harness.openloop.raybackend import play_ray

            used = play_ray(runner, cfg=cfg, model=model, llm=llm, display=lambda: progress)
            con.print(f"played on Ray: {used} shard task(s)")
        else:
            used = play_local(runner, workers=cfg.effective_workers(), model=model, llm=llm,
                              display=lambda: progress)
            if used > 1:
                con.print(f"played by {used} worker processes")
    except KeyboardInterrupt:
        out.messages.append("interrupted")
        err.print("[yellow]interrupted: finished chunks are saved; run the same command to "
                  "resume.[/]")
        out.exit_code = exitcodes.FAILED
    except Exception as exc:  # a worker pool or cluster that failed: the chunks are saved
        from harness.openloop.workers import WorkerError

        if not isinstance(exc, WorkerError | ImportError | ConnectionError):
            raise
        out.messages.append(str(exc))
        err.print(f"[red]error:[/] {exc}", highlight=False, soft_wrap=True)
        out.exit_code = exitcodes.FAILED
    finally:
        from harness.openloop.runner import write_summary

        write_summary(rd.path / "summary.json", runner.stats)
        rd.close()
        store.close()
    for agent, why in runner.stats.failed.items():
        out.messages.append(f"{agent}: {why}")
        if agent == "__budget__":
            err.print(f"[yellow]stopped:[/] {why}", soft_wrap=True)
            out.exit_code = max(out.exit_code, exitcodes.BUDGET)
        else:
            err.print(f"[red]{agent} failed:[/] {why}", highlight=False, soft_wrap=True)
            if out.exit_code != exitcodes.BUDGET:
                out.exit_code = exitcodes.FAILED

    # ---- leaderboard -----------------------------------------------------------------------
    try:
        from harness.report import build_leaderboard
        from harness.report.formats import to_csv, to_json, to_markdown, to_rich_table
        from harness.report.html import to_html
        from harness.report.rundir import from_records

        results, decisions, info = from_records(rd.records())  # no re-reading (issue 16)
        kf_ids = {k["keyframe_id"] for k in kfs}
        wanted = set(agents) | {"human"}  # the human baseline is every comparison's anchor
        results = [r for r in results if r.keyframe_id in kf_ids and r.agent in wanted]
        decisions = [d for d in decisions if d.keyframe_id in kf_ids and d.agent in wanted]
        info["n_planned"] = len(kfs)
        info["skipped"] = skipped
        lb = build_leaderboard(results, decisions, run_info=info, seed=cfg.seed,
                               include_incomplete=cfg.include_incomplete)
        (rd.path / "leaderboard.md").write_text(to_markdown(lb))
        (rd.path / "leaderboard.csv").write_text(to_csv(lb))
        (rd.path / "leaderboard.json").write_text(to_json(lb))
        (rd.path / "report.html").write_text(to_html(lb))
        out.leaderboard = lb
        if console is not None and not cfg.quiet:
            from harness.ui import console as ui_console

            shown = ui_console(stderr=False)
            if lb.disclaimer:
                shown.print(f"[bold yellow]!! {lb.disclaimer}[/]")
            shown.print(to_rich_table(lb))
        con.print(f"reports: {rd.path}/leaderboard.{{md,csv,json}}, {rd.path}/report.html "
                  f"({time.monotonic() - t0:.1f} s)")
    except Exception as exc:  # the results are on disk; a report failure must not hide that
        out.messages.append(f"leaderboard failed: {exc}")
        err.print(f"[red]leaderboard failed:[/] {type(exc).__name__}: {exc}; results are in "
                  f"{rd.path}")
        out.exit_code = out.exit_code or exitcodes.FAILED
    return out


def command_line() -> str:
    """The current process's command line, for manifests."""
    return "harness " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def load_run(run_dir: str | Path):
    """A run directory as pandas DataFrames: ``(results, decisions)`` (committed records:
    one row per keyframe result and per decision; see docs/openloop.md for the columns).

    Raises:
        FileNotFoundError, ValueError: not a run directory, or a damaged one.
    """
    from dataclasses import asdict

    import pandas as pd

    from harness.openloop.rundir import read_run

    rec = read_run(run_dir)
    results = pd.DataFrame([asdict(r) for r in rec.results])
    decisions = pd.DataFrame([asdict(d) for d in rec.decisions])
    results.attrs["manifest"] = rec.manifest
    decisions.attrs["manifest"] = rec.manifest
    return results, decisions


def tournament(config, *, out: str | Path | None = None, console=None, backend: str = "local",
               address: str | None = None):
    """Play (or resume) a round-robin tournament (Methods 4.4) and return its report.

    Args:
        config: a :class:`~harness.closedloop.tournament.TournamentConfig` (policy names are
            resolved by the registry; ``llm:`` policies are not supported here: use the
            ``harness tournament`` command, which sets up the provider client).
        out: the output directory (default: derived from the configuration).
        console: a rich console for progress (``None``: silent).
        backend, address: ``ray`` plays every pairing as a Ray task (on the cluster at
            ``address``; see :func:`~harness.closedloop.tournament.run_tournament`).

    Returns:
        ``(report, games)``: the :class:`~harness.report.closedloop.ClosedLoopReport` (also
        written as report.{md,csv,json,html}) and every game.
    """
    from harness.closedloop.tournament import run_tournament
    from harness.paths import runs_dir
    from harness.policies import resolve
    from harness.report.closedloop import build_report, synthetic_note, write_reports

    pols = [resolve(n) for n in config.policies]
    names = tuple(p.name for p in pols)
    config = config.model_copy(update={"policies": names})
    d = Path(out) if out is not None else runs_dir() / f"tournament-{config.identity()}"
    games = asyncio.run(run_tournament(config, pols, d, backend=backend, address=address))
    rep = build_report("Round-robin tournament (Methods 4.4)",
                       "Closed-loop games between policies in simulation. "
                       + synthetic_note(pols),
                       {"games per ordered pairing": config.games, "seed": config.seed,
                        "initial conditions": config.conditions, "directory": str(d)},
                       names, games.ped, games.veh, games.ped_score, games.veh_score,
                       games.outcome)
    write_reports(rep, d)
    return rep, games
