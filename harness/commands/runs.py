"""``harness runs list`` / ``harness runs show RUN``: the past runs in the runs directory (or
the directories given), newest first: id, date, data, agents, status, spend, path. Wiring
only: :mod:`harness.report.runs` reads what each run recorded."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from harness.commands.common import did_you_mean, fail

app = typer.Typer(help="Past runs: list them, show one.", no_args_is_help=True)

_DIRS = typer.Argument(None, help="Directories holding runs (default: the runs directory, "
                       "HARNESS_RUNS_DIR), or runs themselves.", show_default=False)


def _roots(dirs: list[Path] | None) -> list[Path]:
    from harness.paths import runs_dir

    roots = list(dirs or [runs_dir()])
    for d in roots:
        if not d.exists():
            fail(f"{d}: no such directory")
    return roots


def _usd(v) -> str:
    return "?" if v is None else f"${v:,.4f}" if v < 1 else f"${v:,.2f}"


@app.command("list")
def list_(dirs: list[Path] | None = _DIRS,
          as_json: bool = typer.Option(False, "--json", help="One JSON object per run.")) -> None:
    """Every run, match, tournament and human-AI evaluation, newest first."""
    from harness.report.runs import list_runs
    from harness.report.terminal import Column, fit_table
    from harness.ui import console

    runs = list_runs(_roots(dirs))
    if as_json:
        typer.echo(json.dumps([r.to_dict() for r in runs], indent=1))
        return
    out = console(stderr=False)
    if not runs:
        out.print(f"no runs in {', '.join(map(str, _roots(dirs)))}", highlight=False)
        return
    from rich.markup import escape

    cols = (Column("id", "id", justify="left", fold=True),
            Column("date", "date", justify="left"), Column("kind", "kind", justify="left"),
            Column("data", "data", justify="left", wrap=True),
            Column("agents", "agents", justify="left", wrap=True),
            Column("status", "status", justify="left", wrap=True),
            Column("spend", "spend", "USD"),
            Column("path", "path", justify="left", fold=True))
    rows = [[escape(r.id), r.date[:16].replace("T", " "), r.kind, escape(r.data),
             escape(r.agents), r.status, "–" if r.kind != "run" else _usd(r.spend),
             escape(str(Path(r.path).parent))] for r in runs]
    fitted = fit_table(cols, rows, out.width, ("short", "compact", "path", "kind", "data"),
                       title=f"{len(runs)} runs, newest first", title_justify="left")
    out.print(fitted.table)
    if "path" in fitted.dropped:
        roots = sorted({str(Path(r.path).parent) for r in runs})
        out.print(f"in {', '.join(roots)} (harness runs show ID for one)", highlight=False,
                  soft_wrap=True)


@app.command("show")
def show(run: str = typer.Argument(..., help="A run's id (or the start of it) or its "
                                   "directory."),
         dirs: list[Path] | None = typer.Option(None, "--in", help="Where to look for the "
                                                "id (default: the runs directory)."),
         as_json: bool = typer.Option(False, "--json", help="The run as JSON.")) -> None:
    """One run: what it played, its status and spend, its commands and reports."""
    from harness.report.runs import entry, list_runs

    p = Path(run).expanduser()
    e = entry(p) if p.is_dir() else None
    if e is None:
        runs = list_runs(_roots(dirs))
        hits = [r for r in runs if r.id == run] or [r for r in runs if r.id.startswith(run)]
        if len(hits) > 1:
            fail(f"{run!r} names {len(hits)} runs ({', '.join(r.id for r in hits[:5])}); give "
                 "more of the id")
        if not hits:
            fail(f"no run {run!r}{did_you_mean(run, [r.id for r in runs])} (harness runs "
                 "list names them)")
        e = hits[0]
    if as_json:
        typer.echo(json.dumps(e.to_dict(), indent=1))
        return
    lines = [f"{e.id}  ({e.kind})", f"  path:    {e.path}", f"  date:    {e.date}",
             f"  data:    {e.data}", f"  agents:  {e.agents}", f"  status:  {e.status}"]
    if e.kind == "run":
        d = e.details
        lines += [f"  spend:   {_usd(e.spend)} ({d.get('calls') or 0:,} calls)",
                  f"  keyframes: {d.get('keyframes')} (data hash {d.get('data_hash')})",
                  f"  models:  {', '.join(d.get('models') or []) or '–'}",
                  f"  strategies: {', '.join(d.get('strategies') or []) or '–'}",
                  f"  references: {', '.join(d.get('references') or []) or '–'}",
                  "  keyframes played: " + ", ".join(f"{a} {n}" for a, n in
                                                     sorted(d["conditions"].items()))]
        lines += [f"  skipped: {m} ({why})" for m, why in d.get("skipped", {}).items()]
        if d.get("budget_stop"):
            lines.append(f"  stopped: {d['budget_stop']}")
        lines += [f"  failed:  {a}: {why}" for a, why in (d.get("failed") or {}).items()]
        lines += [f"  command: {c}" for c in d.get("commands") or []]
        lines.append(f"  reports: {', '.join(d.get('reports') or []) or 'none yet'}; "
                     f"harness leaderboard {e.path}; harness view {e.path}")
    else:
        lines += [f"  {k}: {json.dumps(v)}" for k, v in e.details.items()]
    typer.echo("\n".join(lines))
