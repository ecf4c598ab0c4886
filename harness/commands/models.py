"""`harness models`: list the model registry, check credentials / endpoints, compress cassettes."""

from __future__ import annotations

import json
import os
from pathlib import Path

import typer

from harness import exitcodes
from harness.commands.common import fail

app = typer.Typer(help="Model registry: list models, check credentials and endpoints.",
                  no_args_is_help=True)
cassettes_app = typer.Typer(help="Cassettes: recorded exchanges with the models.",
                            no_args_is_help=True)
app.add_typer(cassettes_app, name="cassettes")

_REGISTRY_OPT = typer.Option(None, "--registry", "-r", help="models.yaml (default $HARNESS_MODELS "
                             "or scenarios/models.yaml)")


def _select(registry: Path | None, select: str):
    """The registry's models matching ``select``; a bad registry or selector exits 2 (one line)."""
    from harness.providers.errors import RegistryError
    from harness.providers.registry import load_registry, select_models

    try:
        reg = load_registry(registry)
        return reg, select_models(reg, select)
    except RegistryError as exc:
        fail(exc)


def _key_state(m) -> str:
    names = m.env_names()
    if not names:
        return "-"
    missing = [n for n in names if not os.environ.get(n)]
    return "MISSING " + ",".join(missing) if missing else "set"


def _prices(m) -> tuple[str, str]:
    """USD per 1M input and output tokens: the registry's ``prices``, else litellm's price
    map (:func:`harness.providers.pricemap.map_prices`), else ``?`` (unknown, never 0)."""
    from harness.providers.pricemap import map_prices

    p = (m.prices.input, m.prices.output) if m.prices is not None else \
        map_prices(m.litellm_model)
    return ("?", "?") if p is None else (f"{p[0]:,.4g}", f"{p[1]:,.4g}")


@app.command("list")
def list_models(
    registry: Path | None = _REGISTRY_OPT,
    select: str = typer.Option("*", "--models", "-m", help="selector: all, names, globs"),
    as_json: bool = typer.Option(False, "--json", help="print ModelSpec.describe() as JSON"),
) -> None:
    """List the registry's models (never prints keys or header values, only variable names)."""
    reg, models = _select(registry, select)
    if as_json:
        typer.echo(json.dumps([m.describe() for m in models], indent=2))
        return
    from rich.markup import escape

    from harness.report.terminal import Column, fit_table
    from harness.ui import console

    cols = (Column("name", "name", justify="left", fold=True),
            Column("litellm", "litellm model", justify="left", fold=True),
            Column("api_base", "api_base", justify="left", fold=True),
            Column("key_var", "key variable", "key var.", "left", fold=True),
            Column("key", "key", justify="left", wrap=True),
            Column("headers", "headers", justify="left", wrap=True),
            Column("concurrency", "concurrency", "conc."),
            Column("params", "params", justify="left", wrap=True),
            Column("in", "USD / 1M in", "$/1M in", wrap=True),
            Column("out", "USD / 1M out", "$/1M out", wrap=True),
            Column("mock", "mock", justify="left"))
    rows = []
    for m in models:
        d = m.describe()
        headers = ", ".join(f"{k}={v if isinstance(v, str) else '$' + v['env']}"
                            for k, v in d["headers"].items())
        params = ", ".join(f"{k}={v}" for k, v in d["params"].items())
        rows.append([escape(x) for x in (
            d["name"], d["litellm_model"], d["api_base"] or "(default)", d["api_key_env"] or "-",
            _key_state(m), headers or "-", str(d["concurrency"]), params, *_prices(m),
            "yes" if d["mock"] else "")])
    out = console(stderr=False)
    out.print(fit_table(cols, rows, out.width, ("short", "compact", "headers", "mock",
                                                "concurrency", "api_base"),
                        title=f"models ({reg.source})").table)


@app.command("check")
def check(
    select: str = typer.Argument("all", help="selector: all (non-mock), names, globs"),
    registry: Path | None = _REGISTRY_OPT,
    probe: bool = typer.Option(True, "--probe/--no-probe", help="HTTP-probe each endpoint"),
    timeout: float = typer.Option(3.0, min=0.01, max=60, help="probe timeout (s)"),
    key: bool = typer.Option(True, "--key/--no-key", help="with a key set, check it as "
                             "harness run's preflight does: GET /models with the key, or one "
                             "1-token call where the provider lists no models"),
) -> None:
    """Check that each model's key variable is set, its endpoint answers and (with a key set)
    the key is accepted. Exit 1 on failure."""
    from rich.console import Console
    from rich.table import Table

    from harness.providers.check import check_model
    from harness.providers.live_check import check_models

    _, models = _select(registry, select)
    t = Table(title="model check")
    for col in ("name", "credentials", "endpoint", "reachable", "detail",
                *(("key check",) if key and probe else ())):
        t.add_column(col)
    results = [check_model(m, probe=probe, timeout_s=timeout) for m in models]
    live = ({} if not (key and probe) else check_models(
        [m for m, r in zip(models, results, strict=True) if r.ok]))
    bad = 0
    for r in results:
        cred = {"ok": f"ok ({r.key_env})", "missing": f"MISSING: set {r.key_env}",
                "not needed": "not needed"}[r.key_status]
        reach = {True: "yes", False: "NO", None: "-"}[r.reachable]
        checks = live.get(r.name, [])
        refused = [c for c in checks if c.refused]
        verdict = ("; ".join(c.reason() for c in refused) if refused else
                   "; ".join(c.summary() for c in checks) or "-")
        t.add_row(r.name, cred, r.endpoint or "-", reach, r.detail,
                  *((verdict,) if key and probe else ()))
        bad += (not r.ok) or bool(refused)
    Console(width=200).print(t)
    if bad:
        typer.echo(f"{bad} model(s) not ready", err=True)
        raise typer.Exit(exitcodes.FAILED)


@cassettes_app.command("compress")
def compress(
    directory: Path | None = typer.Argument(None, help="cassette directory (default "
                                            "$HARNESS_CASSETTE_DIR or the user's cassettes)"),
) -> None:
    """Fold plain *.jsonl cassettes into compressed *.jsonl.gz ones (same records, in order)."""
    from harness.providers.cassette import compress_cassettes, default_cassette_dir

    d = directory or default_cassette_dir()
    if not d.is_dir():
        fail(f"{d}: not a directory")
    done = compress_cassettes(d)
    for name, before, after in done:
        typer.echo(f"{name}: {before:,} -> {after:,} bytes ({before / max(after, 1):.1f}x)")
    if not done:
        typer.echo(f"{d}: no plain .jsonl cassette to compress")
