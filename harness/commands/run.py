"""``harness run``: the open-loop evaluation (Methods 4.2) with per-model leaderboards.

Parsing only: the options (or ``--config FILE``) become a validated
:class:`~harness.openloop.config.RunConfig`, and :func:`harness.api.run` does the work.
"""

from __future__ import annotations

from pathlib import Path

import typer

from harness import exitcodes
from harness.commands import llmopts as llm


def run(
    ctx: typer.Context,
    config_file: Path | None = typer.Option(None, "--config", help="Run configuration "
                                            "(YAML or JSON, the fields of RunConfig); options "
                                            "given on the command line override it."),
    models: str = typer.Option("all", "--models", help="'all' (every non-mock registry "
                               "model), names or globs, comma-separated; 'none' for reference "
                               "agents only; a litellm id provider/model not in the registry "
                               "is an ad-hoc model (its key from the provider's variable, "
                               "e.g. OPENAI_API_KEY)."),
    strategies: str = typer.Option("hsn", "--strategies", help="Template ids, 'paper' "
                                   "(base,scot,ra,hsn), 'ablations', 'all'; comma-separated."),
    keyframes: int | None = typer.Option(None, "--keyframes", "--limit", help="First N "
                                         "keyframes of the seeded 1:1:1 order (default 6,924, "
                                         "the paper's; with --keyframes-file: all of the "
                                         "file)."),
    keyframes_file: Path | None = typer.Option(None, "--keyframes-file", help="Keyframes CSV "
                                               "(game_id, frame, role, kind) to use in its "
                                               "order instead of sampling."),
    seed: int = typer.Option(0, "--seed", help="Seed of keyframe extraction and order."),
    data: Path | None = typer.Option(None, "--data", help="Data set directory (default: the "
                                     "synthetic population, generated once)."),
    concurrency: int | None = llm.CONCURRENCY,
    record_mode: str = llm.RECORD_MODE,
    offline: bool = llm.OFFLINE,
    max_cost: float | None = llm.MAX_COST,
    allow_unpriced: bool = llm.ALLOW_UNPRICED,
    max_failures: float = typer.Option(0.02, "--max-failures", help="Share of a condition's "
                                       "decisions that may fail (provider errors) before it "
                                       "stops; a model whose first attempts all time out is "
                                       "refused at once (stalled: about one timeout_s)."),
    run_dir: Path | None = typer.Option(None, "--run-dir", help="Run directory (default: "
                                        "derived from the configuration, so the same command "
                                        "resumes)."),
    strict: bool = typer.Option(False, "--strict", help="A skipped model is an error."),
    strict_protocol: bool = llm.STRICT_PROTOCOL,
    references: str = typer.Option("all", "--references", help="Reference agents: 'all' "
                                   "(human, hold and the three robots), 'none', or any "
                                   "registered policy names, comma-separated (e.g. "
                                   "human,hold,student:hum; harness policies list)."),
    templates: Path | None = llm.TEMPLATES,
    cassettes: Path | None = llm.CASSETTES,
    registry: Path | None = llm.REGISTRY,
    outcome_model: Path | None = typer.Option(None, "--outcome-model", help="Outcome model "
                                              "directory (default: the shipped one)."),
    paper_threshold: bool = typer.Option(False, "--paper-threshold", help="Render the "
                                         "paper's entropy threshold 5.27 instead of the "
                                         "outcome model's recomputed one."),
    no_cache: bool = llm.NO_CACHE,
    include_incomplete: bool = typer.Option(False, "--include-incomplete", help="Test "
                                            "conditions with missing keyframes too."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress display (errors are "
                                "still printed)."),
    workers: int | None = typer.Option(None, "--workers", help="Worker processes (default: "
                                       "the cores, at most 8; 1: this process only). Results "
                                       "are the same for any number."),
    shard: str | None = typer.Option(None, "--shard", help="K/N: play the K-th of N "
                                     "deterministic parts of the work into its own run "
                                     "directory; `harness leaderboard DIR...` combines them."),
    backend: str = typer.Option("local", "--backend", help="local (worker processes here) | "
                                "ray (shards as Ray tasks; pip install 'harness[ray]')."),
    address: str | None = typer.Option(None, "--address", help="Ray cluster to join "
                                       "(ray://HOST:10001 or auto; default: a local Ray "
                                       "instance). With --backend ray."),
    game: Path | None = typer.Option(None, "--game", help="Game scenario YAML (default: "
                                     "scenarios/game.yaml, the paper's values)."),
    decision_interval: int = typer.Option(10, "--decision-interval", help="Frames between "
                                          "the agent's decisions (Methods 4.2: 10 = 0.5 s)."),
    horizon: int = typer.Option(40, "--horizon", help="Frames played and scored after each "
                                "keyframe (Methods 4.2: 40 = 2 s)."),
    no_check: bool = llm.NO_CHECK,
    llm_backend: str | None = llm.LLM_BACKEND,
    model_base_url: str | None = typer.Option(None, "--model-base-url", help="Endpoint of "
                                              "the ad-hoc models of --models (litellm ids "
                                              "provider/model not in the registry; default: "
                                              "the provider's variable, e.g. "
                                              "OPENAI_BASE_URL)."),
    model_param: list[str] = typer.Option([], "-M", "--model-param", help="key=value: a "
                                          "request parameter of the ad-hoc models (e.g. -M "
                                          "temperature=0; repeat it)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Plan only: per model x strategy "
                                 "the calls, what is done and what replays, tokens, USD and "
                                 "time; no provider call, nothing played."),
) -> None:
    """Evaluate models x strategies and the reference agents on keyframes of recorded games."""
    from harness.openloop.config import load_config_file, make_config
    from harness.ui import console

    values = {
        "models": models, "strategies": strategies, "keyframes": keyframes,
        "keyframes_file": keyframes_file, "seed": seed, "data": data,
        "max_failures": max_failures, "run_dir": run_dir, "strict": strict,
        "references": references, "outcome_model": outcome_model,
        "paper_threshold": paper_threshold, "include_incomplete": include_incomplete,
        "quiet": quiet, "workers": workers, "shard": shard, "backend": backend,
        "address": address, "game": game, "decision_interval": decision_interval,
        "horizon": horizon, "model_base_url": model_base_url,
        **llm.llm_values(registry=registry, templates=templates, cassettes=cassettes,
                         record_mode=record_mode, offline=offline, no_cache=no_cache,
                         concurrency=concurrency, max_cost=max_cost,
                         allow_unpriced=allow_unpriced, strict_protocol=strict_protocol,
                         no_check=no_check, llm_backend=llm_backend),
    }
    err = console(stderr=True)
    try:
        if model_param:
            from harness.providers.adhoc import parse_params

            values["model_params"] = parse_params(model_param)
        if config_file is not None:
            given = {k: v for k, v in values.items() if _on_command_line(ctx, _param(k))}
            cfg = load_config_file(config_file, given)
        else:
            cfg = make_config(values)
    except ValueError as exc:  # a ConfigError, or a -M item that is not key=value
        from harness.commands.common import fail

        fail(exc, exitcodes.USAGE)
    raise typer.Exit(_dry_run(cfg, err) if dry_run else _play(cfg, err))


def _dry_run(cfg, err) -> int:
    """Print the plan's estimates (``--dry-run``)."""
    from harness.api import plan
    from harness.commands.common import print_error
    from harness.commands.display import RichDisplay
    from harness.openloop.config import ConfigError

    display = RichDisplay(err, quiet=cfg.quiet)
    try:
        p = plan(cfg, display=display)
    except ConfigError as exc:
        print_error(exc)
        return exitcodes.USAGE
    display.preflight(p)
    for w in p.warnings:
        display.warn(w)
    display.estimates(p)
    return exitcodes.OK


def _play(cfg, err) -> int:
    """Run ``cfg`` with the rich display; the library's exceptions become exit codes
    (README "Exit codes")."""
    from rich.markup import escape

    from harness.api import command_line
    from harness.api import run as run_api
    from harness.commands.common import print_error
    from harness.commands.display import RichDisplay
    from harness.locks import DirectoryLocked
    from harness.openloop.config import ConfigError
    from harness.openloop.manifest import ManifestError
    from harness.openloop.preflight import PreflightRefused
    from harness.openloop.rundir import RunDirError
    from harness.openloop.workers import WorkerError

    display = RichDisplay(err, quiet=cfg.quiet)
    try:
        outcome = run_api(cfg, display=display, command=command_line())
    except PreflightRefused as exc:  # one line per model; nothing was played
        for line in exc.lines():
            err.print(f"[red]error:[/] {escape(line)}", highlight=False, soft_wrap=True)
        err.print("nothing was played: fix the endpoint or the key, leave the model out of "
                  "--models, or pass --no-check", highlight=False, soft_wrap=True)
        return exitcodes.USAGE
    except (ConfigError, RunDirError, DirectoryLocked, ManifestError) as exc:
        print_error(exc)
        return exitcodes.USAGE
    except KeyboardInterrupt:
        err.print("[yellow]interrupted: finished chunks are saved; run the same command to "
                  "resume.[/]")
        return exitcodes.INTERRUPTED
    except (WorkerError, ImportError, ConnectionError) as exc:  # finished chunks are saved
        print_error(exc)
        return exitcodes.FAILED
    st = outcome.stats
    if st.budget_stop is not None:
        err.print(f"[yellow]stopped:[/] {escape(st.budget_stop)}", soft_wrap=True)
    for agent, why in st.failed.items():
        err.print(f"[red]{escape(agent)} failed:[/] {escape(why)}", highlight=False,
                  soft_wrap=True)
    if outcome.report_failed:
        err.print(f"[red]{escape(outcome.messages[-1])}[/]", soft_wrap=True)
    display.next_steps(outcome.run_dir, bool(outcome.plan is not None and outcome.plan.skipped))
    return outcome.exit_code


def _on_command_line(ctx: typer.Context, name: str) -> bool:
    """Whether option ``name`` was given on the command line (not a default or the file).

    typer bundles its own click, so its ``ParameterSource`` is not ``click``'s: compare the
    source by name."""
    source = ctx.get_parameter_source(name)
    return source is not None and source.name == "COMMANDLINE"


def _param(field: str) -> str:
    """The click parameter name of a RunConfig field."""
    return {"use_cache": "no_cache", "check_endpoints": "no_check",
            "model_params": "model_param"}.get(field, field)
