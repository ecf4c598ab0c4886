"""The list of past runs (``harness runs list`` / ``show``; docs/openloop.md "Past runs").

Each directory is recognised by its own record: an open-loop run by its manifest (read through
:func:`harness.openloop.manifest.read_manifest`) and ``summary.json`` (the run's counters), a
tournament by its manifest (``"kind": "tournament"``), a simulated human-AI evaluation by its
``report.json``, a match assignment by the ``match`` key of its data set's ``dataset.json``.
Nothing is recomputed: a run's status comes from what it recorded.

Status of an open-loop run:

* ``complete``: every condition of the manifest played every planned keyframe;
* ``budget-stopped``: ``--max-cost`` stopped its live calls (``summary.json``);
* ``failed``: a condition was stopped (``--max-failures``);
* ``partial``: anything else (interrupted, still playing, or no ``summary.json`` yet);
* ``merged``: combined from shards by ``harness merge`` (its sources carry their own status).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class RunEntry:
    """One past run, as ``harness runs list`` shows it.

    Attributes:
        id: the directory's name (``run-<hash>``, ``tournament-<hash>``, ...).
        kind: ``run``, ``tournament``, ``humanai`` or ``match``.
        date: when it was created (ISO 8601; the directory's time when it records none).
        data: the data set (open loop), or what the games were (closed loop).
        agents: the models x the strategies and the number of reference agents
            (``mock-a, mock-b x base, hsn + 5 references``), or the policies.
        status: see the module docstring.
        spend: USD of the live calls (``None``: unknown price or nothing recorded).
        path: the directory.
        details: what ``runs show`` adds (conditions, keyframes, commands, reports).
    """

    id: str
    kind: str
    date: str
    data: str
    agents: str
    status: str
    spend: float | None
    path: str
    details: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return asdict(self)


def _mtime(p: Path) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S+0000", time.gmtime(p.stat().st_mtime))


def _read_json(p: Path) -> Any:
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _run_status(manifest: Any, summary: dict[str, Any] | None) -> str:
    if manifest.merged_from:
        return "merged"
    if not isinstance(summary, dict):
        return "partial"
    if summary.get("budget_stop"):
        return "budget-stopped"
    if summary.get("failed"):
        return "failed"
    planned = manifest.keyframes.get("count")
    done = summary.get("keyframes_done") or {}
    agents = [a for a in manifest.conditions if a not in manifest.skipped]
    if planned and agents and all(done.get(a, 0) >= planned for a in agents):
        return "complete"
    return "partial"


def open_loop_entry(path: Path) -> RunEntry:
    """The entry of an open-loop run directory.

    Raises:
        FileNotFoundError, ManifestError: no readable manifest.
    """
    from harness.openloop.manifest import read_manifest

    m = read_manifest(path)
    summary = _read_json(path / "summary.json")
    llm = {a: c for a, c in m.conditions.items() if c.kind == "llm"}
    models = sorted({c.model for c in llm.values() if c.model})
    strategies = sorted({c.strategy for c in llm.values() if c.strategy})
    refs = sorted(a for a, c in m.conditions.items() if c.kind != "llm")
    agents = (f"{', '.join(models)} x {', '.join(strategies)}" if llm else "no model")
    agents += f" + {len(refs)} reference{'s' * (len(refs) != 1)}" if refs else ""
    spend = None
    if isinstance(summary, dict) and not summary.get("cost_unknown"):
        spend = summary.get("cost_usd")
    status = _run_status(m, summary)
    if m.shard:
        status += f" (shard {m.shard})"
    data = m.data.name + (" (synthetic)" if m.synthetic else "")
    done = (summary or {}).get("keyframes_done", {}) if isinstance(summary, dict) else {}
    details = {
        "data_hash": m.data_content_hash[:12], "keyframes": m.keyframes.get("count"),
        "models": models, "strategies": strategies, "references": refs,
        "conditions": {a: done.get(a, 0) for a in m.conditions},
        "skipped": dict(m.skipped), "commands": [i.get("command") for i in m.invocations],
        "calls": (summary or {}).get("calls") if isinstance(summary, dict) else None,
        "budget_stop": (summary or {}).get("budget_stop") if isinstance(summary, dict) else None,
        "failed": (summary or {}).get("failed") if isinstance(summary, dict) else None,
        "reports": sorted(p.name for p in path.glob("leaderboard.*")) + (
            ["report.html"] if (path / "report.html").exists() else []),
    }
    return RunEntry(path.name, "run", m.created or _mtime(path / "manifest.json"), data,
                    agents, status, spend, str(path), details)


def _tournament_entry(path: Path, man: dict[str, Any]) -> RunEntry:
    cfg = man.get("config") or {}
    pols = list(cfg.get("policies") or [])
    done = any(path.glob("report.*"))
    return RunEntry(path.name, "tournament", man.get("created") or _mtime(path / "manifest.json"),
                    f"{cfg.get('games', '?')} games per pairing, {cfg.get('conditions', '?')} "
                    "conditions", ", ".join(pols), "complete" if done else "partial", None,
                    str(path), {"config": cfg})


def _humanai_entry(path: Path, rep: dict[str, Any]) -> RunEntry:
    names = [r.get("name") for r in rep.get("ranking", []) if isinstance(r, dict)]
    seed = (rep.get("settings") or {}).get("seed")
    return RunEntry(path.name, "humanai", _mtime(path / "report.json"),
                    f"simulated human-AI evaluation (seed {seed})", ", ".join(map(str, names)),
                    "complete", None, str(path), {"settings": rep.get("settings")})


def _match_entry(path: Path, info: dict[str, Any]) -> RunEntry:
    m = info["match"]
    return RunEntry(f"{path.parent.name}/{path.name}", "match", _mtime(path / "dataset.json"),
                    f"{m.get('games')} games, {m.get('conditions')} conditions, seed "
                    f"{m.get('seed')}", f"{m.get('ped')} (ped) vs {m.get('veh')} (veh)",
                    "complete", None, str(path), {"match": m})


def entry(path: Path) -> RunEntry | None:
    """The entry of ``path`` if it holds a run this module recognises, else ``None``."""
    path = Path(path).resolve()
    man = _read_json(path / "manifest.json")
    if isinstance(man, dict) and man.get("format") == "harness-run":
        try:
            return open_loop_entry(path)
        except (OSError, ValueError):
            return RunEntry(path.name, "run", _mtime(path / "manifest.json"), "?", "?",
                            "unreadable manifest", None, str(path))
    if isinstance(man, dict) and man.get("kind") == "tournament":
        return _tournament_entry(path, man)
    rep = _read_json(path / "report.json")
    if isinstance(rep, dict) and "ranking" in rep and "settings" in rep:
        return _humanai_entry(path, rep)
    info = _read_json(path / "dataset.json")
    if isinstance(info, dict) and isinstance(info.get("match"), dict):
        return _match_entry(path, info)
    return None


def list_runs(roots: list[Path]) -> list[RunEntry]:
    """The runs in ``roots`` (each a run itself, or a directory of runs, one level down; a
    match directory's assignments two levels), newest first."""
    seen: dict[str, RunEntry] = {}
    for root in roots:
        root = Path(root)
        cands = [root] + (sorted(p for p in root.iterdir() if p.is_dir())
                          if root.is_dir() else [])
        for p in cands:
            e = entry(p)
            if e is None and p != root and p.is_dir():
                for sub in sorted(q for q in p.iterdir() if q.is_dir()):
                    if (s := entry(sub)) is not None and s.kind == "match":
                        seen.setdefault(s.path, s)
            elif e is not None:
                seen.setdefault(e.path, e)
    return sorted(seen.values(), key=lambda e: (e.date, e.id), reverse=True)
