"""Shards: a deterministic split of a run's work, the same whoever plays it.

The work of a run is a list of **units**: one agent (a reference agent or a
``model/strategy`` condition) on one chunk of :data:`SHARD_CHUNK` consecutive keyframes of
the run's keyframe order. Unit ``i`` of agent ``a`` belongs to shard
``(i + offset(a)) mod N`` (0-based), where ``offset`` is a hash of the agent's name, so

* every shard gets about 1/N of every agent's keyframes (the round robin), and the first
  chunks of different agents land on different shards;
* the split depends only on the agent names, the keyframe order and N: not on the number of
  worker processes, the order of ``--models``, the chunk size a run plays with, or the
  machine. ``harness run --shard K/N`` plays shard K (1-based) into its own run directory;
  ``harness leaderboard DIR...`` (or ``harness merge``) combines them into the results of
  one unsharded run (docs/openloop.md, "Workers, shards and Ray").
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from typing import Any

#: Keyframes per unit of sharded work (independent of the chunk size a run plays with).
SHARD_CHUNK = 128
#: Most shards of one run.
MAX_SHARDS = 100_000

_SHARD = re.compile(r"^\s*(\d+)\s*/\s*(\d+)\s*$")


def parse_shard(text: str) -> tuple[int, int]:
    """``"K/N"`` -> ``(K, N)`` with 1 <= K <= N.

    Raises:
        ValueError: naming the expected form.
    """
    m = _SHARD.match(str(text))
    if not m:
        raise ValueError(f"--shard {text!r}: expected K/N, e.g. 1/4 (the first of four parts)")
    k, n = int(m.group(1)), int(m.group(2))
    if not 1 <= n <= MAX_SHARDS:
        raise ValueError(f"--shard {text!r}: N must be 1..{MAX_SHARDS:,}")
    if not 1 <= k <= n:
        raise ValueError(f"--shard {text!r}: K must be 1..{n} (shards are numbered from 1)")
    return k, n


def agent_offset(agent: str, n: int) -> int:
    """The shard of an agent's first unit (a stable hash of its name, mod ``n``)."""
    h = hashlib.sha256(agent.encode("utf-8")).digest()
    return int.from_bytes(h[:8], "big") % n


def unit_shard(agent: str, unit: int, n: int) -> int:
    """The shard (0-based) of unit ``unit`` of ``agent`` among ``n`` shards."""
    return (unit + agent_offset(agent, n)) % n


def shard_keyframes(agent: str, keyframes: Sequence[dict[str, Any]],
                    shard: tuple[int, int] | None) -> list[dict[str, Any]]:
    """The keyframes of ``agent`` that shard ``(K, N)`` plays (all for ``None``), in order."""
    if shard is None:
        return list(keyframes)
    k, n = shard
    out: list[dict[str, Any]] = []
    for u in range(0, (len(keyframes) + SHARD_CHUNK - 1) // SHARD_CHUNK):
        if unit_shard(agent, u, n) == k - 1:
            out += keyframes[u * SHARD_CHUNK:(u + 1) * SHARD_CHUNK]
    return out


def shard_label(shard: tuple[int, int] | None) -> str | None:
    """``"K/N"`` or ``None``."""
    return None if shard is None else f"{shard[0]}/{shard[1]}"
