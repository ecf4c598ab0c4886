"""`harness models`: list the model registry and check credentials / endpoints."""

from __future__ import annotations

import os
from pathlib import Path

import typer

app = typer.Typer(help="Model registry: list models, check credentials and endpoints.",
                  no_args_is_help=True)

_REGISTRY_OPT = typer.Option(None, "--registry", "-r", help="models.yaml (default $HARNESS_MODELS "
                             "or scenarios/models.yaml)")


def _load(registry: Path | None):
    from harness.providers.errors import RegistryError
    from harness.providers.registry import load_registry

    try:
        return load_registry(registry)
    except RegistryError as exc:
        typer.echo(str(exc), err=True)
        raise typer.Exit(2) from None


@app.command("list")
def list_models(
    registry: Path | None = _REGISTRY_OPT,
    select: str = typer.Option("*", "--models", "-m", help="selector: all, names, globs"),
) -> None:
    """List the registry's models (never prints keys, only whether their variable is set)."""
    from rich.console import Console
    from rich.table import Table

    from harness.providers.errors import RegistryError
    from harness.providers.registry import select_models

    reg = _load(registry)
    try:
        models = select_models(reg, select)
    except RegistryError as exc:
        typer.echo(str(exc), err=True)
        raise typer.Exit(2) from None
    t = Table(title=f"models ({reg.source})")
    for col in ("name", "litellm model", "api_base", "key variable", "key", "concurrency",
                "params", "mock"):
        t.add_column(col)
    for m in models:
        key = "-" if m.api_key_env is None else ("set" if os.environ.get(m.api_key_env) else "MISSING")
        params = ", ".join(f"{k}={v}" for k, v in m.params.items())
        t.add_row(m.name, m.litellm_model, m.api_base or "(default)", m.api_key_env or "-", key,
                  str(m.concurrency), params, "yes" if m.mock else "")
    Console(width=200).print(t)


@app.command("check")
def check(
    select: str = typer.Argument("all", help="selector: all (non-mock), names, globs"),
    registry: Path | None = _REGISTRY_OPT,
    probe: bool = typer.Option(True, "--probe/--no-probe", help="HTTP-probe each endpoint"),
    timeout: float = typer.Option(3.0, help="probe timeout (s)"),
) -> None:
    """Check that each model's key variable is set and its endpoint answers. Exit 1 on failure."""
    from rich.console import Console
    from rich.table import Table

    from harness.providers.check import check_model
    from harness.providers.errors import RegistryError
    from harness.providers.registry import select_models

    reg = _load(registry)
    try:
        models = select_models(reg, select)
    except RegistryError as exc:
        typer.echo(str(exc), err=True)
        raise typer.Exit(2) from None
    t = Table(title="model check")
    for col in ("name", "credentials", "endpoint", "reachable", "detail"):
        t.add_column(col)
    bad = 0
    for m in models:
        r = check_model(m, probe=probe, timeout_s=timeout)
        cred = {"ok": f"ok ({r.key_env})", "missing": f"MISSING: set {r.key_env}",
                "not needed": "not needed"}[r.key_status]
        reach = {True: "yes", False: "NO", None: "-"}[r.reachable]
        t.add_row(r.name, cred, r.endpoint or "-", reach, r.detail)
        bad += not r.ok
    Console(width=200).print(t)
    if bad:
        typer.echo(f"{bad} model(s) not ready", err=True)
        raise typer.Exit(1)
