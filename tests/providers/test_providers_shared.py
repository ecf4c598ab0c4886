"""Limits and cassettes shared by worker processes through the coordinator (one event loop
here: each "worker" is a Link over its own socket pair, as in a run)."""

from __future__ import annotations

import asyncio
import socket
import time

from harness.providers.cassette import Cassette, cassette_path
from harness.providers.gzlog import read_members
from harness.providers.registry import registry_from_dict
from harness.providers.shared import (
    Channel,
    Coordinator,
    Link,
    RemoteCassettes,
    RemoteLimits,
)


def _registry(concurrency=2):
    return registry_from_dict({"models": [{
        "name": "m", "litellm_model": "openai/m", "api_base": "http://127.0.0.1:9/v1",
        "api_key_env": None, "concurrency": concurrency}]})


async def _setup(coord: Coordinator, n: int):
    """n worker links served by the coordinator."""
    links, tasks = [], []
    for i in range(n):
        a, b = socket.socketpair()
        parent = await Channel.open(a)
        child = await Channel.open(b)
        coord.add_worker(i)

        async def serve(i=i, ch=parent):
            while (msg := await ch.recv()) is not None:
                assert coord.handle(i, ch, msg), msg

        tasks.append(asyncio.ensure_future(serve()))
        link = Link(child, lambda msg: None)
        tasks.append(asyncio.ensure_future(link.run()))
        links.append((link, child))
    return links, tasks


def test_concurrency_holds_across_workers(tmp_path):
    reg = _registry(concurrency=2)
    spec = reg.get("m")

    async def main():
        coord = Coordinator(reg, tmp_path)
        links, tasks = await _setup(coord, 3)
        limits = [RemoteLimits(link).for_model(spec) for link, _ in links]
        active, peak = 0, 0

        async def attempt(lim):
            nonlocal active, peak
            async with lim.slot():
                active += 1
                peak = max(peak, active)
                await asyncio.sleep(0.02)
                active -= 1

        await asyncio.gather(*(attempt(limits[i % 3]) for i in range(12)))
        for t in tasks:
            t.cancel()
        coord.close()
        return peak

    assert asyncio.run(main()) == 2  # three workers, one limit of two, never more in flight


def test_cool_down_of_one_worker_holds_the_others(tmp_path):
    reg = _registry(concurrency=4)
    spec = reg.get("m")

    async def main():
        coord = Coordinator(reg, tmp_path)
        links, tasks = await _setup(coord, 2)
        a = RemoteLimits(links[0][0]).for_model(spec)
        b = RemoteLimits(links[1][0]).for_model(spec)
        a.cool_down(0.3)  # worker A got a 429 with Retry-After: 0.3
        await asyncio.sleep(0.01)
        t0 = time.monotonic()
        async with b.slot():
            waited = time.monotonic() - t0
        for t in tasks:
            t.cancel()
        coord.close()
        return waited

    assert asyncio.run(main()) >= 0.25


def test_dead_worker_gives_back_its_slots(tmp_path):
    reg = _registry(concurrency=1)
    spec = reg.get("m")

    async def main():
        coord = Coordinator(reg, tmp_path)
        links, tasks = await _setup(coord, 2)
        a = RemoteLimits(links[0][0]).for_model(spec)
        b = RemoteLimits(links[1][0]).for_model(spec)
        await a.slot().__aenter__()  # worker 0 holds the only slot ... and dies
        coord.worker_gone(0)
        async with asyncio.timeout(2):
            async with b.slot():
                pass
        for t in tasks:
            t.cancel()
        coord.close()

    asyncio.run(main())


def test_one_writer_per_cassette(tmp_path):
    reg = _registry()

    async def main():
        coord = Coordinator(reg, tmp_path)
        links, tasks = await _setup(coord, 3)
        stores = [RemoteCassettes(link, tmp_path, {"m": False}) for link, _ in links]
        recs = [{"key": f"k{i % 7}", "model": "m", "response": str(i), "usage": {}}
                for i in range(30)]
        await asyncio.gather(*(stores[i % 3].append("m", r) for i, r in enumerate(recs)))
        # a worker sees its own records at once
        assert stores[0].get("m", "k0")["response"] == "0"
        for t in tasks:
            t.cancel()
        coord.close()

    asyncio.run(main())
    path = cassette_path(tmp_path, "m")
    members = read_members(path.read_bytes())
    assert len(members) == 1 and members[0].complete  # one writer session, one member
    c = Cassette(path)
    assert sorted(c.index) == [f"k{i}" for i in range(7)]  # each key written once
    assert sum(1 for _ in members[0].data.splitlines()) == 7


async def _leased(coord: Coordinator, n: int):
    """n workers as in a run: channels registered, leases started, each worker's Link
    handing the coordinator's lease and cool messages to its RemoteLimits."""
    limits, tasks, granted = [], [], []
    real_grant = coord._grant

    async def grant(*a):  # a slot granted by the coordinator: a message round trip per call
        granted.append(a)
        await real_grant(*a)

    coord._grant = grant
    for i in range(n):
        a, b = socket.socketpair()
        parent = await Channel.open(a)
        child = await Channel.open(b)
        coord.add_worker(i, parent)

        async def serve(i=i, ch=parent):
            while (msg := await ch.recv()) is not None:
                assert coord.handle(i, ch, msg), msg

        tasks.append(asyncio.ensure_future(serve()))
        holder = {}
        link = Link(child, lambda msg, h=holder: h["limits"].on_message(msg))
        holder["limits"] = RemoteLimits(link)
        limits.append(holder["limits"])
        tasks.append(asyncio.ensure_future(link.run()))
    coord.start_leases()
    await asyncio.sleep(0.05)  # the leases arrive
    return limits, tasks, granted


def _two_models():
    return registry_from_dict({"models": [
        {"name": "m", "litellm_model": "openai/m", "api_base": "http://127.0.0.1:9/v1",
         "api_key_env": None, "concurrency": 5},
        {"name": "r", "litellm_model": "openai/r", "api_base": "http://127.0.0.1:9/v1",
         "api_key_env": None, "concurrency": 4, "rpm": 1000}]})


def test_leased_slots_hold_the_total_without_a_message_per_call(tmp_path):
    """A model without rpm/tpm: concurrency 5 over two workers is 3 + 2 slots, taken in each
    worker's loop (the coordinator grants none); a model with rpm stays with the coordinator."""
    reg = _two_models()

    async def main():
        coord = Coordinator(reg, tmp_path)
        limits, tasks, granted = await _leased(coord, 2)
        assert coord.leases("m") == {0: 3, 1: 2} and coord.leases("r") == {}
        lims = [lim.for_model(reg.get("m")) for lim in limits]
        active, peak = [0, 0], [0, 0]

        async def attempt(w):
            async with lims[w].slot():
                active[w] += 1
                peak[w] = max(peak[w], active[w])
                await asyncio.sleep(0.02)
                active[w] -= 1

        await asyncio.gather(*(attempt(i % 2) for i in range(20)))
        leased_grants = len(granted)
        async with limits[0].for_model(reg.get("r")).slot():  # rpm: through the coordinator
            pass
        for t in tasks:
            t.cancel()
        coord.close()
        return peak, leased_grants, len(granted)

    peak, leased_grants, all_grants = asyncio.run(main())
    assert peak == [3, 2]  # each worker its share: 5 in all, never more
    assert leased_grants == 0 and all_grants == 1


def test_a_429_in_one_worker_cools_every_worker_of_a_leased_model(tmp_path):
    reg = _two_models()

    async def main():
        coord = Coordinator(reg, tmp_path)
        limits, tasks, _ = await _leased(coord, 3)
        a = limits[0].for_model(reg.get("m"))
        b = limits[1].for_model(reg.get("m"))
        a.cool_down(0.3)  # worker 0 got a 429 with Retry-After: 0.3
        await asyncio.sleep(0.02)
        t0 = time.monotonic()

        async def wait(lim):
            async with lim.slot():
                return time.monotonic() - t0

        # worker 2 had not used the model yet when the cool-down came
        waited_b, waited_c = await asyncio.gather(
            wait(b), wait(limits[2].for_model(reg.get("m"))))
        for t in tasks:
            t.cancel()
        coord.close()
        return waited_b, waited_c

    waited_b, waited_c = asyncio.run(main())
    assert waited_b >= 0.25 and waited_c >= 0.25


def test_a_dead_workers_lease_goes_to_a_live_worker(tmp_path):
    reg = _two_models()

    async def main():
        coord = Coordinator(reg, tmp_path)
        limits, tasks, _ = await _leased(coord, 3)  # 5 slots: 2, 2, 1
        assert coord.leases("m") == {0: 2, 1: 2, 2: 1}
        lim = limits[2].for_model(reg.get("m"))
        coord.worker_gone(0)  # its 2 slots go to worker 2 (the fewest)
        await asyncio.sleep(0.05)
        held = []
        async with asyncio.timeout(2):
            for _ in range(3):
                held.append(await lim.slot().__aenter__())
        assert lim.sem.locked()  # 3 now, not more
        for t in tasks:
            t.cancel()
        coord.close()
        return coord.leases("m")

    assert asyncio.run(main()) == {1: 2, 2: 3}


def test_a_retired_worker_hands_its_slots_on_once_its_calls_end(tmp_path):
    """Coordinator.retire: a worker with no chunk left gives its leased slots to the busiest
    worker, through itself: the heir gets them only after the retiree's last call ended, so
    the model's concurrency is never exceeded."""
    reg = _two_models()

    async def main():
        coord = Coordinator(reg, tmp_path)
        limits, tasks, _ = await _leased(coord, 2)  # 5 slots: 3 + 2
        retiree, heir = (lim.for_model(reg.get("m")) for lim in limits)
        held = await retiree.slot().__aenter__()  # a call of the retiree still running
        assert coord.retire(0, heir=1) and coord.retired == {0}
        await asyncio.sleep(0.05)
        mine = [await heir.slot().__aenter__() for _ in range(2)]
        assert heir.sem.locked()  # not yet: the retiree's call holds one of its 3
        await held.__aexit__(None, None, None)
        async with asyncio.timeout(2):
            more = [await heir.slot().__aenter__() for _ in range(3)]
        assert heir.sem.locked() and retiree.sem.locked()  # 5 in the heir, none left here
        shares = coord.leases("m")
        coord.worker_gone(1)  # the heir dies: its slots go back to the (un)retired worker
        await asyncio.sleep(0.05)
        retired_after = set(coord.retired)
        async with asyncio.timeout(2):
            again = [await retiree.slot().__aenter__() for _ in range(5)]
        for t in tasks:
            t.cancel()
        coord.close()
        return shares, retired_after, len(mine) + len(more), len(again), coord.leases("m")

    shares, retired_after, heir_held, retiree_held, final = asyncio.run(main())
    assert shares == {0: 0, 1: 5} and heir_held == 5
    assert retired_after == set() and retiree_held == 5 and final == {0: 5}


def test_retire_without_leases_is_refused(tmp_path):
    reg = _registry(concurrency=1)  # below the worker count: not leased

    async def main():
        coord = Coordinator(reg, tmp_path)
        _, tasks, _ = await _leased(coord, 2)
        ok = coord.retire(0, heir=1)
        for t in tasks:
            t.cancel()
        coord.close()
        return ok, coord.retired

    assert asyncio.run(main()) == (False, set())
