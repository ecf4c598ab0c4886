"""The reference-results cache of ``harness run``: the reference agents' results (human, hold,
the robots) never change for the same data, outcome model, keyframes and code, so they are
stored once per key in the user cache directory and reused by every later run (issue 16;
docs/decisions.md). The default population's are shipped (:data:`SHIPPED_DIR`, read beside the
user cache, each file checked against its sha256; issue 33).

A key is what the results depend on: the data set's hash, the outcome model's hash, the game,
the cadence (:func:`~harness.openloop.identity.reference_key`) and, per policy, its name, its
weights' hash (trained policies) and
:data:`~harness.openloop.rollout.SCORING_VERSION` (the scoring code), so a cache
survives upgrades that do not change a result.
"""

from __future__ import annotations

import gzip
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from harness.locks import locked_dir
from harness.paths import resources_dir
from harness.types import DecisionRecord, KeyframeResult

#: Reference results shipped with the package (``<key>/<policy>-<identity>.jsonl.gz`` and
#: ``manifest.json``: each file's sha256), built by ``python -m harness.openloop.shipped``.
SHIPPED_DIR = resources_dir() / "openloop" / "reference-results"
MANIFEST = "manifest.json"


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

    def __init__(self, root: Path, key: str, shipped: Path | None | bool = True) -> None:
        self.dir = Path(root) / key
        self.key = key
        #: the shipped results' directory (``True``: :data:`SHIPPED_DIR`; ``None``: none)
        self.shipped = SHIPPED_DIR if shipped is True else (Path(shipped) if shipped else None)

    def _path(self, name: str) -> Path:
        return self.dir / f"{safe_name(name)}.jsonl"

    def load(self, name: str) -> dict[str, Cached]:
        """keyframe id -> its :class:`Cached` results of one policy: the shipped ones, then
        the user cache's (a later line wins)."""
        from harness.openloop.rundir import read_jsonl

        mine = parse_lines(read_jsonl(self._path(name)))
        want = shipped_sha256(self.shipped, self.key, name)
        marker = self.dir / f"{safe_name(name)}.shipped"
        if want is None or (marker.is_file() and marker.read_text() == want):
            return mine  # nothing shipped, or taken into the user cache already
        shipped = parse_lines(read_shipped(self.shipped, self.key, name))
        new = [c for k, c in shipped.items() if k not in mine]
        if new:  # into the user cache, with their run-directory lines (encoded once)
            line = chunk_line([c.result for c in new], [d for c in new for d in c.decisions])
            self._append(name, line)
            rl, dl = iter(line.get("result_lines") or []), iter(line.get("decision_lines") or [])
            for c in new:
                mine[c.result.keyframe_id] = Cached(c.result, c.decisions, next(rl, None),
                                                    [next(dl, None) for _ in c.decisions])
        if shipped:
            with locked_dir(self.dir, "reference cache", blocking=True):
                marker.write_text(want)
        return mine

    def store(self, name: str, results: list[KeyframeResult],
              decisions: list[DecisionRecord]) -> None:
        """Append a played chunk (its results and their decisions) as one line."""
        self._append(name, chunk_line(results, decisions))

    def _append(self, name: str, line: dict[str, Any]) -> None:
        # runs (shards) on one machine append side by side: the lock of harness/locks.py,
        # blocking (a short critical section)
        from harness.openloop.rundir import JsonlWriter

        with locked_dir(self.dir, "reference cache", blocking=True):
            w = JsonlWriter(self._path(name))
            try:
                w.write_many([line])
            finally:
                w.close()


def safe_name(name: str) -> str:
    """A policy's cache file name (``<name>-<identity>``, characters other than letters,
    digits and ``-_.`` replaced)."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def shipped_sha256(root: Path | None, key: str, name: str) -> str | None:
    """The manifest's sha256 of a policy's shipped results (``None``: none shipped)."""
    if root is None:
        return None
    try:
        want = json.loads((root / MANIFEST).read_text())["files"].get(
            f"{key}/{safe_name(name)}.jsonl.gz")
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None
    return want if isinstance(want, str) else None


def read_shipped(root: Path | None, key: str, name: str) -> list[dict[str, Any]]:
    """The lines of a policy's shipped results under ``root`` (``[]`` when none are shipped
    for this key, or when the file's sha256 is not the manifest's: a damaged file is never
    read, its results are computed)."""
    want = shipped_sha256(root, key, name)
    if root is None or want is None:
        return []
    path = root / f"{key}/{safe_name(name)}.jsonl.gz"
    try:
        if not path.is_file():
            return []
        blob = path.read_bytes()
        if hashlib.sha256(blob).hexdigest() != want:
            return []
        text = gzip.decompress(blob).decode("utf-8")
    except (OSError, ValueError, KeyError, TypeError, EOFError, gzip.BadGzipFile):
        return []
    out = []
    for raw in text.splitlines():
        try:
            out.append(json.loads(raw))
        except json.JSONDecodeError:
            return []  # the sha256 matched: a file written wrong, not torn; use none of it
    return out


def parse_lines(lines: list[dict[str, Any]]) -> dict[str, Cached]:
    """keyframe id -> :class:`Cached` of a policy's cache lines (a later line wins; a line of
    an unknown layout is skipped: those keyframes are computed)."""
    from harness.openloop.rundir import LINE_FORMAT, field_names

    out: dict[str, Cached] = {}
    for line in lines:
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


def chunk_line(results: list[KeyframeResult], decisions: list[DecisionRecord]
               ) -> dict[str, Any]:
    """The cache line of a played chunk: its results and their decisions, columns named
    once, with each record's run-directory line when it has one."""
    from harness.openloop.rundir import LINE_FORMAT, field_names, line_prefixes, values

    ids = {r.keyframe_id for r in results}
    decisions = [d for d in decisions if d.keyframe_id in ids]
    line: dict[str, Any] = {"result_fields": list(field_names(KeyframeResult)),
                            "decision_fields": list(field_names(DecisionRecord)),
                            "results": [values(r) for r in results],
                            "decisions": [values(d) for d in decisions]}
    rl, dl = line_prefixes(results), line_prefixes(decisions)
    if rl is not None and dl is not None:  # the run directory's lines: no re-encoding
        line.update(line_format=LINE_FORMAT, result_lines=rl, decision_lines=dl)
    return line


def _columns(cls: type[Any], names: list[str], rows: list[list[Any]]) -> list[Any]:
    """Records of ``cls`` from rows of values named ``names`` (fields it lacks are dropped,
    missing ones take their defaults; positional when the layout is the current one)."""
    from harness.openloop.rundir import field_names

    if tuple(names) == field_names(cls):
        return [cls(*v) for v in rows]
    keep = [(i, n) for i, n in enumerate(names) if n in set(field_names(cls))]
    return [cls(**{n: v[i] for i, n in keep}) for v in rows]
