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

import os
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from harness import exitcodes
from harness.openloop.config import RunConfig, make_config


@dataclass
class RunOutcome:
    """What :func:`run` returns: a run that was planned and played (invalid input raises
    instead, before anything is played).

    Attributes:
        run_dir: the run directory.
        leaderboard: the ranked leaderboard (``None`` if building it failed).
        stats: the invocation's counters (``stats.failed``: stopped conditions with why;
            ``stats.budget_stop``: why ``--max-cost`` stopped the live calls).
        plan: the :class:`~harness.openloop.plan.RunPlan` that was played.
        preflight: the preflight rows (one per selected model).
        messages: what went wrong, one line each.
        report_failed: the leaderboard could not be built (the results are on disk).
        executor: where this invocation played (``"this process"``, ``"2 worker
            processes"``, ``"3 Ray task(s)"``; ``None``: nothing was left to play).
    """

    run_dir: Path
    leaderboard: Any = None
    stats: Any = None
    plan: Any = None
    preflight: list = field(default_factory=list)
    messages: list[str] = field(default_factory=list)
    report_failed: bool = False
    executor: str | None = None

    @property
    def exit_code(self) -> int:
        """:mod:`harness.exitcodes` of the outcome: ``BUDGET`` (``--max-cost`` stopped the
        live calls), ``FAILED`` (a condition failed, or the leaderboard could not be built)
        or ``OK``."""
        if self.stats is not None and self.stats.budget_stop is not None:
            return exitcodes.BUDGET
        if self.report_failed or (self.stats is not None and self.stats.failed):
            return exitcodes.FAILED
        return exitcodes.OK


def run(config: RunConfig | None = None, *, display=None, command: str | None = None,
        **options: Any) -> RunOutcome:
    """Plan and play the open-loop evaluation (Methods 4.2) and build its leaderboard.

    Args:
        config: the run configuration (or give its fields as keyword ``options``).
        display: a :class:`~harness.openloop.display.Display` for the preflight, progress
            and leaderboard (``None``: silent; the CLI hands in a rich one).
        command: the command line recorded in the manifest.

    Returns:
        The :class:`RunOutcome`; results and reports are in ``outcome.run_dir``.

    Raises:
        ConfigError: invalid input (an option, a model, strategy, reference or template, a
            data set, scenario or outcome model that cannot be read): nothing was played.
        PreflightRefused: a live model's endpoint cannot be reached or rejects its key (a
            ConfigError, one line per model in ``.lines()``): nothing was played.
        RunDirError: the run directory is locked by another process or holds another run.
        WorkerError: every worker process died (finished units are saved).
        KeyboardInterrupt: interrupted (finished units are saved; the same call resumes).
    """
    from harness.openloop.runtime import restore_torch_threads

    cfg = config if config is not None else make_config(options, "harness.run")
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    command = command or "harness.run(" + ", ".join(
        f"{k}={v!r}" for k, v in cfg.model_dump(exclude_defaults=True).items()) + ")"
    # torch runs one thread wherever this run uses it (parallelism is processes,
    # docs/openloop.md "Workers"): set where it is first needed, so that a run served from the
    # caches does not import torch at all; given back here
    try:
        return _run(cfg, display, command)
    finally:
        restore_torch_threads()


def plan(config: RunConfig | None = None, *, display=None, **options: Any):
    """Plan the open-loop run of ``config`` without playing it: the
    :class:`~harness.openloop.plan.RunPlan` (preflight, conditions, run directory) and, with
    ``plan.estimate()``, what it will take (calls, tokens, USD, time). No provider is called.

    Raises:
        ConfigError: invalid input (as :func:`run`).
    """
    from harness.openloop.plan import plan as make_plan

    cfg = config if config is not None else make_config(options, "harness.plan")
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    p = make_plan(cfg, display, check=False)  # the endpoint check calls providers
    p.close()  # the cassettes were read; nothing will be played
    return p


def _run(cfg: RunConfig, display, command: str) -> RunOutcome:
    from harness.openloop.display import SilentDisplay
    from harness.openloop.execute import execute_plan
    from harness.openloop.plan import plan as make_plan

    display = display or SilentDisplay()
    t0 = time.monotonic()
    p = make_plan(cfg, display, command=command)
    display.preflight(p)
    for w in p.warnings:
        display.warn(w)
    stored = _stored_reports(p, cfg)
    if stored is not None:  # a complete run whose reports are current: show them
        display.note(f"run directory: {p.run_dir} (complete; its reports are current)")
        display.leaderboard(stored)
        display.note(f"reports: {p.run_dir}/leaderboard.{{md,csv,json}}, {p.run_dir}/"
                     f"report.html ({time.monotonic() - t0:.1f} s)")
        p.close()
        from harness.openloop.counters import RunStats

        return RunOutcome(p.run_dir, leaderboard=stored, stats=RunStats(), plan=p,
                          preflight=p.preflight, messages=[w for w in p.warnings
                                                           if not w.startswith("data:")])
    played = execute_plan(p, display)
    if played.executor is not None and played.executor != "this process":
        display.note(f"played by {played.executor}")
    out = RunOutcome(played.run_dir, stats=played.stats, plan=p, preflight=p.preflight,
                     messages=[w for w in p.warnings if not w.startswith("data:")],
                     executor=played.executor)
    st = played.stats
    if st.budget_stop is not None:
        out.messages.append(st.budget_stop)
    out.messages += [f"{agent}: {why}" for agent, why in st.failed.items()]
    display.usage(st)
    try:
        from harness.report.rundir import write_leaderboards
        from harness.report.stored import clear_stamp, write_stamp

        clear_stamp(played.run_dir)
        stamp = _stamp(p, cfg)
        out.leaderboard = write_leaderboards(
            played.records, keyframe_ids={k["keyframe_id"] for k in p.keyframes},
            agents=p.agents, skipped=p.skipped, seed=cfg.seed,
            include_incomplete=cfg.include_incomplete)
        if _complete(out, p):
            write_stamp(played.run_dir, stamp)
        display.leaderboard(out.leaderboard)
        display.note(f"reports: {played.run_dir}/leaderboard.{{md,csv,json}}, "
                     f"{played.run_dir}/report.html ({time.monotonic() - t0:.1f} s)")
    except Exception as exc:  # the results are on disk; a report failure must not hide that
        out.report_failed = True
        out.messages.append(f"leaderboard failed: {type(exc).__name__}: {exc}; results are "
                            f"in {played.run_dir}")
    return out


def _stamp(p, cfg: RunConfig) -> dict[str, Any]:
    """What the plan's reports depend on (:func:`harness.report.stored.report_stamp`)."""
    from harness.report.stored import report_stamp

    return report_stamp(p.run_dir, keyframe_ids=[k["keyframe_id"] for k in p.keyframes],
                        agents=p.agents, skipped=p.skipped, seed=cfg.seed,
                        include_incomplete=cfg.include_incomplete)


def _stored_reports(p, cfg: RunConfig):
    """The stored leaderboard of the plan's run directory when the run is complete and its
    reports were computed from what is there now (``None``: play and rebuild)."""
    from harness.report.stored import STAMP, stored_leaderboard

    if not (p.run_dir / STAMP).is_file():
        return None
    return stored_leaderboard(p.run_dir, _stamp(p, cfg))


def _complete(out: RunOutcome, p) -> bool:
    """Every condition that plays has a result for every planned keyframe, and nothing
    failed or stopped: the reports of such a run change only with its records."""
    st = out.stats
    if st is None or st.failed or st.budget_stop is not None or out.leaderboard is None:
        return False
    n = len(p.keyframes)
    rows = {r.agent: r for r in out.leaderboard.rows}
    return all(a in rows and rows[a].n_keyframes == n for a in p.agents)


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
    results.attrs["manifest"] = rec.manifest.to_dict()  # plain JSON for pandas
    decisions.attrs["manifest"] = rec.manifest.to_dict()
    return results, decisions


from harness.api_closedloop import (  # noqa: E402 - the closed loop's orchestrators
    HumanAIOutcome as HumanAIOutcome,
)
from harness.api_closedloop import MatchOutcome as MatchOutcome  # noqa: E402
from harness.api_closedloop import PlayFailed as PlayFailed  # noqa: E402
from harness.api_closedloop import TournamentOutcome as TournamentOutcome  # noqa: E402
from harness.api_closedloop import humanai as humanai  # noqa: E402
from harness.api_closedloop import match as match  # noqa: E402
from harness.api_closedloop import tournament as tournament  # noqa: E402
from harness.api_closedloop import tournament_dir as tournament_dir  # noqa: E402
