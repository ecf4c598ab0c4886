"""``harness policies``: every name the policy registry resolves (docs/policies.md)."""

from __future__ import annotations

import json

import typer

app = typer.Typer(help="The policy registry: every agent name the commands take.",
                  no_args_is_help=True)


@app.command("list")
def list_policies(as_json: bool = typer.Option(False, "--json", help="JSON lines instead of "
                                               "a table.")) -> None:
    """Every registered name and prefix kind, with the module that registered it and the
    names it lists (``student:hum``, ``rl:hsn``, ...)."""
    from harness.policies import PolicyContext, entries
    from harness.policies.registry import _KINDS

    rows = []
    for e in entries():
        examples = [e.name] if e.kind == "name" else _KINDS[e.name][1](PolicyContext())
        rows.append({"name": e.name if e.kind == "name" else f"{e.name}:<...>",
                     "kind": e.kind, "source": e.source, "description": e.description,
                     "names": examples})
    if as_json:
        for r in rows:
            typer.echo(json.dumps(r, sort_keys=True))
        return
    from rich.table import Table

    from harness.ui import console

    table = Table(title="policies (harness/policies/registry.py)", title_justify="left")
    for col in ("name", "kind", "names", "description", "source"):
        table.add_column(col)
    from rich.markup import escape

    for r in rows:  # names and descriptions as written (student:<dir>, [..] never markup)
        table.add_row(*(escape(x) for x in (r["name"], r["kind"], ", ".join(r["names"]),
                                            r["description"], r["source"])))
    console(stderr=False).print(table)
