"""``harness run``: the open-loop evaluation (Methods 4.2) with per-model leaderboards.

Wiring only: :mod:`harness.openloop.session` resolves the defaults, :mod:`harness.openloop.runner`
plays the agents, :mod:`harness.report` ranks them.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

import typer


def run(
    models: str = typer.Option("all", "--models", help="'all' (every non-mock registry "
                               "model), names or globs, comma-separated; 'none' for reference "
                               "agents only."),
    strategies: str = typer.Option("hsn", "--strategies", help="Template ids, 'paper' "
                                   "(base,scot,ra,hsn), 'ablations', 'all'; comma-separated."),
    keyframes: int | None = typer.Option(None, "--keyframes", min=1, help="First N keyframes "
                                         "of the seeded 1:1:1 order (default 6,924, the "
                                         "paper's; with --keyframes-file: all of the file)."),
    keyframes_file: Path | None = typer.Option(None, "--keyframes-file", help="Keyframes CSV "
                                               "(game_id, frame, role, kind) to use in its "
                                               "order instead of sampling."),
    seed: int = typer.Option(0, "--seed", help="Seed of keyframe extraction and order."),
    data: Path | None = typer.Option(None, "--data", help="Data set directory (default: the "
                                     "synthetic population, generated once)."),
    concurrency: int | None = typer.Option(None, "--concurrency", min=1, help="Requests in "
                                           "flight per model (default: the registry's)."),
    record_mode: str = typer.Option("new_episodes", "--record-mode", help="Cassette mode: "
                                    "none | once | new_episodes | all."),
    offline: bool = typer.Option(False, "--offline", help="Cassettes only: no network call."),
    max_cost: float | None = typer.Option(None, "--max-cost", help="Stop live calls beyond "
                                          "this many USD (results so far are kept)."),
    run_dir: Path | None = typer.Option(None, "--run-dir", help="Run directory (default: "
                                        "derived from the options, so the same command "
                                        "resumes)."),
    strict: bool = typer.Option(False, "--strict", help="A skipped model is an error."),
    references: str = typer.Option("all", "--references", help="Reference agents: 'all', "
                                   "'none' or names (human, hold, robot-aggressive, "
                                   "robot-neutral, robot-yielding)."),
    templates: Path | None = typer.Option(None, "--templates", help="Extra template "
                                          "directory (also HARNESS_TEMPLATES)."),
    cassettes: Path | None = typer.Option(None, "--cassettes", help="Cassette directory "
                                          "(default: the repository's cassettes/)."),
    registry: Path | None = typer.Option(None, "--registry", help="Model registry YAML "
                                         "(default: scenarios/models.yaml; HARNESS_MODELS)."),
    outcome_model: Path | None = typer.Option(None, "--outcome-model", help="Outcome model "
                                              "directory (default: the shipped one)."),
    paper_threshold: bool = typer.Option(False, "--paper-threshold", help="Render the "
                                         "paper's entropy threshold 5.27 instead of the "
                                         "outcome model's recomputed one."),
    no_cache: bool = typer.Option(False, "--no-cache", help="Do not use the response cache."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress display."),
) -> None:
    """Evaluate models x strategies and the reference agents on keyframes of recorded games."""
    from harness.commands._run_impl import execute

    code = execute(
        command="harness " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
        models=models, strategies=strategies, keyframes=keyframes, seed=seed, data=data,
        keyframes_file=keyframes_file,
        concurrency=concurrency, record_mode=record_mode, offline=offline, max_cost=max_cost,
        run_dir=run_dir, strict=strict, references=references, templates=templates,
        cassettes=cassettes, registry=registry, outcome_model=outcome_model,
        paper_threshold=paper_threshold, use_cache=not no_cache, quiet=quiet,
    )
    raise typer.Exit(code)
