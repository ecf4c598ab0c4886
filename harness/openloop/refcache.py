"""The reference-results cache of ``harness run``: the reference agents' results (human, hold,
the robots) never change for the same data, outcome model, keyframes and code, so they are
stored once per key in the user cache directory and reused by every later run (issue 16;
docs/decisions.md)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from harness.locks import locked_dir
from harness.types import DecisionRecord, KeyframeResult


@dataclass(frozen=True, slots=True)
class Cached:
    """A reference policy's cached result on one keyframe: the result, its decisions and
    their run-directory lines up to the chunk id (``None``: not stored; encoded again)."""

    result: KeyframeResult
    decisions: list[DecisionRecord]
    result_line: str | None
    decision_lines: list[str | None]


class ReferenceCache:
    """Results of the reference policies, reused across runs (they never change for the
    same data, outcome model, keyframe and code): ``DIR/<key>/<policy>.jsonl``, one line per
    stored chunk: ``{"result_fields": [...], "decision_fields": [...], "results": [[values]],
    "decisions": [[values]], "line_format": 1, "result_lines": [...], "decision_lines": [...]}``
    (columns named once, and each record's run-directory line up to its chunk id, so a warm
    run neither parses objects nor encodes lines again: docs/decisions.md). Lines of the older layout (``{"result": {...}, "decisions": [...]}``, one per
    keyframe) are still read. The key is the run identity minus what only LLM conditions
    depend on (docs/decisions.md)."""

    def __init__(self, root: Path, key: str) -> None:
        self.dir = Path(root) / key

    def _path(self, name: str) -> Path:
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name)
        return self.dir / f"{safe}.jsonl"

    def load(self, name: str) -> dict[str, Cached]:
        """keyframe id -> its :class:`Cached` results of one policy (a later line wins)."""
        from harness.openloop.rundir import LINE_FORMAT, field_names, read_jsonl

        out: dict[str, Cached] = {}
        for line in read_jsonl(self._path(name)):
            try:
                if "results" in line:
                    rs = _columns(KeyframeResult, line["result_fields"], line["results"])
                    ds = _columns(DecisionRecord, line["decision_fields"], line["decisions"])
                    rl, dl = line.get("result_lines"), line.get("decision_lines")
                    if (line.get("line_format") != LINE_FORMAT or rl is None or dl is None
                            or (len(rl), len(dl)) != (len(rs), len(ds))
                            or tuple(line["result_fields"]) != field_names(KeyframeResult)
                            or tuple(line["decision_fields"]) != field_names(DecisionRecord)):
                        rl, dl = [None] * len(rs), [None] * len(ds)
                    by_kf: dict[str, tuple[list[DecisionRecord], list[str | None]]] = {}
                    for d, text in zip(ds, dl, strict=True):
                        mine = by_kf.setdefault(d.keyframe_id, ([], []))
                        mine[0].append(d)
                        mine[1].append(text)
                    for r, text in zip(rs, rl, strict=True):
                        decs, texts = by_kf.get(r.keyframe_id, ([], []))
                        out[r.keyframe_id] = Cached(r, decs, text, texts)
                else:  # the older layout: one keyframe per line
                    r = _columns(KeyframeResult, list(line["result"]),
                                 [list(line["result"].values())])[0]
                    decs = [_columns(DecisionRecord, list(d), [list(d.values())])[0]
                            for d in line["decisions"]]
                    out[r.keyframe_id] = Cached(r, decs, None, [None] * len(decs))
            except (KeyError, TypeError, ValueError, IndexError, AttributeError):
                continue  # another layout: recompute
        return out

    def store(self, name: str, results: list[KeyframeResult],
              decisions: list[DecisionRecord]) -> None:
        """Append a played chunk (its results and their decisions) as one line."""
        from harness.openloop.rundir import (
            LINE_FORMAT,
            JsonlWriter,
            field_names,
            line_prefixes,
            values,
        )

        ids = {r.keyframe_id for r in results}
        decisions = [d for d in decisions if d.keyframe_id in ids]
        line: dict[str, Any] = {"result_fields": list(field_names(KeyframeResult)),
                                "decision_fields": list(field_names(DecisionRecord)),
                                "results": [values(r) for r in results],
                                "decisions": [values(d) for d in decisions]}
        rl, dl = line_prefixes(results), line_prefixes(decisions)
        if rl is not None and dl is not None:  # the run directory's lines: no re-encoding
            line.update(line_format=LINE_FORMAT, result_lines=rl, decision_lines=dl)
        # runs (shards) on one machine append side by side: the lock of harness/locks.py,
        # blocking (a short critical section)
        with locked_dir(self.dir, "reference cache", blocking=True):
            w = JsonlWriter(self._path(name))
            try:
                w.write_many([line])
            finally:
                w.close()


def _columns(cls: type[Any], names: list[str], rows: list[list[Any]]) -> list[Any]:
    """Records of ``cls`` from rows of values named ``names`` (fields it lacks are dropped,
    missing ones take their defaults; positional when the layout is the current one)."""
    from harness.openloop.rundir import field_names

    if tuple(names) == field_names(cls):
        return [cls(*v) for v in rows]
    keep = [(i, n) for i, n in enumerate(names) if n in set(field_names(cls))]
    return [cls(**{n: v[i] for i, n in keep}) for v in rows]
