"""Ray as the distributed engine (``harness run --backend ray [--address ...]``).

Install with ``pip install 'harness[ray]'``. The process that runs ``harness run`` is Ray's
driver and does everything a local run does except playing: it plans the chunks, splits them
into shards (round robin, ``--workers`` of them, default twice the cluster's CPUs), and
submits each shard as a Ray task. A task plays its chunks on whichever node Ray puts it
(one CPU each, one torch thread) and returns their results, decisions and counters together
with the cassette records it made. The driver appends those records to the cassettes first
and then commits the results to the run directory, so the run directory and every cassette
keep their one writer and no committed decision lacks its recorded answer. A killed driver
loses the tasks in flight only; the same command resumes.

Limits across tasks are split statically: a task gets ``1/S`` of each model's concurrency,
rpm and tpm (``S``: the tasks that can run at once) and at most ``1/S`` of the budget left
when it starts, so the totals hold on any cluster. Replays read a slim cassette index the
driver puts into Ray's object store once. Workers must be able to import ``harness`` (the
same version): on a local instance the driver's own source path is passed to them; on a
cluster install it on every node (docs/openloop.md, "Ray").
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any

from harness.openloop.work import PlayerSpec, Unit, UnitOutcome, UnitPlayer

#: CPUs of the local instance ``--backend ray`` starts without ``--address``.
LOCAL_CPUS_ENV = "HARNESS_RAY_CPUS"


def ray_module():
    """``import ray`` with a clear message when the extra is not installed."""
    try:
        import ray
    except ImportError:
        raise ImportError("--backend ray needs Ray: pip install 'harness[ray]'") from None
    return ray


def harness_source() -> str:
    """The directory holding the ``harness`` package this process runs."""
    return str(Path(__file__).resolve().parents[2])


def ray_init(address: str | None = None, *, num_cpus: int | None = None):
    """Connect to a Ray cluster (``address``), or start a small local instance; idempotent.

    Workers get this process's ``harness`` source on their ``PYTHONPATH`` (a local instance
    runs the same checkout; a cluster's nodes need ``harness`` installed).
    """
    ray = ray_module()
    if ray.is_initialized():
        return ray
    env = {"PYTHONPATH": os.pathsep.join(
        p for p in (harness_source(), os.environ.get("PYTHONPATH", "")) if p),
        "LITELLM_LOCAL_MODEL_COST_MAP": "True"}
    for var in ("HARNESS_CACHE_DIR", "HARNESS_DATA_DIR", "HARNESS_UVLOOP", "HARNESS_TEMPLATES",
                "HARNESS_MODELS", "HARNESS_CASSETTE_DIR"):
        if os.environ.get(var):
            env[var] = os.environ[var]
    kw: dict[str, Any] = {"runtime_env": {"env_vars": env}, "log_to_driver": False,
                          "include_dashboard": False, "ignore_reinit_error": True}
    if address:
        ray.init(address=address, **kw)
    else:
        cpus = num_cpus or int(os.environ.get(LOCAL_CPUS_ENV, 0)) or os.cpu_count() or 1
        ray.init(num_cpus=cpus, **kw)
    return ray


def cluster_cpus(ray) -> int:
    """CPUs of the connected cluster (at least 1)."""
    return max(1, int(ray.cluster_resources().get("CPU", 1)))


def split_limits(registry, models: list[str], slots: int):
    """A copy of ``registry`` whose ``models`` have ``1/slots`` of their concurrency, rpm and
    tpm (at least 1 each)."""
    from harness.providers.registry import registry_from_dict

    out = []
    for m in registry.models:
        d = m.model_dump()
        if m.name in models:
            d["concurrency"] = max(1, m.concurrency // slots)
            for k in ("rpm", "tpm"):
                if d.get(k) is not None:
                    d[k] = max(1, d[k] // slots)
        out.append(d)
    return registry_from_dict({"models": out}, source=registry.source or "registry")


def shards_of(units: list[Unit], n: int) -> list[list[Unit]]:
    """``units`` dealt round robin into ``n`` non-empty shards (in order within each)."""
    n = max(1, min(n, len(units)))
    return [units[i::n] for i in range(n)]


class RayExecutor:
    """Players in Ray tasks (``--backend ray``): the units dealt into ``tasks`` shards (default
    twice the cluster's CPUs), each shard one task.

    Args:
        address: the cluster (``None``: a local instance).
        tasks: shards to deal the units into (``None``: twice the cluster's CPUs).
        cassettes: the run's cassettes; this process writes the records the tasks return.
    """

    def __init__(self, address: str | None = None, tasks: int | None = None,
                 cassettes: Any = None) -> None:
        self.address = address
        self.tasks = tasks
        self.cassettes = cassettes
        self.description = "Ray tasks"

    def play(self, spec: PlayerSpec, ledger, units: list[Unit], *,
             chunks_in_flight: int) -> None:
        ray = ray_init(self.address)
        slots = min(cluster_cpus(ray), len(units))
        tasks = shards_of(units, self.tasks or 2 * slots)
        slots = min(slots, len(tasks))
        self.description = f"{len(tasks)} Ray task(s)"
        llm = spec.llm
        conditions = [u for u in units if u.condition is not None]
        index_ref = None
        if conditions:
            assert llm is not None, "LLM units without the LLM options"
            models = sorted({u.condition.model for u in conditions})
            spec = PlayerSpec(spec.data, spec.model, spec.references,
                              replace(llm, registry=split_limits(llm.registry, models, slots)))
            index_ref = ray.put(_cassette_index(llm.cassette_dir, models))
        spec_ref = ray.put(spec)
        remote = ray.remote(num_cpus=1, max_retries=1)(play_shard)
        writer = self.cassettes
        own_writer = writer is None and bool(conditions)
        if own_writer:
            from harness.providers.limits import LocalCassettes

            writer = LocalCassettes(llm.cassette_dir)
        ledger.stats.start_play()
        spent = 0.0
        pending: dict[Any, list[Unit]] = {}
        queue = list(tasks)[::-1]

        def submit() -> None:
            while queue and len(pending) < slots:
                shard = []
                for u in queue.pop():
                    if ledger.stopped(u):
                        ledger.finish(u, None)
                    else:
                        shard.append(u)
                if not shard:
                    continue
                share = None
                if llm is not None and llm.max_cost is not None:
                    share = max(0.0, llm.max_cost - llm.spent_before - spent) / slots
                pending[remote.remote(spec_ref, index_ref, shard, share)] = shard

        try:
            submit()
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                shard = pending.pop(ready[0])
                outcome = ray.get(ready[0])
                for model_name, rec in outcome["cassette"]:  # before the results using them
                    if rec["key"] not in writer.cassette(model_name):  # two tasks, one key
                        writer.append_now(model_name, rec)
                if outcome["cassette"]:
                    writer.sync()
                spent += outcome["spent"]
                for i, out in outcome["units"]:
                    ledger.finish(shard[i], out)
                submit()
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
            if own_writer:
                writer.close()


def _cassette_index(directory, models: list[str]) -> dict[str, dict[str, dict]]:
    from harness.providers.cassette import Cassette, cassette_path

    return {m: Cassette(cassette_path(directory, m), fsync=False, slim=True).index
            for m in models}


class _CollectingCassettes:
    """A task's cassettes: the driver's index; new records kept to be returned."""

    def __init__(self, index: dict[str, dict[str, dict]] | None) -> None:
        self.index = {m: dict(v) for m, v in (index or {}).items()}
        self.records: list[tuple[str, dict]] = []

    def get(self, model: str, key: str):
        return self.index.get(model, {}).get(key)

    def existed(self, model: str) -> bool:
        return bool(self.index.get(model))

    async def append(self, model: str, record: dict) -> None:
        idx = self.index.setdefault(model, {})
        if record["key"] not in idx:
            idx[record["key"]] = record
            self.records.append((model, record))

    async def claim(self, model: str, key: str) -> dict | None:
        return None  # one task: its client's in-flight table shares answers

    def unclaim(self, model: str, key: str) -> None:
        pass

    def close(self) -> None:
        pass


def play_shard(spec: PlayerSpec, index, units: list[Unit], max_cost: float | None
               ) -> dict[str, Any]:
    """A Ray task: play ``units`` here; their outcomes, new cassette records and spend."""
    import asyncio

    from harness.openloop.loop import run_loop
    from harness.openloop.runtime import set_torch_threads

    set_torch_threads(1)
    cassettes = _CollectingCassettes(index)
    player = UnitPlayer(spec, client=lambda llm: llm.client(cassettes=cassettes),
                        max_cost=max_cost)

    async def main() -> list[tuple[int, UnitOutcome]]:  # a shard's units at once: calls overlap
        outs = await asyncio.gather(*(player.play(u) for u in units))
        return list(enumerate(outs))

    try:
        outcomes = run_loop(main())
    finally:
        player.close()
    return {"units": outcomes, "cassette": cassettes.records, "spent": player.spent()}
