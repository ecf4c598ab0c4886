"""The output directory of ``harness match --out`` (one data set per role assignment).

Each assignment's ``dataset.json`` records the match (policies, games, seed, conditions) and
its pairing identity (:mod:`harness.closedloop.identity`). Before anything is played, a
directory holding these very games is noted (written again: the same games), and one holding
other games is refused in one line naming what changed (never a silent mix).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from harness.locks import LOCK_NAME


def assignment_dir(out: Path, ped: str, veh: str) -> Path:
    """The directory of one role assignment under ``out``: the policies' names, readable and
    reversible (:func:`harness.policies.registry.path_name`: ``student:hum`` ->
    ``student~hum``)."""
    from harness.policies.registry import path_name

    return out / f"{path_name(ped)}--{path_name(veh)}"


def match_key(ped: Any, veh: Any, games: int, seed: int, conditions: str) -> dict[str, Any]:
    """What ``dataset.json`` records of an assignment: the match and its identity."""
    from harness.closedloop.identity import pairing_identity, policy_identity

    ids = {ped.name: policy_identity(ped), veh.name: policy_identity(veh)}
    return {"ped": ped.name, "veh": veh.name, "games": games, "seed": seed,
            "conditions": conditions, "policies": ids,
            "identity": pairing_identity(ids[ped.name], ids[veh.name], games=games, seed=seed,
                                         policy_seed=seed, conditions=conditions)}


def dir_state(d: Path, match: dict[str, Any]) -> str | None:
    """A note when ``d`` already holds this match's games; ``None`` when new.

    Raises:
        ValueError: ``d`` holds something else: other games (naming what changed: a
            policy's template, model or weights, the settings) or another command's output.
    """
    from harness.closedloop.identity import describe_change
    from harness.data.io import INFO_FILE

    if not d.exists() or not any(d.iterdir()):
        return None
    try:
        have = json.loads((d / INFO_FILE).read_text(encoding="utf-8")).get("match")
    except (OSError, ValueError, AttributeError):
        have = None
    if not isinstance(have, dict):
        raise ValueError(f"{d} holds another command's output; choose another --out or "
                         "delete it")
    settings = ("ped", "veh", "games", "seed", "conditions")
    if any(have.get(k) != match[k] for k in settings):
        was = {k: have.get(k) for k in settings}
        raise ValueError(f"{d} holds the games of another match ({was}); choose another "
                         "--out or delete it")
    if have.get("identity") != match["identity"]:
        old = have.get("policies") or {}
        why = "; ".join(f"{n}: {describe_change(old.get(n), now)}"
                        for n, now in match["policies"].items() if old.get(n) != now)
        raise ValueError(f"{d} holds the games of this match played by other policies "
                         f"({why or 'another game or code version'}); choose another --out "
                         "or delete it")
    return f"{d}: complete: holds these games already; writing the same games again"


def discard_if_empty(d: Path) -> None:
    """Remove a directory a command created when it holds nothing but its lock file and
    empty directories (a failed command leaves nothing behind)."""
    if not d.is_dir() or any(p.is_file() and p.name != LOCK_NAME for p in d.rglob("*")):
        return
    for p in sorted(d.rglob("*"), key=lambda p: len(p.parts), reverse=True):
        p.unlink() if p.is_file() else p.rmdir()
    d.rmdir()


def humanai_dir_state(d: Path, names: list[str], seed: int) -> str | None:
    """Before playing: a note when ``d`` already holds the report of this evaluation (the same
    policies and seed; it is played and written again whole, so nothing old is kept); ``None``
    when new.

    Raises:
        ValueError: ``d`` holds another evaluation's report or another command's output.
    """
    known = {LOCK_NAME, "events.jsonl", "report.md", "report.csv", "report.json", "report.html"}
    present = {p.name for p in d.iterdir()} if d.is_dir() else set()
    if present - known:
        raise ValueError(f"{d} holds another command's output "
                         f"({', '.join(sorted(present - known)[:3])}); choose another --out "
                         "or delete it")
    if "report.json" not in present:
        return None
    try:
        have = json.loads((d / "report.json").read_text(encoding="utf-8"))
        key = (have["settings"]["seed"], sorted(r["name"] for r in have["ranking"]))
    except (OSError, ValueError, KeyError, TypeError):
        key = None
    if key != (seed, sorted(names)):
        was = f" (seed {key[0]}, policies {', '.join(key[1])})" if key else ""
        raise ValueError(f"{d} holds the report of another evaluation{was}; choose another "
                         "--out or delete it")
    return f"{d}: complete: holds this evaluation's report already; writing it again"
