"""Combining run directories: the shards of one run (``harness run --shard K/N``), or runs of
other conditions on the same data and keyframes, into one run directory (``harness merge``,
``harness leaderboard DIR...``)."""

from __future__ import annotations

from pathlib import Path

from harness.openloop.manifest import RESUME_KEYS, Condition, RunManifest
from harness.openloop.rundir import RunDir, RunDirError, RunRecords, read_run, row
from harness.types import DecisionRecord, KeyframeResult


def shard_problems(runs: list[RunRecords]) -> list[str]:
    """What is wrong with the shard set among ``runs``: shards of different splits (1/2 with
    2/3), a shard given twice, shards missing (one line each; none: complete or unsharded)."""
    shards = [(r.path, r.manifest.shard) for r in runs if r.manifest.shard]
    if not shards:
        return []
    out: list[str] = []
    totals = sorted({int(s.split("/")[1]) for _, s in shards})
    if len(totals) > 1:
        out.append("the shards come from different splits ("
                   + ", ".join(f"{p}: {s}" for p, s in shards)
                   + "): they do not partition one run")
        return out
    total = totals[0]
    seen: dict[int, Path] = {}
    for path, s in shards:
        k = int(s.split("/")[0])
        if k in seen:
            out.append(f"shard {k}/{total} given twice ({seen[k]} and {path})")
        seen[k] = path
    missing = sorted(set(range(1, total + 1)) - set(seen))
    if missing:
        out.append(f"shards {', '.join(f'{k}/{total}' for k in missing)} missing: their "
                   "keyframes would not be in the merged run")
    return out


def merge_run_dirs(dirs: list[str | Path], out: str | Path, *, command: str | None = None,
                   allow_incomplete: bool = False) -> tuple[Path, list[str]]:
    """Combine run directories into a new run directory ``out``: the committed results and
    decisions of all, one manifest. Returns ``(out, notes)``.

    Args:
        allow_incomplete: merge a shard set with missing shards anyway (the notes name them).

    Raises:
        RunDirError: ``out`` is not empty; the runs differ in what the manifest's
            ``RESUME_KEYS`` guard (other data, outcome model, keyframes, parser, game,
            cadence); a condition appears with two identities; the shards are of different
            splits or given twice, or (without ``allow_incomplete``) some are missing.
        FileNotFoundError, ValueError: a directory is not a readable run directory.
    """
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise RunDirError(f"{out}: not empty; --out must name a new directory")
    runs = [read_run(d) for d in dirs]
    if not runs:
        raise RunDirError("no run directory given")
    conditions = _conditions(runs)
    problems = shard_problems(runs)
    fatal = [p for p in problems if "missing" not in p]
    if fatal or (problems and not allow_incomplete):
        hint = "" if fatal else " (--allow-incomplete merges them anyway)"
        raise RunDirError("cannot merge: " + "; ".join(problems) + hint)
    results: dict[tuple[str, str], KeyframeResult] = {}
    decisions: dict[tuple[str, str, int], DecisionRecord] = {}
    for r in runs:
        for x in r.results:
            results.setdefault((x.agent, x.keyframe_id), x)
        for d in r.decisions:
            decisions.setdefault((d.agent, d.keyframe_id, d.decision_index), d)
    first = runs[0].manifest
    manifest = first.model_copy(update={
        "shard": None, "invocations": [], "conditions": conditions,
        "skipped": {k: v for r in runs for k, v in r.manifest.skipped.items()
                    if k not in conditions},
        "merged_from": [{"path": str(r.path), "shard": r.manifest.shard} for r in runs],
        "command": command or "merge_run_dirs(" + ", ".join(map(str, dirs)) + ")"})
    rd = RunDir(out, manifest)
    try:
        rs = sorted(results.values(), key=lambda x: (x.agent, x.keyframe_id))
        ds = sorted(decisions.values(), key=lambda d: (d.agent, d.keyframe_id, d.decision_index))
        rd.append_rows([row(d) for d in ds], [row(x) for x in rs])  # their chunk ids are kept
        for r in runs:
            rd.append_events([{**e, "from": str(r.path)} for e in r.events])
    finally:
        rd.close()
    return out, problems


def _conditions(runs: list[RunRecords]) -> dict[str, Condition]:
    """The runs' conditions, checked to be of one run configuration."""
    first: RunManifest = runs[0].manifest
    conditions: dict[str, Condition] = {}
    for r in runs:
        for key in RESUME_KEYS:
            if key != "shard" and getattr(r.manifest, key) != getattr(first, key):
                raise RunDirError(f"{r.path}: {key} differs from {runs[0].path} "
                                  f"({getattr(r.manifest, key)!r} vs {getattr(first, key)!r}); "
                                  "only runs of the same data and keyframes combine")
        for agent, cond in r.manifest.conditions.items():
            prev = conditions.setdefault(agent, cond)
            if prev.identity != cond.identity:
                raise RunDirError(f"{r.path}: condition {agent!r} has another identity than in "
                                  "an earlier directory (another configuration)")
    return conditions
