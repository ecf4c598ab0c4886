"""The body of ``harness run`` (imported only when the command runs: it loads numpy, torch and,
for live models, litellm)."""

from __future__ import annotations

import asyncio
import fnmatch
import os
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_BUDGET = 0, 1, 2, 3


def _references(spec: str) -> list[str]:
    from harness.policies import REFERENCE_NAMES as REFERENCE_AGENTS

    if spec == "all":
        return list(REFERENCE_AGENTS)
    if spec == "none":
        return []
    out = []
    for part in (p.strip() for p in spec.split(",") if p.strip()):
        hits = [r for r in REFERENCE_AGENTS if fnmatch.fnmatchcase(r, part)]
        if not hits:
            raise ValueError(f"unknown reference agent {part!r}; known: {', '.join(REFERENCE_AGENTS)}")
        out += [h for h in hits if h not in out]
    return out


def execute(*, command: str, models: str, strategies: str, keyframes: int | None, seed: int,
            data: Path | None, keyframes_file: Path | None, concurrency: int | None, record_mode: str, offline: bool,
            max_cost: float | None, run_dir: Path | None, strict: bool, references: str,
            templates: Path | None, cassettes: Path | None, registry: Path | None,
            outcome_model: Path | None, paper_threshold: bool, use_cache: bool,
            quiet: bool) -> int:
    """Run the open loop; return the exit code."""
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    console = Console(stderr=True, quiet=quiet)
    if not console.is_terminal:  # logs and pipes: do not squeeze tables into 80 columns
        console = Console(stderr=True, quiet=quiet, width=160)
    out = Console() if Console().is_terminal else Console(width=220)
    t0 = time.monotonic()

    from harness.data.io import load_dataset
    from harness.openloop import session as S
    from harness.openloop.rundir import RunDir, RunDirError
    from harness.openloop.runner import (
        LLMCondition,
        Runner,
        chunks_for_concurrency,
        default_run_id,
        llm_chunk_size,
    )
    from harness.paths import runs_dir
    from harness.prompts import load_registry as load_templates
    from harness.prompts import resolve_strategies
    from harness.providers.cassette import default_cassette_dir, normalize_mode
    from harness.providers.registry import load_registry, select_models

    # ---- selections (fail fast on typos, before any heavy work) ----------------------------
    try:
        refs = _references(references)
        if "human" not in refs:  # the baseline of every comparison (Fig. 2) is always played
            refs.insert(0, "human")
        reg = load_registry(registry)
        specs = [] if models == "none" else select_models(reg, models)
        treg = load_templates(templates)
        strats = resolve_strategies(strategies, treg) if specs else []
        mode = "none" if offline else normalize_mode(record_mode)
    except (ValueError, KeyError, FileNotFoundError) as exc:
        console.print(f"[red]error:[/] {exc}")
        return EXIT_USAGE
    cassette_dir = Path(cassettes) if cassettes else default_cassette_dir()

    # ---- data, outcome model, keyframes ----------------------------------------------------
    if data is None:
        path = S.default_data_path()
        if not (path / "frames.csv").exists():
            console.print(f"generating the default synthetic population (seed 0) into {path.parent} ...")
            with console.status("playing 6,912 games"):
                S.ensure_default_data()
        data = path
    try:
        dataset = load_dataset(data, cache=True)
    except (ValueError, FileNotFoundError) as exc:
        console.print(f"[red]error:[/] {exc}")
        return EXIT_USAGE
    from harness.norms.outcome_model import load_outcome_model

    model = load_outcome_model(outcome_model)
    with console.status("outcome model on the recorded frames (cached)"):
        from harness.paths import cache_dir

        oldata = S.prepare_data(dataset, model, paper_threshold=paper_threshold,
                                cache=cache_dir() / "outcomes")
    try:
        if keyframes is None and keyframes_file is None:
            keyframes = S.DEFAULT_KEYFRAMES
        kfs = S.select_keyframes(dataset, keyframes, seed, keyframes_file)
    except ValueError as exc:
        console.print(f"[red]error:[/] {exc}")
        return EXIT_USAGE

    # ---- preflight -------------------------------------------------------------------------
    conditions: list[LLMCondition] = []
    if specs:
        sample = None
        if kfs:
            from harness.openloop.rollout import keyframe_context
            from harness.openloop.runner import keyframe_batch

            sample = keyframe_context(oldata, keyframe_batch(kfs[:1], dataset.index_of))
        rows = S.preflight(specs, strats, treg, cassette_dir=cassette_dir, offline=offline,
                           n_keyframes=len(kfs), sample_context=sample)
        table = Table(title="preflight", title_justify="left")
        for col in ("model", "credentials", "cassette", "mode", "planned calls", "est. cost",
                    "note"):
            table.add_column(col)
        for r in rows:
            cost = "?" if r.estimated_cost_usd is None else f"${r.estimated_cost_usd:,.2f}"
            style = {"skip": "yellow", "replay": "cyan", "live": "green"}[r.mode]
            table.add_row(r.model, r.credentials, str(r.coverage), f"[{style}]{r.mode}[/]",
                          f"{r.planned_calls:,}", cost, r.reason)
        console.print(table)
        skipped = [r for r in rows if r.mode == "skip"]
        if skipped and strict:
            console.print(f"[red]error:[/] --strict and {len(skipped)} model(s) skipped: "
                          + ", ".join(f"{r.model} ({r.reason})" for r in skipped))
            return EXIT_USAGE
        for r in rows:
            if r.mode != "skip":
                conditions += [LLMCondition(r.model, s, r.mode) for s in strats]

    # ---- run directory ---------------------------------------------------------------------
    man = S.manifest(command=command, dataset=dataset, model=model, keyframes=kfs,
                     keyframe_seed=seed, conditions=conditions, references=refs,
                     templates=treg if conditions else None,
                     specs=[s for s in specs if any(c.model == s.name for c in conditions)],
                     record_mode=mode, offline=offline,
                     entropy_threshold=oldata.entropy_threshold)
    if run_dir is None:
        run_dir = runs_dir() / default_run_id({
            "data": man["data_hash"], "model": man["outcome_model_hash"], "seed": seed,
            "threshold": oldata.entropy_threshold,
            "keyframes_file": str(keyframes_file) if keyframes_file else None})
    try:
        rd = RunDir(run_dir, man)
    except RunDirError as exc:
        console.print(f"[red]error:[/] {exc}")
        return EXIT_USAGE
    console.print(f"run directory: {rd.path}")
    if dataset.synthetic:
        console.print("[yellow]data: synthetic human-proxy population "
                      f"({dataset.name}); figures are not the paper's human data.[/]")

    # ---- play ------------------------------------------------------------------------------
    client = None
    setup = None
    if conditions:
        from harness.providers.client import ProviderClient

        if concurrency is not None:
            reg = _with_concurrency(reg, concurrency)
        client = ProviderClient(reg, cassette_dir=cassette_dir, record_mode=mode,
                                offline=offline, use_cache=use_cache)
        setup = S.LLMSetup.for_data(treg, client, oldata, max_cost=max_cost)
    per_model = max((s.concurrency for s in reg.models if any(c.model == s.name
                                                               for c in conditions)), default=32)
    # live calls: small chunks, many in flight, to keep the provider saturated; replay only:
    # big chunks (the outcome model and the vectorised simulation then dominate)
    live = any(c.mode == "live" for c in conditions)
    chunk = llm_chunk_size(per_model) if live else 128
    from harness.policies import PolicyContext, resolve

    pctx = PolicyContext(config=oldata.config, dataset=dataset)
    runner = Runner(oldata, kfs, S.make_predictor(model), rd,
                    references=[resolve(r, pctx) for r in refs], conditions=conditions,
                    policy_for=(lambda c: setup.llm_policy(c.model, c.strategy)) if setup
                    else None, chunk_size=chunk,
                    chunks_in_flight=chunks_for_concurrency(per_model, chunk))
    if setup is not None:
        setup.stats = runner.stats
    agents = [*refs, *(c.agent for c in conditions)]
    code = EXIT_OK
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    progress = Progress(TextColumn("{task.description:<28}"), BarColumn(), MofNCompleteColumn(),
                        TimeElapsedColumn(), TextColumn("{task.fields[info]}"), console=console,
                        disable=quiet)
    tasks = {a: progress.add_task(a, total=len(kfs), completed=runner.stats.keyframes_done.get(a, 0),
                                  info="") for a in agents}

    def on_progress(stats) -> None:
        info = (f"{stats.calls_per_s():.1f} calls/s  retries {stats.retries}  "
                f"violations {stats.violations}  ${stats.cost_usd:.4f}")
        for a in agents:
            progress.update(tasks[a], completed=stats.keyframes_done.get(a, 0),
                            info=info if a in stats.keyframes_done and "/" in a else "")

    runner.on_progress = on_progress
    try:
        with progress:
            runner.run_references()
            if conditions:
                asyncio.run(runner.run_conditions())
    except KeyboardInterrupt:
        console.print("[yellow]interrupted: finished chunks are saved; run the same command to "
                      "resume.[/]")
        code = EXIT_FAILED
    finally:
        if client is not None:
            client.close()
        from harness.openloop.runner import write_summary

        write_summary(rd.path / "summary.json", runner.stats)
        rd.close()
    for agent, err in runner.stats.failed.items():
        if agent == "__budget__":
            console.print(f"[yellow]stopped:[/] {err}")
            code = EXIT_BUDGET
        else:
            console.print(f"[red]{agent} failed:[/] {err}")
            code = EXIT_FAILED

    # ---- leaderboard -----------------------------------------------------------------------
    try:
        from harness.report import build_leaderboard
        from harness.report.formats import to_csv, to_json, to_markdown, to_rich_table
        from harness.report.html import to_html
        from harness.report.rundir import load_run

        results, decisions, info = load_run(rd.path)
        kf_ids = {k["keyframe_id"] for k in kfs}
        wanted = set(agents) | {"human"}  # the human baseline is every comparison's anchor
        results = [r for r in results if r.keyframe_id in kf_ids and r.agent in wanted]
        decisions = [d for d in decisions if d.keyframe_id in kf_ids and d.agent in wanted]
        lb = build_leaderboard(results, decisions, run_info=info, seed=seed)
        (rd.path / "leaderboard.md").write_text(to_markdown(lb))
        (rd.path / "leaderboard.csv").write_text(to_csv(lb))
        (rd.path / "leaderboard.json").write_text(to_json(lb))
        (rd.path / "report.html").write_text(to_html(lb))
        if lb.disclaimer:
            out.print(f"[bold yellow]!! {lb.disclaimer}[/]")
        out.print(to_rich_table(lb))
        console.print(f"reports: {rd.path}/leaderboard.{{md,csv,json}}, {rd.path}/report.html "
                      f"({time.monotonic() - t0:.1f} s)")
    except Exception as exc:  # the results are on disk; a report failure must not hide that
        console.print(f"[red]leaderboard failed:[/] {type(exc).__name__}: {exc}; results are in "
                      f"{rd.path}")
        code = code or EXIT_FAILED
    return code


def _with_concurrency(reg, concurrency: int):
    """A copy of the registry with every model's concurrency set."""
    models = [m.model_copy(update={"concurrency": concurrency}) for m in reg.models]
    return reg.model_copy(update={"models": models})
