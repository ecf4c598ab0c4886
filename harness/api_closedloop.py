"""The closed loop's library entry points (re-exported by :mod:`harness.api`): the only
orchestrators of ``harness tournament``, ``harness match`` and ``harness humanai``; the
commands parse options and hand in a display (docs/closedloop.md).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@contextlib.contextmanager
def _writing(d: Path | None, what: str) -> Iterator[None]:
    """One writer of ``d`` for the block (:class:`~harness.locks.DirLock`); a directory the
    block created and left empty (a refusal, a failed play) is removed."""
    from harness.closedloop.matchdir import discard_if_empty
    from harness.locks import DirLock

    created = d is not None and not d.exists()
    hold = None if d is None else DirLock(d, what)
    try:
        yield
    finally:
        if hold is not None:
            hold.release()
        if created:
            discard_if_empty(d)


def _setup(llm, display, log):
    """An orchestrator's ``(options, display, log)``: ``llm`` as
    :class:`~harness.closedloop.llm.LLMOptions` (a dict of its fields; ``None``: the
    defaults), a silent display and a log that drops its lines where none is given."""
    from harness.closedloop.llm import LLMOptions
    from harness.openloop.display import SilentDisplay

    opts = LLMOptions(**llm) if isinstance(llm, dict) else (llm or LLMOptions())
    return opts, display or SilentDisplay(), log or (lambda _msg: None)


def _preflight(what: str, pairs: list, games: int, opts, display, initial, dry_run: bool):
    """The ``llm:`` policies' plan of ``games`` games per pairing (the preflight on
    ``display``, the endpoint check unless ``dry_run``); a dry run shows its estimates."""
    from harness.closedloop.llm import ClosedLoopPlan, decisions_per_game, preflight_play

    plan = preflight_play(pairs, games, opts, what=what, display=display, initial=initial,
                          check=not dry_run)
    if dry_run:
        display.closed_loop_estimates(plan or ClosedLoopPlan(
            what, len(pairs) * games, {}, decisions_per_game()))
    return plan


@dataclass
class TournamentOutcome:
    """What :func:`tournament` returns.

    Attributes:
        out: the tournament directory.
        report: the :class:`~harness.report.closedloop.ClosedLoopReport` (also written as
            report.{md,csv,json,html}); ``None`` for a dry run.
        games: every game (:class:`~harness.closedloop.tournament.TournamentGames`).
        stats: the LLM counters (``None`` without ``llm:`` policies).
        plan: the :class:`~harness.closedloop.llm.ClosedLoopPlan` of the ``llm:`` policies
            (``None`` without them).
        config: the configuration, with the names the policies give themselves.
        paths: the report files written.
    """

    out: Path
    report: Any = None
    games: Any = None
    stats: Any = None
    plan: Any = None
    config: Any = None
    paths: list[str] = field(default_factory=list)

    def __iter__(self):  # ``report, games = harness.tournament(...)`` as before
        return iter((self.report, self.games))


def tournament_dir(config) -> Path:
    """The default directory of a tournament: derived from its configuration (policy names as
    they name themselves), the same for ``harness tournament`` and :func:`tournament`, so
    each resumes the other's."""
    from harness.paths import runs_dir

    return runs_dir() / f"tournament-{config.identity()}"


def tournament(config, *, out: str | Path | None = None, backend: str = "local",
               address: str | None = None, llm=None, display=None, dry_run: bool = False,
               log=None) -> TournamentOutcome:
    """Play (or resume) a round-robin tournament (Methods 4.4) and write its report: the one
    orchestrator of ``harness tournament``.

    Args:
        config: a :class:`~harness.closedloop.tournament.TournamentConfig` (policy names are
            resolved by the registry, ``llm:<model>/<strategy>`` included).
        out: the output directory (default: :func:`tournament_dir`).
        backend, address: ``ray`` plays every pairing as a Ray task (on the cluster at
            ``address``; see :func:`~harness.closedloop.tournament.run_tournament`).
        llm: how ``llm:`` policies reach their models: a
            :class:`~harness.closedloop.llm.LLMOptions` (the one
            :class:`~harness.runs.llm.LLMConfig` and the outcome model) or a dict of its fields.
        display: a :class:`~harness.openloop.display.Display` for the preflight, progress
            and usage (``None``: silent; the CLI hands in its rich one).
        dry_run: plan only (the preflight and estimate on ``display``); nothing is played or
            written.
        log: one-line messages (the directory, a resume, pairings played again).

    Returns:
        The :class:`TournamentOutcome` (iterates as ``(report, games)``).

    Raises:
        LLMSkipped: an ``llm:`` policy can neither call its model nor replay it (nothing is
            played).
        PreflightRefused: a live model's endpoint is unreachable or rejects its key.
        BudgetExceeded: ``llm.max_cost`` was reached: the pairings played are kept in the
            directory's games.csv (the same call resumes); no report is written.
        TournamentError, DirectoryLocked: the directory holds another tournament, or another
            process writes it.
    """
    from harness.closedloop.llm import canonical_names, closed_loop_policies
    from harness.closedloop.matches import initial_conditions
    from harness.closedloop.tournament import pairings_left, run_tournament
    from harness.openloop.accounting import BudgetExceeded

    opts, display, log = _setup(llm, display, log)
    config = config.model_copy(update={"policies": tuple(canonical_names(config.policies,
                                                                         opts))})
    d = Path(out) if out is not None else tournament_dir(config)
    left = pairings_left(config, d)
    plan = _preflight("tournament", left, config.games, opts, display, initial_conditions(
        config.conditions, config.games, config.seed), dry_run)
    if dry_run:
        return TournamentOutcome(d, plan=plan, config=config)
    with _writing(d, "tournament directory"), closed_loop_policies(config.policies, opts,
                                                                   run_dir=d) as s:
        log(f"tournament directory: {d}")
        try:
            with display.games(len(config.pairings()) * config.games, s.stats) as update:
                games = asyncio.run(run_tournament(
                    config, s.policies, d, predictor=s.predictor, backend=backend,
                    address=address, log=log,
                    on_games=lambda done, _total: (update(done), s.flush_spend())))
        except BudgetExceeded as exc:
            if s.stats is not None:
                s.stats.budget_stop = str(exc)
            raise
        finally:
            display.usage(s.stats)
        rep, paths = _tournament_report(config, s.policies, games, d)
        return TournamentOutcome(d, rep, games, s.stats, plan, config, paths)


def _tournament_report(config, policies, games, d: Path):
    """The tournament's report, written into ``d``: ``(report, paths)``."""
    from harness.report.closedloop import build_report, synthetic_note, write_reports

    rep = build_report(
        "Round-robin tournament (Methods 4.4)",
        "Closed-loop games between policies in simulation. " + synthetic_note(policies),
        {"games per ordered pairing": config.games, "initial conditions": config.conditions,
         "seed": config.seed, "pairings": len(config.pairings()), "games": len(games),
         "directory": str(d)},
        list(config.policies), games.ped, games.veh, games.ped_score, games.veh_score,
        games.outcome)
    return rep, write_reports(rep, d)


class PlayFailed(RuntimeError):
    """Closed-loop play failed after it started (exit 1, :data:`harness.exitcodes.FAILED`);
    the directories the call created are removed."""


@dataclass
class MatchOutcome:
    """What :func:`match` returns.

    Attributes:
        results: one :class:`~harness.closedloop.matches.PairingResult` per role assignment
            played (fewer than planned when ``stats.budget_stop`` is set).
        dirs: the data set written per assignment (``out`` given).
        stats: the LLM counters (``None`` without ``llm:`` policies; ``stats.budget_stop``:
            why ``max_cost`` stopped the play).
        plan: the :class:`~harness.closedloop.llm.ClosedLoopPlan` (``None`` without
            ``llm:`` policies).
        planned: role assignments planned.
    """

    results: list = field(default_factory=list)
    dirs: list[Path] = field(default_factory=list)
    stats: Any = None
    plan: Any = None
    planned: int = 0


def match(ped: str, veh: str, *, games: int = 100, seed: int = 0, conditions: str = "paper",
          swap: bool = False, out: str | Path | None = None, llm=None, display=None,
          dry_run: bool = False, log=None) -> MatchOutcome:
    """Play ``ped`` (pedestrian) against ``veh`` (vehicle), and with ``swap`` the swapped
    assignment: the one orchestrator of ``harness match``. With ``out`` every assignment's
    games are written there as a data set (docs/data-format.md).

    Raises:
        LLMSkipped, PreflightRefused, ValueError: before anything is played (an unknown
            policy, a directory holding other games: naming what changed).
        DirectoryLocked: another process writes ``out``.
        PlayFailed: the play failed (the directories this call created are removed).
    """
    from harness.closedloop.llm import canonical_names, closed_loop_policies
    from harness.closedloop.matches import initial_conditions

    opts, display, log = _setup(llm, display, log)
    a, b = canonical_names([ped, veh], opts)
    pairs = [(a, b)] + ([(b, a)] if swap else [])
    plan = _preflight("match", pairs, games, opts, display,
                      initial_conditions(conditions, games, seed), dry_run)
    res = MatchOutcome(plan=plan, planned=len(pairs))
    if dry_run:
        return res
    d = None if out is None else Path(out)
    with _writing(d, "match directory"), closed_loop_policies([ped, veh], opts,
                                                              run_dir=d) as s:
        res.stats = s.stats
        _play_match(s, swap, games, seed, conditions, d, display, log, res)
    return res


def _play_match(s, swap: bool, games: int, seed: int, conditions: str, d: Path | None,
                display, log, res: MatchOutcome) -> None:
    """The role assignments of :func:`match`, each written under ``d`` as it ends."""
    from harness.closedloop.matchdir import assignment_dir, dir_state, match_key
    from harness.closedloop.matches import play_pairing
    from harness.data.io import write_dataset
    from harness.openloop.accounting import BudgetExceeded

    pols = s.policies
    pairs = [(pols[0], pols[1])] + ([(pols[1], pols[0])] if swap else [])
    keys = [match_key(pa, pb, games, seed, conditions) for pa, pb in pairs]
    for (pa, pb), key in zip(pairs, keys, strict=True) if d is not None else ():
        note = dir_state(assignment_dir(d, pa.name, pb.name), key)  # before any play
        if note:
            log(note)
    try:
        with display.games(len(pairs) * games, s.stats) as update:
            for k, ((pa, pb), key) in enumerate(zip(pairs, keys, strict=True)):
                r = asyncio.run(play_pairing(
                    pa, pb, games, seed=seed, conditions=conditions, predictor=s.predictor,
                    on_step=lambda _s, running, k=k: (update(k * games
                                                             + int((~running).sum())),
                                                      s.flush_spend())))
                res.results.append(r)
                if d is not None:
                    sub = write_dataset(r.dataset(), assignment_dir(d, pa.name, pb.name), info={
                        "description": f"closed-loop games: {pa.name} (pedestrian) vs "
                        f"{pb.name} (vehicle)", "conditions": conditions, "seed": seed,
                        "match": key})
                    res.dirs.append(sub)
                    log(f"games: {sub}")
    except BudgetExceeded as exc:
        s.stats.budget_stop = str(exc)
    except (ValueError, KeyError, RuntimeError, OSError) as exc:
        raise PlayFailed(f"{type(exc).__name__}: {exc}" if not isinstance(exc, ValueError)
                         else str(exc)) from exc
    finally:
        display.usage(s.stats)


@dataclass
class HumanAIOutcome:
    """What :func:`humanai` returns: the report (``None`` for a dry run or a budget stop),
    the files written, the directory, the LLM counters and plan."""

    report: Any = None
    paths: list[str] = field(default_factory=list)
    out: Path | None = None
    stats: Any = None
    plan: Any = None


def humanai(policies, *, seed: int = 0, data: str | Path | None = None,
            out: str | Path | None = None, llm=None, display=None, dry_run: bool = False,
            log=None) -> HumanAIOutcome:
    """The simulated human-AI evaluation (Fig. 4a): the one orchestrator of ``harness
    humanai``. 24 synthetic participants play every policy in the full factorial; the report
    is written into ``out`` (default: derived from the policies, the seed and the data).

    Raises:
        LLMSkipped, PreflightRefused, ValueError: before anything is played.
        BudgetExceeded: ``max_cost`` was reached (the evaluation plays as one batch: nothing
            is written; the answers so far are in the cassettes).
    """
    from harness.closedloop.humanai import humanai_games, run_humanai
    from harness.closedloop.llm import canonical_names, closed_loop_policies
    from harness.closedloop.matchdir import humanai_dir_state
    from harness.closedloop.matches import initial_conditions
    from harness.data.io import load_dataset
    from harness.openloop.accounting import BudgetExceeded
    from harness.openloop.session import default_data_path, ensure_default_data

    opts, display, log = _setup(llm, display, log)
    names = list(policies)
    per_policy = humanai_games(1)  # every participant x role x 3 x 3 conditions
    plan = _preflight("humanai", [(n, "participant") for n in canonical_names(names, opts)],
                      per_policy, opts, display, initial_conditions("paper", 9, seed), dry_run)
    if dry_run:
        return HumanAIOutcome(plan=plan)
    d = None if out is None else Path(out)
    with _writing(d, "humanai directory"):
        if data is None:
            if not (default_data_path() / "frames.csv").exists():
                log("generating the default synthetic population (seed 0) ...")
            data = ensure_default_data()
        ds = load_dataset(data)
        with closed_loop_policies(names, opts, run_dir=d) as s:
            pols = s.policies
            note = None if d is None else humanai_dir_state(d, [p.name for p in pols], seed)
            if note:
                log(note)
            try:
                with display.games(humanai_games(len(pols)), s.stats) as update:
                    res = asyncio.run(run_humanai(
                        pols, seed=seed, predictor=s.predictor,
                        on_games=lambda done, _n: (update(done), s.flush_spend())))
            except BudgetExceeded as exc:
                s.stats.budget_stop = str(exc)
                raise
            finally:
                display.usage(s.stats)
        rep, paths, d = _humanai_report(pols, res, ds, seed, d)
        return HumanAIOutcome(rep, paths, d, s.stats, plan)


def _humanai_report(pols, res, ds, seed: int, d: Path | None):
    """The evaluation's report, written: ``(report, paths, directory)``."""
    import hashlib

    from harness.closedloop.humanai import human_baseline_slots
    from harness.locks import locked_dir
    from harness.paths import runs_dir
    from harness.report.closedloop import build_report, synthetic_note, write_reports
    from harness.stats.closedloop import summarise

    base = summarise("Hum.", *human_baseline_slots(ds))
    ped, veh, ps, vs, outcome = res.columns()
    names = [p.name for p in pols]
    synth = "synthetic" if ds.synthetic else "recorded"
    rep = build_report(
        "Simulated human-AI evaluation (Fig. 4a)",
        "SYNTHETIC PARTICIPANTS: the 24 players are simulated human proxies "
        "(docs/population.md), not people; Hum. is the human-human baseline of the "
        f"{synth} data set {ds.name!r}. " + synthetic_note(pols),
        {"participants": 24, "trials per participant": len(res.trial) // 24, "blocks": 6,
         "seed": seed, "baseline data": ds.name,
         "participants' mean score per policy": ", ".join(
             f"{n}: {res.participant_score[res.policy == n].mean():.2f}" for n in names)},
        names, ped, veh, ps, vs, outcome, tournament=False, baseline=base)
    if d is None:
        key = f"{names}|{seed}|{ds.content_hash()}"
        d = runs_dir() / f"humanai-{hashlib.sha256(key.encode()).hexdigest()[:12]}"
    with locked_dir(d, "humanai directory"):  # (nested when out was given)
        paths = write_reports(rep, d)
    return rep, paths, d
