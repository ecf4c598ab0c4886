"""Open-loop runs as the reports see them: results, decisions and run info, merged across
directories (shards of one run, or several runs). The format itself is owned by
:mod:`harness.openloop.rundir`."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

from harness.openloop.rundir import RunRecords, read_run
from harness.report.leaderboard import RunInfo
from harness.types import DecisionRecord, KeyframeResult


def load_run(run_dir: str | Path) -> tuple[list[KeyframeResult], list[DecisionRecord], RunInfo]:
    """Read one run directory (:func:`harness.openloop.rundir.read_run`, which owns the format).

    Returns:
        ``(results, decisions, run_info)``: the committed records, in a canonical order (by
        agent and keyframe id: every statistic then comes out the same whatever order the
        chunks were committed in, by workers or shards); the run info names the data set, the
        planned keyframes and the models that were skipped (with their reasons).

    Raises:
        FileNotFoundError: missing manifest or results.
        ValueError: a malformed line (file and line named).
    """
    return from_records(read_run(run_dir))


def from_records(rec: RunRecords
                 ) -> tuple[list[KeyframeResult], list[DecisionRecord], RunInfo]:
    """:func:`load_run` of a run directory already read (or held in memory by the run that
    wrote it: :meth:`harness.openloop.rundir.RunDir.records`)."""
    m = rec.manifest
    planned = m.keyframes.get("count")
    info: RunInfo = {
        "data_name": str(m.data.name),
        "synthetic": m.synthetic,
        "data_hash": str(m.data.hash),
        "run_id": str(m.run_id or rec.path.name),
        "n_keyframes": len({r.keyframe_id for r in rec.results}),
        "skipped": dict(m.skipped),
    }
    if isinstance(planned, int):
        info["n_planned"] = planned
    return canonical(rec.results, rec.decisions) + (info,)


def canonical(results: Sequence[KeyframeResult], decisions: Sequence[DecisionRecord]
              ) -> tuple[list[KeyframeResult], list[DecisionRecord]]:
    """Records sorted by (agent, keyframe id[, decision index]): sums and resampling draws do
    not depend on the order in which chunks were written."""
    return (sorted(results, key=lambda r: (r.agent, r.keyframe_id)),
            sorted(decisions, key=lambda d: (d.agent, d.keyframe_id, d.decision_index)))


def merge_runs(
    runs: Iterable[tuple[Sequence[KeyframeResult], Sequence[DecisionRecord], RunInfo]],
) -> tuple[list[KeyframeResult], list[DecisionRecord], RunInfo]:
    """Concatenate runs; the first occurrence of (agent, keyframe_id) and of
    (agent, keyframe_id, decision_index) wins. Run info: names / hashes / run ids joined,
    ``synthetic`` if any run is synthetic.
    """
    results: dict[tuple[str, str], KeyframeResult] = {}
    decisions: dict[tuple[str, str, int], DecisionRecord] = {}
    # shards of one run hold disjoint work; of overlapping runs the first one's record wins
    infos: list[RunInfo] = []
    for res, decs, info in runs:
        for r in res:
            results.setdefault((r.agent, r.keyframe_id), r)
        for x in decs:
            decisions.setdefault((x.agent, x.keyframe_id, x.decision_index), x)
        infos.append(info)

    def join(key: str) -> str:
        seen: list[str] = []
        for i in infos:
            v = str(i.get(key, ""))
            if v and v not in seen:
                seen.append(v)
        return ", ".join(seen)

    rs, decs = canonical(list(results.values()), list(decisions.values()))
    skipped: dict[str, str] = {}
    for i in infos:
        for k, v in (i.get("skipped") or {}).items():
            skipped.setdefault(k, v)
    planned = [i["n_planned"] for i in infos if "n_planned" in i]
    merged: RunInfo = {
        "skipped": skipped,
        "data_name": join("data_name") or "unknown",
        "synthetic": any(bool(i.get("synthetic")) for i in infos),
        "data_hash": join("data_hash"),
        "run_id": join("run_id"),
        "n_keyframes": len({r.keyframe_id for r in rs}),
    }
    if planned:
        merged["n_planned"] = max(planned)
    return rs, decs, merged


def load_runs(
    run_dirs: Sequence[str | Path],
) -> tuple[list[KeyframeResult], list[DecisionRecord], RunInfo]:
    """:func:`load_run` each directory and :func:`merge_runs` them."""
    if not run_dirs:
        raise ValueError("no run directory given")
    return merge_runs(load_run(d) for d in run_dirs)


def write_leaderboards(rec: RunRecords, *, keyframe_ids: set[str], agents: Iterable[str],
                       skipped: dict[str, str], seed: int, include_incomplete: bool = False):
    """Build the leaderboard of a run's committed records (only the run's keyframes and
    agents, the human baseline always) and write ``leaderboard.{md,csv,json}`` and
    ``report.html`` into its directory; returns the leaderboard."""
    from harness.report import build_leaderboard
    from harness.report.formats import to_csv, to_json, to_markdown
    from harness.report.html import to_html

    results, decisions, info = from_records(rec)
    wanted = set(agents) | {"human"}  # the human baseline is every comparison's anchor
    results = [r for r in results if r.keyframe_id in keyframe_ids and r.agent in wanted]
    decisions = [d for d in decisions if d.keyframe_id in keyframe_ids and d.agent in wanted]
    info["n_planned"] = len(keyframe_ids)
    info["skipped"] = skipped
    lb = build_leaderboard(results, decisions, run_info=info, seed=seed,
                           include_incomplete=include_incomplete)
    (rec.path / "leaderboard.md").write_text(to_markdown(lb))
    (rec.path / "leaderboard.csv").write_text(to_csv(lb))
    (rec.path / "leaderboard.json").write_text(to_json(lb))
    (rec.path / "report.html").write_text(to_html(lb))
    return lb
