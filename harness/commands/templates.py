"""``harness templates``: list, show, render and validate prompt templates (Supp. Note 3).

Templates come from the repo's prompt_templates/ plus ``--templates DIR`` (or $HARNESS_TEMPLATES),
given before or after the sub-command; user files override or extend the repo's. Strategy ids are
case-insensitive. Imports of the prompts stage happen inside commands.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from harness import exitcodes
from harness.commands.common import choice, fail

app = typer.Typer(help="Prompt templates: list, show, render, validate (Supp. Note 3).", no_args_is_help=True)


@app.callback()
def _main(
    ctx: typer.Context,
    templates: Path | None = typer.Option(
        None, "--templates", help="Extra templates directory (overrides/extends the repo's; default $HARNESS_TEMPLATES)."
    ),
) -> None:
    ctx.obj = {"templates": templates}


#: ``--templates`` after the sub-command (``harness templates show hsn --templates DIR``).
_TEMPLATES = typer.Option(None, "--templates", help="Extra templates directory (also accepted "
                          "before the sub-command; default $HARNESS_TEMPLATES).")


def _user_dir(ctx: typer.Context, templates: Path | None) -> Path | None:
    return templates if templates is not None else (ctx.obj or {}).get("templates")


def _registry(ctx: typer.Context, templates: Path | None = None):
    from harness.prompts.registry import load_registry

    try:
        return load_registry(_user_dir(ctx, templates))
    except (FileNotFoundError, NotADirectoryError) as exc:
        _fail(f"--templates: {exc}")


def _canonical(reg, template_id: str) -> str:
    """The template id ``template_id`` names (case-insensitive), else the usage error."""
    from harness.prompts.errors import UnknownTemplateError
    from harness.prompts.selectors import canonical_id

    try:
        return canonical_id(template_id, reg.ids())
    except UnknownTemplateError as exc:
        _fail(str(exc))


def _fail(message: str, code: int = exitcodes.USAGE) -> None:
    fail(message, code)


@app.command("list")
def list_cmd(ctx: typer.Context, as_json: bool = typer.Option(False, "--json", help="Print JSON."),
             templates: Path | None = _TEMPLATES) -> None:
    """List the discovered strategy templates (a broken one is listed with its error)."""
    from harness.prompts.errors import TemplateError

    reg = _registry(ctx, templates)
    rows = []
    for tid in reg.ids():
        try:
            info = reg.info(tid)
            rows.append(
                {
                    "id": info.id,
                    "version": info.version,
                    "snapshot": info.snapshot,
                    "augmented_fields": sorted(info.snapshot_fields),
                    "hash": reg.template_hash(tid)[:12],
                    "path": str(info.path),
                    "description": info.description,
                }
            )
        except TemplateError as exc:
            rows.append({"id": tid, "error": str(exc)})
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table("id", "version", "snapshot", "hash", "description")
    for r in rows:
        if "error" in r:
            table.add_row(r["id"], "-", "-", "-", f"[red]{r['error']}[/red]")
        else:
            snap = r["snapshot"] if r["snapshot"] != "partial" else ",".join(r["augmented_fields"])
            table.add_row(r["id"], r["version"], snap, r["hash"], r["description"])
    Console().print(table)


def _print_prompt(prompt, as_json: bool) -> None:
    if as_json:
        typer.echo(
            json.dumps(
                {
                    "template_id": prompt.template_id,
                    "template_version": prompt.template_version,
                    "template_hash": prompt.template_hash,
                    "messages": list(prompt.messages),
                },
                indent=2,
                ensure_ascii=False,
            )
        )
        return
    typer.echo(f"# template {prompt.template_id} v{prompt.template_version} sha256:{prompt.template_hash}")
    for m in prompt.messages:
        typer.echo(f"\n----- {m['role']} -----\n{m['content']}")


@app.command("show")
def show_cmd(
    ctx: typer.Context,
    template_id: str = typer.Argument(..., help="Strategy id."),
    rendered: bool = typer.Option(False, "--rendered", help="Render against the built-in sample context."),
    role: str = typer.Option("ped", "--role", help="Role for --rendered: ped or veh."),
    templates: Path | None = _TEMPLATES,
) -> None:
    """Show a template's header, files (template + partials) and source; --rendered renders a sample."""
    from harness.prompts.context import sample_context
    from harness.prompts.errors import TemplateError

    role = choice("--role", role, ("ped", "veh"))
    reg = _registry(ctx, templates)
    template_id = _canonical(reg, template_id)
    try:
        info = reg.info(template_id)
        deps = reg.dependencies(template_id)
        digest = reg.template_hash(template_id)
    except TemplateError as exc:
        _fail(str(exc))
    typer.echo(f"id:          {info.id}\nversion:     {info.version}\ndescription: {info.description}")
    typer.echo(f"snapshot:    {info.snapshot} {sorted(info.snapshot_fields) if info.snapshot_fields else ''}".rstrip())
    typer.echo(f"sha256:      {digest}\nfile:        {info.path}\nincludes:")
    for name, path in deps:
        if path != info.path:
            typer.echo(f"  {name}  ({path})")
    if rendered:
        try:
            _print_prompt(reg.render(template_id, sample_context(role)), False)
        except (TemplateError, ValueError) as exc:
            _fail(str(exc))
    else:
        typer.echo("\n" + info.path.read_text(encoding="utf-8"))


@app.command("render")
def render_cmd(
    ctx: typer.Context,
    template_id: str = typer.Argument(..., help="Strategy id."),
    context: Path | None = typer.Option(
        None, "--context", help="PromptContext as JSON (see docs/prompts.md); default: the built-in sample."
    ),
    role: str | None = typer.Option(None, "--role", help="ped or veh (overrides the file's role)."),
    data: Path | None = typer.Option(None, "--data", help="Data set directory: render the "
                                     "snapshot of a recorded game (with --game, --frame, --role)."),
    game: str | None = typer.Option(None, "--game", help="game_id (with --data)."),
    frame: int | None = typer.Option(None, "--frame", help="Frame index (with --data)."),
    outcome_model: Path | None = typer.Option(None, "--outcome-model", help="Outcome model "
                                              "directory for the augmented fields (default: shipped)."),
    as_json: bool = typer.Option(False, "--json", help="Print the RenderedPrompt as JSON."),
    templates: Path | None = _TEMPLATES,
) -> None:
    """Render a template for one decision context (a JSON file, a recorded game, or a sample)."""
    from harness.prompts.context import load_context, sample_context
    from harness.prompts.errors import TemplateError

    if role is not None:
        role = choice("--role", role, ("ped", "veh"))
    if data is not None and (game is None or frame is None or role is None):
        _fail("--data needs --game, --frame and --role")
    reg = _registry(ctx, templates)
    template_id = _canonical(reg, template_id)
    try:
        if data is not None:
            import numpy as np

            from harness.commands.common import outcome_progress
            from harness.data.io import load_dataset
            from harness.norms.metrics import RecordedOutcomes
            from harness.norms.outcome_model import load_outcome_model
            from harness.openloop.session import context_at, prepare_data
            from harness.paths import cache_dir

            full = load_dataset(data)
            om = load_outcome_model(outcome_model)
            ocache = cache_dir() / "outcomes"
            if RecordedOutcomes.cached(full, om, ocache):  # the whole set's, computed once
                with outcome_progress(full, om, ocache) as update:
                    open_loop_data = prepare_data(full, om, cache=ocache, progress=update)
            else:  # only its game (a few hundred windows): its outputs depend on it alone
                one = full.subset(np.array([full.index_of(game)], np.int64))
                open_loop_data = prepare_data(one, om, cache=None)
            ctx_obj = context_at(open_loop_data, game, frame, role)
        elif context is not None:
            ctx_obj = load_context(context, role=role)
        else:
            ctx_obj = sample_context(role or "ped")
        prompt = reg.render(template_id, ctx_obj)
    except (TemplateError, KeyError, ValueError, OSError) as exc:
        _fail(str(exc.args[0]) if type(exc) is KeyError and exc.args else str(exc))
    _print_prompt(prompt, as_json)


@app.command("sample-context")
def sample_context_cmd(
    role: str = typer.Option("ped", "--role", help="ped or veh."),
    frames: int = typer.Option(20, "--frames", min=1, help="Number of snapshot frames."),
) -> None:
    """Print the built-in sample PromptContext as JSON (a starting point for --context)."""
    from harness.prompts.context import context_to_dict, sample_context

    role = choice("--role", role, ("ped", "veh"))
    typer.echo(json.dumps(context_to_dict(sample_context(role, n_frames=frames)), indent=2))


@app.command("validate")
def validate_cmd(
    ctx: typer.Context,
    path: Path | None = typer.Argument(
        None, help="Template file or directory; default: every discovered template directory."
    ),
    templates: Path | None = _TEMPLATES,
) -> None:
    """Validate templates: header, Jinja syntax, partials, undefined variables, render limits
    (file:line). Every file is checked; exit code 1 if any has a problem."""
    from harness.prompts.registry import template_dirs
    from harness.prompts.validate import validate

    try:
        dirs = template_dirs(_user_dir(ctx, templates))
    except (FileNotFoundError, NotADirectoryError) as exc:
        _fail(f"--templates: {exc}")
    if path is not None and not path.exists():
        _fail(f"{path}: no such file or directory")
    targets = [path] if path is not None else dirs
    issues = []
    for t in targets:
        issues.extend(validate(t, search_dirs=dirs))
    for issue in issues:
        typer.echo(str(issue), err=True)
    if issues:
        raise typer.Exit(exitcodes.FAILED)
    typer.echo(f"ok: {', '.join(str(t) for t in targets)}")
