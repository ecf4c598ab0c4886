"""The package's shape (docs/decisions.md, "Layout"): no import circle inside harness/, no
module over 500 lines, no function over 80 lines outside the typer declarations.

Every import counts, wherever it stands (module level, inside a function, under
``TYPE_CHECKING``): a lazy import is still a dependency. ``from harness.x import y`` depends on
the module ``harness.x.y`` when there is one, else on ``harness.x``.

The allow-lists below name the known exceptions in the parts being redesigned now (issue 22:
the open loop's orchestration in harness/api.py and harness/openloop/, the provider layer in
harness/providers/); they are to be emptied, and an entry that is no longer needed fails the
test, so the lists only shrink.
"""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "harness"
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80

#: Modules that may sit on an import circle (issue 22: ``openloop/runner <-> session <->
#: workers``, and the facade ``harness`` reached from ``session``/``raybackend``/``api``).
ALLOWED_IN_CIRCLES: set[str] = set()
#: Modules that may be over 500 lines (path relative to harness/).
ALLOWED_LONG_MODULES: set[str] = set()
#: Functions that may be over 80 lines: (path relative to harness/, qualified name).
ALLOWED_LONG_FUNCTIONS: set[tuple[str, str]] = set()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _imported(node: ast.AST, here: str, is_package: bool, modules: set[str]) -> set[str]:
    out: set[str] = set()
    if isinstance(node, ast.Import):
        out |= {a.name for a in node.names if a.name in modules}
    elif isinstance(node, ast.ImportFrom):
        if node.level:  # relative: from the package of this module
            base = (here if is_package else here.rpartition(".")[0]).split(".")
            base = base[:len(base) - node.level + 1]
            mod = ".".join(base + ([node.module] if node.module else []))
        else:
            mod = node.module or ""
        for a in node.names:
            sub = f"{mod}.{a.name}"
            if sub in modules:
                out.add(sub)
            elif mod in modules:
                out.add(mod)
    return out


def import_graph() -> dict[str, set[str]]:
    """``module -> modules of harness it imports`` (every import statement)."""
    mods = _modules()
    names = set(mods)
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        deps: set[str] = set()
        for node in ast.walk(tree):
            deps |= _imported(node, name, path.name == "__init__.py", names)
        graph[name] = deps - {name}
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def _typer_option(node: ast.AST | None) -> bool:
    f = node.func if isinstance(node, ast.Call) else None
    return (isinstance(f, ast.Attribute) and f.attr in ("Option", "Argument")
            and isinstance(f.value, ast.Name) and f.value.id == "typer")


def function_lines(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """A function's lines; of a typer command (``typer.Option`` / ``typer.Argument``
    defaults, or ``@app.command``), the body's only: the declaration of its options is not
    logic."""
    decorated = any(isinstance(d, ast.Call) and isinstance(d.func, ast.Attribute)
                    and d.func.attr in ("command", "callback") for d in fn.decorator_list)
    args = fn.args
    if decorated or any(_typer_option(d) for d in [*args.defaults, *args.kw_defaults]):
        body = fn.body
        if (len(body) > 1 and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)):
            body = body[1:]  # the docstring
        return fn.end_lineno - body[0].lineno + 1
    return fn.end_lineno - fn.lineno + 1


def long_functions() -> dict[tuple[str, str], int]:
    """``(path, qualified name) -> lines`` of every function over the limit (nested ones
    included; of typer commands the body only)."""
    out: dict[tuple[str, str], int] = {}

    def visit(node: ast.AST, rel: str, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f"{prefix}{child.name}"
                if (n := function_lines(child)) > MAX_FUNCTION_LINES:
                    out[(rel, name)] = n
                visit(child, rel, f"{name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, rel, f"{prefix}{child.name}.")
            else:
                visit(child, rel, prefix)

    for path in sorted(PKG.rglob("*.py")):
        visit(ast.parse(path.read_text(encoding="utf-8")), str(path.relative_to(PKG)), "")
    return out


def test_the_circle_finder_finds_a_circle():
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": set()}
    assert circles(g) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle_inside_harness():
    graph = import_graph()
    assert graph["harness.prompts.registry"] and graph["harness.norms.outcome_net"]  # parsed
    rest = {m: deps - ALLOWED_IN_CIRCLES for m, deps in graph.items()
            if m not in ALLOWED_IN_CIRCLES}
    found = circles(rest)
    assert not found, f"import circles: {found}"
    on_circles = {m for c in circles(graph) for m in c}
    stale = sorted(ALLOWED_IN_CIRCLES - on_circles)
    assert not stale, f"no longer on an import circle, remove from ALLOWED_IN_CIRCLES: {stale}"


def test_no_module_over_500_lines():
    long = {str(p.relative_to(PKG)): n for p in sorted(PKG.rglob("*.py"))
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES}
    bad = {k: v for k, v in long.items() if k not in ALLOWED_LONG_MODULES}
    assert not bad, f"modules over {MAX_MODULE_LINES} lines: {bad}"
    stale = sorted(ALLOWED_LONG_MODULES - set(long))
    assert not stale, f"no longer over the limit, remove from ALLOWED_LONG_MODULES: {stale}"


def test_no_function_over_80_lines_outside_typer_declarations():
    long = long_functions()
    bad = {f"{p}:{f}": n for (p, f), n in long.items() if (p, f) not in ALLOWED_LONG_FUNCTIONS}
    assert not bad, f"functions over {MAX_FUNCTION_LINES} lines: {bad}"
    stale = sorted(ALLOWED_LONG_FUNCTIONS - set(long))
    assert not stale, f"no longer over the limit, remove from ALLOWED_LONG_FUNCTIONS: {stale}"
