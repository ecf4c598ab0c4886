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

import contextlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from harness.openloop.runner import Runner, Unit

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
    import harness

    return str(Path(harness.__file__).resolve().parent.parent)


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


def play_ray(runner: Runner, *, cfg, model: Any, llm, display: Callable[[], Any] | None = None
             ) -> int:
    """Play ``runner``'s remaining chunks as Ray tasks; returns the number of tasks."""
    from harness.openloop.workers import LLMWorkerSpec, WorkerSpec, merge_counters

    display = display or contextlib.nullcontext
    ray = ray_init(cfg.address)
    references = runner.plan_references()
    conditions = runner.plan_conditions()
    units = references + conditions
    if not units:
        return 0
    slots = min(cluster_cpus(ray), len(units))
    tasks = shards_of(units, cfg.workers or 2 * slots)
    slots = min(slots, len(tasks))
    wspec = None
    index_ref = None
    if conditions:
        models = sorted({c.model for c in runner.conditions})
        wspec = LLMWorkerSpec(split_limits(llm.registry, models, slots), llm.templates,
                              str(llm.cassette_dir), llm.record_mode, llm.offline,
                              llm.use_cache, llm.max_cost, llm.strict_protocol,
                              templates_dir=None if llm.templates_dir is None
                              else str(llm.templates_dir))
        index_ref = ray.put(_cassette_index(llm.cassette_dir, models))
    spec_ref = ray.put(WorkerSpec(runner.data, model, [p.name for p in runner.references],
                                  wspec))
    remote = ray.remote(num_cpus=1, max_retries=1)(play_shard)
    from harness.providers.limits import LocalCassettes

    writer = LocalCassettes(llm.cassette_dir) if conditions else None
    runner.stats.start_play()
    stop: dict[str, str] = {}
    spent = 0.0
    pending: dict[Any, list[Unit]] = {}
    queue = list(tasks)[::-1]

    def submit() -> None:
        while queue and len(pending) < slots and "__budget__" not in stop:
            shard = [u for u in queue.pop() if u.agent not in stop]
            if not shard:
                continue
            share = None
            if llm is not None and llm.max_cost is not None:
                share = max(0.0, llm.max_cost - spent) / slots
            pending[remote.remote(spec_ref, index_ref, shard, share)] = shard

    try:
        with display():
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
                for i, kind, a, b, counters in outcome["units"]:
                    unit = shard[i]
                    merge_counters(runner.stats, counters)
                    if kind == "done" and unit.condition is None:
                        runner._reference_done(unit.agent, a, b)
                    elif kind == "done" and unit.agent not in stop:
                        runner._condition_done(stop, unit.agent, a, b)
                    elif kind == "budget":
                        stop["__budget__"] = a
                    elif kind == "error":
                        if unit.condition is None:
                            raise RuntimeError(f"reference agent {unit.agent}: {a}")
                        runner._halt(stop, unit.agent, a)
                submit()
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if writer is not None:
            writer.close()
    runner._budget_stop(stop)
    return len(tasks)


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


def play_shard(spec, index, units: list[Unit], max_cost: float | None) -> dict[str, Any]:
    """A Ray task: play ``units`` here; their outcomes, new cassette records and spend."""
    import asyncio

    from harness.openloop.execute import set_torch_threads
    from harness.openloop.loop import run_loop
    from harness.openloop.runner import BudgetExceeded, keyframe_batch
    from harness.openloop.session import LLMSetup, make_predictor
    from harness.policies import PolicyContext, resolve

    set_torch_threads(1)
    predict = make_predictor(spec.model)
    ctx = PolicyContext(config=spec.data.config, dataset=spec.data.dataset)
    refs = {n: resolve(n, ctx) for n in spec.references}
    cassettes = _CollectingCassettes(index)
    setup = client = None
    if spec.llm is not None:
        from harness.providers.client import ProviderClient
        from harness.providers.registry import registry_from_dict

        llm = spec.llm
        reg = registry_from_dict({"models": [m.model_dump() for m in llm.registry.models]},
                                 source=llm.registry.source or "registry")
        client = ProviderClient(reg, cassette_dir=llm.cassette_dir,
                                record_mode=llm.record_mode, offline=llm.offline,
                                use_cache=llm.use_cache, cassettes=cassettes)
        setup = LLMSetup.for_data(llm.template_registry(), client, spec.data, max_cost=max_cost,
                                  strict_protocol=llm.strict_protocol)
    policies: dict[str, Any] = {}
    sent: dict[str, dict[str, Any]] = {}

    def counters() -> dict[str, dict[str, Any]]:
        from harness.openloop.workers import COUNTER_FIELDS

        if setup is None:
            return {}
        out = {}
        for agent, c in setup.stats.per_agent.items():
            last = sent.setdefault(agent, {f: 0 for f in COUNTER_FIELDS})
            delta = {f: getattr(c, f) - last[f] for f in COUNTER_FIELDS if f != "cost_unknown"}
            delta["cost_unknown"] = c.cost_unknown
            out[agent] = delta
            sent[agent] = {f: getattr(c, f) for f in COUNTER_FIELDS}
        return out

    async def one(i: int, u: Unit):
        if u.condition is None:
            pol = refs[u.agent]
        else:
            pol = policies.get(u.agent)
            if pol is None:
                pol = policies[u.agent] = setup.llm_policy(u.condition.model,
                                                           u.condition.strategy)
        c = u.condition
        try:
            res, dec = await _play(spec.data, keyframe_batch(u.keyframes,
                                                             spec.data.dataset.index_of),
                                   pol, predict, u.agent, c)
        except BudgetExceeded as exc:
            return (i, "budget", str(exc), None, counters())
        except Exception as exc:  # noqa: BLE001 - reported to the driver
            return (i, "error", f"{type(exc).__name__}: {exc}", None, counters())
        return (i, "done", res, dec, counters())

    async def main():  # a shard's chunks all at once: its LLM calls overlap
        return await asyncio.gather(*(one(i, u) for i, u in enumerate(units)))

    try:
        outcomes = run_loop(main())
    finally:
        if client is not None:
            client.close()
    return {"units": outcomes, "cassette": cassettes.records,
            "spent": 0.0 if setup is None else setup.cost_so_far}


async def _play(data, keyframes, policy, predict, agent, cond):
    from harness.openloop.rollout import play_keyframes

    return await play_keyframes(data, keyframes, policy, predict, agent=agent,
                                model=cond and cond.model, strategy=cond and cond.strategy)
