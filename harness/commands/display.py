"""The terminal display of ``harness run``: a rich implementation of
:class:`harness.openloop.display.Display` (the library itself prints nothing)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

from harness.report.terminal import COMPACT, SHORT, Column
from harness.ui import progress_task


class RichDisplay:
    """Notes, long steps, the preflight table and the progress bars on ``console`` (stderr),
    the leaderboard on stdout.

    Args:
        console: a rich console (:func:`harness.ui.console`).
        quiet: only the run directory and warnings (no tables, no progress).
    """

    def __init__(self, console: Any = None, quiet: bool = False) -> None:
        from harness.ui import console as make_console

        self.err = console if console is not None else make_console(stderr=True)
        self.quiet = quiet

    def note(self, text: str) -> None:
        from rich.markup import escape

        if not self.quiet or text.startswith("run directory:"):
            self.err.print(escape(text), highlight=False, soft_wrap=True)

    def warn(self, text: str) -> None:
        from rich.markup import escape

        if text.startswith("data:"):  # the synthetic-data note of every run on such data
            if not self.quiet:
                self.err.print(f"[yellow]{escape(text)}[/]", soft_wrap=True)
            return
        self.err.print(f"[yellow]warning:[/] {escape(text)}", highlight=False, soft_wrap=True)

    @contextlib.contextmanager
    def task(self, description: str, unit: str = "") -> Iterator[Any]:
        with progress_task(None if self.quiet else self.err, description, unit=unit) as update:
            yield update

    def preflight(self, plan: Any) -> None:
        if self.quiet or not plan.preflight:
            return
        from rich.markup import escape

        from harness.report.terminal import fit_table

        checked = any(r.check for r in plan.preflight)
        skipped = [r for r in plan.preflight if r.mode == "skip"]
        costs = _model_costs(plan)
        rows = []
        for r in plan.preflight:
            if r.mode == "skip" and len(skipped) > 1:
                continue  # folded into one line below
            cost = costs.get(r.model) if r.mode == "live" else None
            if cost is None:
                cost = ("–" if r.mode == "skip" else "?" if r.estimated_cost_usd is None
                        else f"${r.estimated_cost_usd:,.2f}")
            style = {"skip": "yellow", "replay": "cyan", "live": "green"}[r.mode]
            rows.append([escape(r.model), escape(r.credentials), str(r.coverage),
                         f"[{style}]{r.mode}[/]", f"{r.planned_calls:,}", cost,
                         escape(r.reason), *((escape(r.check),) if checked else ())])
        cols = PREFLIGHT_COLUMNS if checked else PREFLIGHT_COLUMNS[:-1]
        if rows:
            self.err.print(fit_table(cols, rows, self.err.width, PREFLIGHT_STEPS,
                                     title="preflight", title_justify="left").table)
        if len(skipped) > 1:
            why = "; ".join(f"{r.model} ({r.reason})" for r in skipped)
            self.err.print(f"[yellow]skipped {len(skipped)} models:[/] {escape(why)}. To "
                           "enable one, set its key in the environment or in a .env file "
                           "(`harness models list` names the variables; `harness models "
                           "check` tests them)", soft_wrap=True, highlight=False)

    def estimates(self, plan: Any) -> None:
        """The dry run's table (``plan.estimate()``) on stdout, then its totals."""
        self._estimate_table(
            f"dry run: {len(plan.keyframes):,} keyframes x {plan.cadence.n_decisions} "
            f"decisions, run directory {plan.run_dir}", plan.estimate(),
            ("calls", "done"), lambda e: (f"{e.calls:,}", f"{e.done:,}"),
            f"{sum(e.calls for e in plan.estimate()):,} calls planned"
            + (" (models marked 'key missing' as if live: set their keys to play them)"
               if any(e.mode == "key missing" for e in plan.estimate()) else ""),
            ("second", "first"))

    def closed_loop_estimates(self, plan: Any) -> None:
        """The dry run of closed-loop play (a :class:`~harness.closedloop.llm.ClosedLoopPlan`)
        on stdout: calls are an upper bound (every game to its time limit)."""
        if not plan.estimates:
            from harness.ui import console

            console(stderr=False).print(f"dry run: {plan.what}: {plan.games:,} games planned; "
                                        "no llm: policy, so no LLM call; nothing was played",
                                        soft_wrap=True)
            return
        self._estimate_table(
            f"dry run: {plan.what}: {plan.games:,} games; LLM calls at most "
            f"{plan.decisions_per_game} per seat and game (every 0.5 s up to the game's time "
            "limit; a game that ends sooner makes fewer)", plan.estimate(),
            ("seats", "calls (at most)"),
            lambda e: (f"{plan.seats.get(e.agent, 0):,}", f"{e.calls:,}"),
            f"{plan.games:,} games planned, at most {plan.planned_calls():,} LLM calls",
            ("first",))

    def _estimate_table(self, title: str, estimates: list, head: tuple[str, str], first,
                        planned: str, drop: tuple[str, ...]) -> None:
        from harness.report.terminal import fit_table
        from harness.ui import console

        rows = []
        total_lo = total_hi = 0.0
        unknown = False
        for e in estimates:
            lo, hi = e.completion_tokens
            if e.cost_usd is None:
                usd, unknown = "?", True
            else:
                usd = (f"${e.cost_usd[0]:,.2f}" if e.cost_usd[0] == e.cost_usd[1]
                       else f"${e.cost_usd[0]:,.2f}-{e.cost_usd[1]:,.2f}")
                total_lo, total_hi = total_lo + e.cost_usd[0], total_hi + e.cost_usd[1]
            rows.append([e.agent, e.mode, *first(e), f"{e.replayed:,}", f"{e.live_calls:,}",
                         f"{e.prompt_tokens:,} ({e.prompt_source})",
                         f"{lo:,}" if lo == hi else f"{lo:,}-{hi:,}", usd,
                         _duration(e.time_s)])
        out = console(stderr=False)
        if estimates:
            cols = (Column("condition", "condition", justify="left", fold=True),
                    Column("mode", "mode", justify="left"),
                    Column("first", head[0]), Column("second", head[1], wrap=True),
                    *ESTIMATE_COLUMNS)
            out.print(fit_table(cols, rows, out.width, (*ESTIMATE_STEPS, *drop), title=title,
                                title_justify="left").table)
        cost = _usd_range(total_lo, total_hi) + (" + unknown prices" if unknown else "")
        out.print(f"{planned}; est. {cost}; nothing was played (run the same command without "
                  "--dry-run)", soft_wrap=True)

    @contextlib.contextmanager
    def games(self, total: int, stats: Any = None, budget: float | None = None
              ) -> Iterator[Any]:
        """The progress of closed-loop games; with ``stats`` the LLM usage after it, USD
        first (with ``budget``, ``--max-cost``: spent of the budget), then what fits of calls
        and tokens."""
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        if budget is None:  # the run's --max-cost, carried by its counters
            budget = getattr(stats, "max_cost", None)
        width = self.err.width
        bar_w = 24 if width >= 160 else 10
        room = width - 6 - bar_w - 2 * len(f"{total}") - 1 - 7 - 4
        progress = Progress(TextColumn("games"), BarColumn(bar_width=bar_w),
                            MofNCompleteColumn(), TimeElapsedColumn(),
                            TextColumn("{task.fields[info]}"), console=self.err,
                            disable=self.quiet)
        task = progress.add_task("games", total=total, info="")

        def update(done: int) -> None:
            info = ""
            if stats is not None:
                usd = "$?" if stats.cost_unknown else f"${stats.cost_usd:.4f}"
                if budget is not None:
                    usd += f" · {_budget_item(stats.run_spent(), budget)}"
                info = _fit_items([usd, f"calls {stats.calls:,}", "tokens "
                                   f"{stats.prompt_tokens + stats.completion_tokens:,}"], room)
            progress.update(task, completed=done, info=info)

        with progress:
            yield update

    def usage(self, stats: Any) -> None:
        """Per LLM condition: calls (live, replayed), retries, violations, tokens and USD;
        unknown prices stay unknown ("?")."""
        if self.quiet or stats is None or not stats.per_agent:
            return
        from harness.report.terminal import fit_table, left_out_line

        rows = [(a, c) for a, c in sorted(stats.per_agent.items())]
        if len(rows) > 1:
            rows.append(("total", stats))
        cells = [[name, f"{c.calls:,}", f"{c.live_calls:,}", f"{c.calls - c.live_calls:,}",
                  f"{c.retries:,}", f"{c.violations:,}", f"{c.prompt_tokens:,}",
                  f"{c.completion_tokens:,}", "?" if c.cost_unknown else f"{c.cost_usd:.4f}"]
                 for name, c in rows]
        fitted = fit_table(USAGE_COLUMNS, cells, self.err.width, USAGE_STEPS, title="usage",
                           title_justify="left")
        if getattr(stats, "max_cost", None) is not None or getattr(stats, "spent_before", 0):
            from harness.openloop.accounting import spent_of_budget

            run = spent_of_budget(stats.run_spent(), stats.max_cost)
            fitted.table.caption = f"this invocation's calls; {run} over every invocation"
            fitted.table.caption_justify = "left"
        self.err.print(fitted.table)
        note = left_out_line(fitted.dropped, self.err.width, "summary.json has every count")
        if note:
            self.err.print(note, style="dim", highlight=False)

    @contextlib.contextmanager
    def playing(self, plan: Any, ledger: Any) -> Iterator[None]:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        budget = getattr(getattr(plan, "config", None), "max_cost", None)
        width = self.err.width
        name_w = max((len(a) for a in plan.agents), default=8)
        digits = len(str(max(map(len, ledger.planned.values()), default=1)))
        # the line: name, bar, done/total, elapsed (and 4 spaces), then the counters: the
        # bar shrinks (to 3) before the spend of the budget would be cut
        fixed = name_w + 2 * digits + 1 + 7 + 4
        need = (len(f"$0.0000 · {_budget_item(budget, budget)}") if budget is not None
                else 8)
        bar_w = max(3, min(24 if width >= 160 else 10, width - fixed - need))
        room = width - fixed - bar_w
        progress = Progress(TextColumn(f"{{task.description:<{name_w}}}"),
                            BarColumn(bar_width=bar_w), MofNCompleteColumn(),
                            TimeElapsedColumn(), TextColumn("{task.fields[info]}"),
                            console=self.err, disable=self.quiet)
        stats = ledger.stats
        tasks = {a: progress.add_task(a, total=len(ledger.planned[a]),
                                      completed=stats.keyframes_done.get(a, 0), info="")
                 for a in plan.agents}

        def on_progress(st) -> None:
            rate = f"{st.calls_per_s():.1f} calls/s"
            for a, task in tasks.items():
                c = st.per_agent.get(a)
                info = "" if c is None else progress_info(c, budget=budget, room=room,
                                                          rate=rate, spent=st.run_spent())
                progress.update(task, completed=st.keyframes_done.get(a, 0), info=info)

        ledger.on_progress = on_progress
        with progress:
            yield

    def next_steps(self, run_dir: Any, skipped: bool) -> None:
        """What to do after a run: look at it, enable skipped models, plan a paid run."""
        if self.quiet:
            return
        steps = [f"harness view {run_dir}   (the keyframes, decisions and the leaderboard)"]
        if skipped:
            steps.append("set a model's key (environment or .env), then `harness models "
                         "check`")
        steps.append("harness run ... --dry-run   (calls, tokens, USD and time before "
                     "paying)")
        self.err.print("next: " + "\n      ".join(steps), highlight=False, soft_wrap=True)

    def leaderboard(self, leaderboard: Any) -> None:
        if self.quiet:
            return
        from harness.report.formats import to_rich_table
        from harness.ui import console

        shown = console(stderr=False)
        if leaderboard.disclaimer:
            shown.print(f"[bold yellow]!! {leaderboard.disclaimer}[/]")
        shown.print(to_rich_table(leaderboard, width=shown.width))


#: The preflight's columns (harness.report.terminal): the model, its mode, calls and cost are
#: one line each; the texts (credentials, note, check) may wrap at spaces.
PREFLIGHT_COLUMNS = (
    Column("model", "model", justify="left", fold=True),
    Column("credentials", "credentials", "key", "left", wrap=True),
    Column("cassette", "cassette", "cass."),
    Column("mode", "mode", justify="left"),
    Column("calls", "planned calls", "calls"),
    Column("cost", "est. cost", "USD"),
    Column("note", "note", justify="left", wrap=True),
    Column("check", "endpoint check", "check", "left", wrap=True),
)
PREFLIGHT_STEPS = (SHORT, COMPACT, "cassette", "note")
#: The dry run's columns after the condition, its mode and the two counts.
ESTIMATE_COLUMNS = (
    Column("cassette", "from cassette", "cass."),
    Column("live", "live calls", "live"),
    Column("prompt", "prompt tok/call", wrap=True),
    Column("completion", "completion tok/call", wrap=True),
    Column("usd", "est. USD", "USD"),
    Column("time", "est. time", "time"),
)
ESTIMATE_STEPS = (SHORT, COMPACT, "cassette")
#: The usage table's columns; at narrow widths the counts that others imply go first
#: (replayed = calls - live).
USAGE_COLUMNS = (
    Column("condition", "condition", justify="left", fold=True),
    Column("calls", "calls"),
    Column("live", "live"),
    Column("replayed", "replayed", "repl."),
    Column("retries", "retries", "retr."),
    Column("violations", "violations", "viol."),
    Column("prompt", "prompt tokens", "tok in"),
    Column("completion", "completion tokens", "tok out"),
    Column("cost", "cost $", "USD"),
)
USAGE_STEPS = (SHORT, "replayed", COMPACT, "retries", "live", "violations")


def progress_info(c: Any, *, budget: float | None = None, room: int | None = None,
                  rate: str = "", spent: float | None = None) -> str:
    """A condition's counters (:class:`~harness.openloop.counters.AgentCounters`) in the
    progress line, most important first: its USD so far (with ``--max-cost``: the run's spend
    of the budget, ``$1.2345 · run $3.20/$5.00``, or only the run's where there is no room),
    calls, failed decisions, retries,
    violations, tokens in and out, failures by kind, the call rate. With ``room`` (the columns
    left on the line) only the items that fit whole are shown, never one cut."""
    usd = "$?" if c.cost_unknown else f"${c.cost_usd:.4f}"
    if budget is not None:
        run = _budget_item(spent if spent is not None else c.cost_usd, budget)
        usd = run if room is not None and len(f"{usd} · {run}") > room else f"{usd} · {run}"
    kinds = ", ".join(f"{k} {n}" for k, n in sorted(c.failures.items()))
    items = [usd, f"calls {c.calls}", f"failed {c.failed}", f"retries {c.retries}",
             f"violations {c.violations}",
             f"tokens {_count(c.prompt_tokens)} in / {_count(c.completion_tokens)} out",
             *((f"(failures: {kinds})",) if kinds else ()), *((rate,) if rate else ())]
    return "  ".join(items) if room is None else _fit_items(items, room)


def _budget_item(spent: float, budget: float) -> str:
    """The run's spend of its ``--max-cost`` budget: ``run $3.20/$5.00``."""
    return f"run ${spent:,.2f}/${budget:,.2f}"


def _fit_items(items: list[str], room: int) -> str:
    """The first item, then each next one while the line stays within ``room`` columns."""
    shown = [items[0]]
    for it in items[1:]:
        if len("  ".join([*shown, it])) > room:
            break
        shown.append(it)
    return "  ".join(shown)


def _count(n: int) -> str:
    """``950``, ``12.3k``, ``4.5M``."""
    if n < 1000:
        return str(n)
    return f"{n / 1000:.1f}k" if n < 1_000_000 else f"{n / 1e6:.1f}M"


def _usd_range(lo: float, hi: float) -> str:
    return f"${lo:,.2f}" if lo == hi else f"${lo:,.2f}-{hi:,.2f}"


def _model_costs(plan: Any) -> dict[str, str]:
    """Per live model, the USD range of its conditions' estimates (``plan.estimate()``: the
    same figures as the dry run's table; ``?`` when a price is unknown)."""
    if not any(r.mode == "live" for r in plan.preflight) or not hasattr(plan, "estimate"):
        return {}
    sums: dict[str, list[float] | None] = {}
    for e in plan.estimate():
        if e.mode != "live":
            continue
        have = sums.setdefault(e.model, [0.0, 0.0])
        if have is None or e.cost_usd is None:
            sums[e.model] = None
        else:
            have[0] += e.cost_usd[0]
            have[1] += e.cost_usd[1]
    return {m: "?" if v is None else _usd_range(*v) for m, v in sums.items()}


def _duration(seconds: float) -> str:
    """``45 s``, ``12 min``, ``3.4 h``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
