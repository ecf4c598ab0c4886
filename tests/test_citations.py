"""Code and docs cite the paper and docs/ (docs/decisions.md), never a file outside the
repository (issue 14: "Code and docs cite DESIGN.md, which is not in the repository")."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Outside-the-repository references: the design notes and the shared directory.
PATTERN = re.compile(r"DESIGN\.md|\.\./shared|/work/shared")
#: Files allowed to hold such a reference for now (none: the test covers every file); each
#: must still hold the reference, so that this list cannot go stale.
PENDING: set[str] = set()


def _files():
    for top in ("harness", "docs", "tests", "benchmarks", "scenarios", "prompt_templates"):
        for p in sorted((ROOT / top).rglob("*")):
            if p.is_file() and p.suffix in (".py", ".md", ".yaml", ".yml", ".j2", ".txt"):
                yield p
    yield ROOT / "README.md"


def test_no_reference_outside_the_repository():
    hits = {}
    for p in _files():
        rel = p.relative_to(ROOT).as_posix()
        if rel == "tests/test_citations.py":
            continue
        text = p.read_text(encoding="utf-8", errors="replace")
        lines = [i for i, ln in enumerate(text.splitlines(), 1) if PATTERN.search(ln)]
        if lines:
            hits[rel] = lines
    assert set(hits) - PENDING == set(), {k: v for k, v in hits.items() if k not in PENDING}
    assert PENDING <= set(hits), f"fixed: remove {sorted(PENDING - set(hits))} from PENDING"
