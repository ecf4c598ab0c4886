"""Checking template files by rendering them against sample contexts (docs/prompts.md "Validation")."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from harness.prompts.context import sample_context
from harness.prompts.environment import RenderLimits
from harness.prompts.errors import TemplateError, TemplateIssue
from harness.prompts.header import TEMPLATE_SUFFIX
from harness.prompts.loader import read_source
from harness.prompts.registry import TemplateRegistry, template_dirs
from harness.types import PromptContext

#: Sub-directory of a templates directory that holds partials (never strategies).
PARTIALS_DIR = "partials"


def validation_contexts() -> list[PromptContext]:
    """Both roles x both opening-advantage branches (20 frames), and a 1-frame snapshot."""
    out = [sample_context(role, opening_advantage=adv) for role in ("ped", "veh") for adv in (True, False)]
    out.append(sample_context("ped", n_frames=1, opening_advantage=False, entropy_threshold=4.0))
    return out


def _issue(file: Path, exc: Exception) -> TemplateIssue:
    if isinstance(exc, TemplateError):
        return TemplateIssue.of(exc)
    return TemplateIssue(str(file), 0, " ".join(str(exc).split()))


def validate(
    path: str | Path, *, search_dirs: Sequence[str | Path] | None = None, limits: RenderLimits | None = None
) -> list[TemplateIssue]:
    """Check a template file, or every template of a directory, by rendering sample contexts.

    Reports (file, line) for: unreadable or unsafe files, header problems, Jinja syntax errors,
    missing, unsafe or cyclic partials, undefined variables, exceeded render limits and other
    render errors, for both roles and both opening-advantage branches. Every file is checked,
    whatever the others do. A partial resolves from the file's own templates directory first,
    then ``search_dirs`` (default: $HARNESS_TEMPLATES and the repo's templates).

    Returns:
        The issues found; empty when the template(s) are valid.
    """
    path = Path(path).absolute()
    if path.is_dir():
        root = path.parent if path.name == PARTIALS_DIR else path
        files = sorted(root.glob("*" + TEMPLATE_SUFFIX))
        partials = sorted((root / PARTIALS_DIR).glob("**/*" + TEMPLATE_SUFFIX))
    elif path.is_file() or path.is_symlink():
        in_partials = path.parent.name == PARTIALS_DIR
        root = path.parent.parent if in_partials else path.parent
        files, partials = ([], [path]) if in_partials else ([path], [])
    else:
        return [TemplateIssue(str(path), 0, "no such file or directory")]
    extra = [Path(p) for p in search_dirs] if search_dirs is not None else template_dirs()
    real_root = root.resolve()
    registry = TemplateRegistry([real_root] + [d for d in extra if d.resolve() != real_root], limits)
    issues: list[TemplateIssue] = []
    for p in partials:  # syntax and includes of partials, even unused ones
        try:
            name = p.relative_to(root).as_posix()
            registry.partial_dependencies(name, p, read_source(p, real_root))
        except Exception as exc:  # one bad file never stops the others
            issues.append(_issue(p, exc))
    for f in files:
        try:
            tid = f.name[: -len(TEMPLATE_SUFFIX)]
            registry.info(tid)
            registry.template_hash(tid)
            for ctx in validation_contexts():
                registry.render(tid, ctx)
        except Exception as exc:  # one bad file never stops the others
            issues.append(_issue(f, exc))
    # de-duplicate (a broken partial shows up once per template using it)
    return list(dict.fromkeys(issues))
