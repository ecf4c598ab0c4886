"""Benchmark of the provider layer against the local fake server (prints figures; not a test).

    python benchmarks/bench_providers.py [--quick] [--profile] [--loop asyncio|uvloop|both]

1. throughput at 500 ms latency, concurrency 32 (bound: 32 / 0.5 s = 64 calls/s);
2. the harness's own CPU per call beyond litellm (request key, secrets scrub, cassette write
   (gzip), cache, retry loop; litellm.acompletion stubbed out; target < 2 ms);
3. issue 16: CPU per call at 20 ms latency, concurrency 64, 600 calls, ~6 KB prompts, of a bare
   httpx.AsyncClient, the openai SDK, litellm.acompletion as shipped and in the harness's lean
   mode (harness/providers/lite.py), and the whole ProviderClient; rounds interleaved, median;
4. cassette replay throughput (target >= 5,000 calls/s);
5. with --profile: cProfile of litellm.acompletion (lean off, then on), top entries.

``--loop uvloop`` runs every section on uvloop's event loop (``pip install uvloop``), ``both``
runs the chosen sections once on each, asyncio first.

The fake server runs in a separate process so it does not share this process's GIL; CPU is
this (client) process's ``time.process_time()``.
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import io
import os
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from harness.providers.cache import request_key  # noqa: E402
from harness.providers.cassette import Cassette, cassette_path  # noqa: E402
from harness.providers.client import ProviderClient  # noqa: E402
from harness.providers.lite import disable_lean_mode, enable_lean_mode, litellm_module  # noqa: E402
from harness.providers.registry import registry_from_dict  # noqa: E402
from harness.providers.retry import RetryPolicy  # noqa: E402
from harness.testing.fake_server import ServerProcess  # noqa: E402
from harness.types import RenderedPrompt  # noqa: E402

PROMPT = (
    "You are a game-theoretic decision-making agent in a 2D physical environment, playing the role "
    "of pedestrian. " + "Context. " * 100 + "\n"
    + "".join(
        f"Frame {i} | Time: {i * 0.05:.2f} | Pedestrian: [Position: {-4 + i * 0.07:.2f}, Speed: 1.50, "
        f"Distance to intersection: 4.00, Estimated time to intersection: 2.67] | Vehicle: [Position: "
        f"-12.00, Speed: 3.00, Distance to intersection: 12.00, Estimated time to intersection: 4.00]\n"
        for i in range(1, 20))
    + "Frame 20 (Current frame) | Time: 1.00 | Pedestrian: [Position: -2.60, Speed: 1.50, Distance "
      "to intersection: 2.60, Estimated time to intersection: 1.73] | Vehicle: [Position: -9.0, Speed: "
      "3.00, Distance to intersection: 9.0, Estimated time to intersection: 3.0]\n"
)  # about 6.6 KB (1,650 tokens), like the paper's Base prompt with a full snapshot
MODEL = "mock-constant"
LOOP = {"run": asyncio.run, "name": "asyncio"}


def arun(coro):
    """Run ``coro`` on a new event loop of the chosen kind (``--loop``)."""
    return LOOP["run"](coro)


def prompt(i: int, run: str) -> RenderedPrompt:
    return RenderedPrompt("base", "1", "t" * 64, ({"role": "user", "content": PROMPT + f"#{run}-{i}"},))


def registry(url: str, concurrency: int):
    return registry_from_dict({"models": [{
        "name": MODEL, "litellm_model": f"openai/{MODEL}", "api_base": url,
        "api_key_env": None, "params": {"temperature": 0.0, "max_tokens": 16},
        "prices": {"input": 0.1, "output": 0.4}, "concurrency": concurrency, "timeout_s": 30}]})


async def timed(coros) -> tuple[float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    await asyncio.gather(*coros)
    return time.perf_counter() - t0, time.process_time() - c0


async def run_client(client: ProviderClient, n: int, tag: str) -> tuple[float, float]:
    async def one(i: int) -> None:
        out = await client.complete(MODEL, prompt(i, tag), meta={"i": i})
        assert out.text

    return await timed(one(i) for i in range(n))


async def run_httpx(url: str, n: int, concurrency: int, tag: str) -> tuple[float, float]:
    import httpx

    sem = asyncio.Semaphore(concurrency)
    limits = httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency)
    async with httpx.AsyncClient(base_url=url, limits=limits, timeout=30) as http:
        async def one(i: int) -> None:
            async with sem:
                r = await http.post("/chat/completions", json={
                    "model": MODEL, "messages": list(prompt(i, tag).messages),
                    "temperature": 0.0, "max_tokens": 16})
                assert r.json()["choices"][0]["message"]["content"]

        return await timed(one(i) for i in range(n))


async def run_openai(url: str, n: int, concurrency: int, tag: str) -> tuple[float, float]:
    import openai

    sem = asyncio.Semaphore(concurrency)
    client = openai.AsyncOpenAI(base_url=url, api_key="x", max_retries=0, timeout=30)
    try:
        async def one(i: int) -> None:
            async with sem:
                r = await client.chat.completions.create(
                    model=MODEL, messages=list(prompt(i, tag).messages), temperature=0.0, max_tokens=16)
                assert r.choices[0].message.content

        return await timed(one(i) for i in range(n))
    finally:
        await client.close()


async def run_litellm(url: str, n: int, concurrency: int, tag: str) -> tuple[float, float]:
    litellm = litellm_module()
    sem = asyncio.Semaphore(concurrency)

    async def one(i: int) -> None:
        async with sem:
            r = await litellm.acompletion(
                model=f"openai/{MODEL}", api_base=url, api_key="x", messages=list(prompt(i, tag).messages),
                temperature=0.0, max_tokens=16, timeout=30, max_retries=0, num_retries=0)
            assert r.choices[0].message.content

    return await timed(one(i) for i in range(n))


def bench_throughput(tmp: Path, n: int) -> None:
    with ServerProcess(0, 0.5, cwd=str(REPO)) as srv:
        c = ProviderClient(registry(srv.url, 32), cassette_dir=tmp / "c1", cache_dir=tmp / "k1",
                           retry=RetryPolicy(max_attempts=1))
        arun(run_client(c, 32, "warm"))
        wall, cpu = arun(run_client(c, n, "tp"))
        c.close()
    rate = n / wall
    print(f"[1] 500 ms latency, concurrency 32, {n} calls: {rate:.1f} calls/s "
          f"= {100 * rate / 64:.1f} % of the 64 calls/s bound; process CPU {1000 * cpu / n:.2f} ms/call")


def bench_overhead(tmp: Path, n: int) -> None:
    litellm = litellm_module()
    canned = litellm.ModelResponse(
        id="x", model=MODEL,
        choices=[{"index": 0, "message": {"role": "assistant", "content": "1.0"}, "finish_reason": "stop"}],
        usage={"prompt_tokens": 1100, "completion_tokens": 2, "total_tokens": 1102})

    async def stub(**kw):
        return canned

    real = litellm.acompletion
    litellm.acompletion = stub
    try:
        for fsync in (False, True):
            c = ProviderClient(registry("http://127.0.0.1:9/v1", 64), cassette_dir=tmp / f"o{fsync}",
                               cache_dir=tmp / f"ok{fsync}", fsync=fsync)
            arun(run_client(c, 50, "warm"))
            wall, cpu = arun(run_client(c, n, f"ov{fsync}"))
            c.close()
            print(f"[2] harness CPU per live call beyond litellm (key + scrub + cache write + gzip "
                  f"cassette write{' + fsync' if fsync else ''} + retry loop): "
                  f"{1000 * cpu / n:.3f} ms CPU, {1000 * wall / n:.3f} ms wall (target < 2 ms)")
        c = ProviderClient(registry("http://127.0.0.1:9/v1", 64), cassette_dir=tmp / "onc",
                           use_cache=False, fsync=False)
        wall, cpu = arun(run_client(c, n, "nocache"))
        c.close()
        print(f"    same without the diskcache response cache: {1000 * cpu / n:.3f} ms CPU per call")
    finally:
        litellm.acompletion = real


def bench_clients(tmp: Path, n: int, rounds: int) -> None:
    """Issue 16: bare httpx, openai SDK, litellm (shipped, lean) and the ProviderClient."""
    conc = 64
    results: dict[str, list[tuple[float, float]]] = {}
    with ServerProcess(0, 0.02, cwd=str(REPO)) as srv:
        def client_run(tag: str) -> tuple[float, float]:
            c = ProviderClient(registry(srv.url, conc), cassette_dir=tmp / f"c3{tag}",
                               cache_dir=tmp / f"k3{tag}", retry=RetryPolicy(max_attempts=1), fsync=False)
            try:
                return arun(run_client(c, n, tag))
            finally:
                c.close()

        paths = {
            "bare httpx.AsyncClient": lambda tag: arun(run_httpx(srv.url, n, conc, tag)),
            "openai SDK (AsyncOpenAI)": lambda tag: arun(run_openai(srv.url, n, conc, tag)),
            "litellm.acompletion, as shipped": lambda tag: arun(run_litellm(srv.url, n, conc, tag)),
            "litellm.acompletion, lean mode": lambda tag: arun(run_litellm(srv.url, n, conc, tag)),
            "ProviderClient (lean litellm)": client_run,
        }
        for name, fn in paths.items():  # warm every path once (imports, pools, price map)
            (disable_lean_mode if "shipped" in name else enable_lean_mode)()
            fn(f"warm{name[:5]}")
        for r in range(rounds):
            for name, fn in paths.items():
                (disable_lean_mode if "shipped" in name else enable_lean_mode)()
                results.setdefault(name, []).append(fn(f"r{r}{name[:5]}"))
        enable_lean_mode()
    print(f"[3] 20 ms latency, concurrency 64, {n} calls, ~{len(PROMPT) / 1000:.1f} KB prompts, "
          f"median of {rounds} interleaved rounds (client-process CPU):")
    for name, rs in results.items():
        wall = statistics.median(w for w, _ in rs)
        cpu = statistics.median(c for _, c in rs)
        print(f"    {name:<34} {n / wall:7.1f} calls/s   {1000 * cpu / n:6.2f} ms CPU/call")


def bench_replay(tmp: Path, n: int) -> None:
    reg = registry("http://127.0.0.1:9/v1", 64)
    spec = reg.get(MODEL)
    path = cassette_path(tmp / "replay", MODEL)
    cas = Cassette(path, fsync=False)
    for i in range(n):
        p = prompt(i, "rp")
        key = request_key(spec.litellm_model, spec.api_base, [dict(m) for m in p.messages],
                          spec.params, p.template_hash)
        cas.append({"v": 2, "key": key, "model": spec.name, "template_hash": p.template_hash,
                    "messages": list(p.messages), "params": spec.params, "response": "1.0",
                    "reasoning": None, "usage": {"prompt_tokens": 1100, "completion_tokens": 2},
                    "cost_usd": 0.0001, "latency_s": 0.5, "meta": {"i": i}})
    cas.close()
    mb = path.stat().st_size / 1e6
    t0 = time.perf_counter()
    c = ProviderClient(reg, cassette_dir=tmp / "replay", offline=True)
    c.cassette(MODEL)
    load = time.perf_counter() - t0
    wall, _ = arun(run_client(c, n, "rp"))
    print(f"[4] cassette replay, {n} calls ({mb:.2f} MB gzip file, loaded once in {load:.2f} s): "
          f"{n / wall:,.0f} calls/s (target >= 5,000)")


def bench_profile(n: int) -> None:
    with ServerProcess(0, 0.02, cwd=str(REPO)) as srv:
        for lean in (False, True):
            (enable_lean_mode if lean else disable_lean_mode)()
            arun(run_litellm(srv.url, 64, 64, f"pw{lean}"))
            pr = cProfile.Profile()
            pr.enable()
            arun(run_litellm(srv.url, n, 64, f"pp{lean}"))
            pr.disable()
            out = io.StringIO()
            st = pstats.Stats(pr, stream=out)
            st.sort_stats("cumulative").print_stats(r"litellm|openai/_base|httpx/_client", 18)
            print(f"[5] cProfile of litellm.acompletion, lean mode {'on' if lean else 'off'}, {n} calls "
                  f"(cumulative s under the profiler):")
            for line in out.getvalue().splitlines():
                if line.strip()[:1].isdigit():
                    print("    " + line.strip()[:150])
        enable_lean_mode()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer calls")
    ap.add_argument("--profile", action="store_true", help="also profile litellm's path")
    ap.add_argument("--only", choices=["1", "2", "3", "4", "5"], help="one section")
    ap.add_argument("--loop", choices=["asyncio", "uvloop", "both"], default="asyncio")
    a = ap.parse_args()
    q = a.quick
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs; litellm {_version('litellm')}, "
          f"openai {_version('openai')}, httpx {_version('httpx')}")
    loops = ["asyncio", "uvloop"] if a.loop == "both" else [a.loop]
    for name in loops:
        if name == "uvloop":
            import uvloop

            LOOP.update(run=uvloop.run, name=f"uvloop {_version('uvloop')}")
        else:
            LOOP.update(run=asyncio.run, name="asyncio")
        print(f"--- event loop: {LOOP['name']}")
        sections_run(a, q)


def sections_run(a, q: bool) -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        sections = {
            "1": lambda: bench_throughput(tmp, 320 if not q else 128),
            "2": lambda: bench_overhead(tmp, 2000 if not q else 500),
            "3": lambda: bench_clients(tmp, 600, 5 if not q else 1),
            "4": lambda: bench_replay(tmp, 10000 if not q else 2000),
            "5": lambda: bench_profile(600),
        }
        for k, fn in sections.items():
            if (a.only is None and (k != "5" or a.profile)) or a.only == k:
                fn()


def _version(pkg: str) -> str:
    from importlib.metadata import version

    return version(pkg)


if __name__ == "__main__":
    main()
