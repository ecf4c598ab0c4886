"""Data flows one way: a lower stage never imports a higher one (docs/decisions.md "Layout")."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "harness"
#: Stages in order; a module may import its own stage and those before it.
ORDER = ["game", "data", "norms", "population", "prompts", "providers", "policies", "runs",
         "openloop", "closedloop", "distill", "rl", "stats", "report", "web", "testing",
         "api_closedloop", "api", "ui", "commands", "cli"]
SHARED = {"types", "paths", "exitcodes", "locks", "version", "__init__"}  # importable by every stage, import no stage


def _files(stage: str) -> list[Path]:
    """The modules of a stage: a subpackage's files, or one module (``api``, ``cli``)."""
    if (PKG / stage).is_dir():
        return sorted((PKG / stage).rglob("*.py"))
    return [PKG / f"{stage}.py"] if (PKG / f"{stage}.py").is_file() else []


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("harness."):
            out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("harness."):
                    out.add(a.name.split(".")[1])
    return out


@pytest.mark.parametrize("stage", ORDER)
def test_stage_imports_only_lower_stages(stage):
    allowed = set(ORDER[: ORDER.index(stage) + 1]) | SHARED
    bad = {}
    if not _files(stage):
        pytest.skip(f"no stage {stage} yet")
    for path in _files(stage):
        wrong = _imports(path) - allowed
        if wrong:
            bad[str(path.relative_to(PKG))] = sorted(wrong)
    assert not bad, f"imports of higher stages: {bad}"


def test_shared_modules_import_no_stage():
    for name in ("types", "paths", "exitcodes", "locks", "version"):
        assert not (_imports(PKG / f"{name}.py") & set(ORDER)), name


def test_nothing_in_the_product_imports_the_test_instruments():
    """``harness.testing`` (the fake server and its policies) is for tests and benchmarks only:
    no stage, shared module, ``cli.py`` or command imports it."""
    bad = sorted(str(p.relative_to(PKG)) for p in PKG.rglob("*.py")
                 if p.relative_to(PKG).parts[0] != "testing" and "testing" in _imports(p))
    assert not bad, f"product modules importing harness.testing: {bad}"


def test_every_module_belongs_to_a_stage():
    """No module escapes the order (a new top-level module or subpackage is placed in it)."""
    known = set(ORDER) | SHARED
    loose = sorted(p.name for p in PKG.iterdir()
                   if (p.is_dir() and (p / "__init__.py").exists() and p.name not in known)
                   or (p.suffix == ".py" and p.stem not in known))
    assert not loose, f"modules outside ORDER and SHARED: {loose}"


def test_the_library_never_imports_the_commands():
    """``harness.api`` (the library's orchestrators) takes a display; the rich one lives in
    ``harness.commands`` and is handed in, never imported (DESIGN "One kernel")."""
    for name in ("api.py", "api_closedloop.py"):
        assert not (_imports(PKG / name) & {"commands", "cli", "ui"}), name
