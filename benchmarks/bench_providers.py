"""Benchmark of the provider layer against the local fake server (prints figures; not a test).

    python benchmarks/bench_providers.py [--quick]

1. throughput at 500 ms latency, concurrency 32 (bound: 32 / 0.5 s = 64 calls/s; target >= 90 %);
2. the harness's own CPU per call beyond litellm (request key + cassette write + cache +
   bookkeeping; litellm.acompletion stubbed out; target < 2 ms);
3. the ceiling at 20 ms latency, concurrency 64 (bound 3,200 calls/s), beside a bare
   httpx.AsyncClient on the same server;
4. cassette replay throughput (target >= 5,000 calls/s).

The fake server runs in a separate process so it does not share this process's GIL.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from harness.providers.cassette import Cassette  # noqa: E402
from harness.providers.client import ProviderClient, RetryPolicy, _litellm  # noqa: E402
from harness.providers.registry import registry_from_dict  # noqa: E402
from harness.types import RenderedPrompt  # noqa: E402

PROMPT = (
    "You are a game-theoretic decision-making agent in a 2D physical environment, playing the role "
    "of pedestrian. " + "Context. " * 300 + "\n"
    + "".join(
        f"Frame {i} | Time: {i * 0.05:.2f} | Pedestrian: [Position: {-4 + i * 0.07:.2f}, Speed: 1.50, "
        f"Distance to intersection: 4.00, Estimated time to intersection: 2.67] | Vehicle: [Position: "
        f"-12.00, Speed: 3.00, Distance to intersection: 12.00, Estimated time to intersection: 4.00]\n"
        for i in range(1, 20))
    + "Frame 20 (Current frame) | Time: 1.00 | Pedestrian: [Position: -2.60, Speed: 1.50, Distance "
      "to intersection: 2.60, Estimated time to intersection: 1.73] | Vehicle: [Position: -9.0, Speed: "
      "3.00, Distance to intersection: 9.0, Estimated time to intersection: 3.0]\n"
)  # about 1,100 tokens, like the paper's Base prompt with a full snapshot


def prompt(i: int, run: str) -> RenderedPrompt:
    return RenderedPrompt("base", "1", "t" * 64, ({"role": "user", "content": PROMPT + f"#{run}-{i}"},))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServerProcess:
    def __init__(self, latency_s: float) -> None:
        self.port = free_port()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "harness.providers.fake_server", "--port", str(self.port),
             "--latency", str(latency_s)],
            stdout=subprocess.PIPE, cwd=str(Path(__file__).resolve().parents[1]))
        self.proc.stdout.readline()  # "fake LLM server on ..."
        self.url = f"http://127.0.0.1:{self.port}/v1"

    def __enter__(self) -> ServerProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.proc.terminate()
        self.proc.wait(5)


def registry(url: str, concurrency: int):
    return registry_from_dict({"models": [{
        "name": "mock-constant", "litellm_model": "openai/mock-constant", "api_base": url,
        "api_key_env": None, "params": {"temperature": 0.0, "max_tokens": 16},
        "prices": {"input": 0.1, "output": 0.4}, "concurrency": concurrency, "timeout_s": 30}]})


async def run_client(client: ProviderClient, n: int, tag: str) -> tuple[float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    outs = await asyncio.gather(*(client.complete("mock-constant", prompt(i, tag), meta={"i": i})
                                  for i in range(n)))
    assert all(o.text for o in outs)
    return time.perf_counter() - t0, time.process_time() - c0


async def run_httpx(url: str, n: int, concurrency: int) -> tuple[float, float]:
    import httpx

    sem = asyncio.Semaphore(concurrency)
    limits = httpx.Limits(max_connections=concurrency, max_keepalive_connections=concurrency)
    async with httpx.AsyncClient(base_url=url, limits=limits, timeout=30) as http:
        async def one(i: int) -> None:
            async with sem:
                r = await http.post("/chat/completions", json={
                    "model": "mock-constant", "messages": prompt(i, "httpx").messages,
                    "temperature": 0.0, "max_tokens": 16})
                r.json()["choices"][0]["message"]["content"]

        t0, c0 = time.perf_counter(), time.process_time()
        await asyncio.gather(*(one(i) for i in range(n)))
        return time.perf_counter() - t0, time.process_time() - c0


def bench_throughput(tmp: Path, n: int) -> None:
    with ServerProcess(0.5) as srv:
        c = ProviderClient(registry(srv.url, 32), cassette_dir=tmp / "c1", cache_dir=tmp / "k1",
                           retry=RetryPolicy(max_attempts=1))
        asyncio.run(run_client(c, 32, "warm"))
        wall, cpu = asyncio.run(run_client(c, n, "tp"))
        c.close()
    rate = n / wall
    print(f"[1] 500 ms latency, concurrency 32, {n} calls: {rate:.1f} calls/s "
          f"= {100 * rate / 64:.1f} % of the 64 calls/s bound (target >= 90 %); "
          f"process CPU {1000 * cpu / n:.2f} ms/call")


def bench_overhead(tmp: Path, n: int) -> None:
    litellm = _litellm()
    canned = litellm.ModelResponse(
        id="x", model="mock-constant",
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
            asyncio.run(run_client(c, 50, "warm"))
            wall, cpu = asyncio.run(run_client(c, n, f"ov{fsync}"))
            c.close()
            print(f"[2] harness CPU per live call beyond litellm (key + cache write + cassette write"
                  f"{' + fsync' if fsync else ''} + retry/semaphore/bookkeeping): "
                  f"{1000 * cpu / n:.3f} ms CPU, {1000 * wall / n:.3f} ms wall (target < 2 ms)")
        c = ProviderClient(registry("http://127.0.0.1:9/v1", 64), cassette_dir=tmp / "onc",
                           use_cache=False, fsync=False)
        wall, cpu = asyncio.run(run_client(c, n, "nocache"))
        c.close()
        print(f"    same without the diskcache response cache: {1000 * cpu / n:.3f} ms CPU per call")
    finally:
        litellm.acompletion = real


def bench_ceiling(tmp: Path, n: int) -> None:
    with ServerProcess(0.02) as srv:
        c = ProviderClient(registry(srv.url, 64), cassette_dir=tmp / "c3", cache_dir=tmp / "k3",
                           retry=RetryPolicy(max_attempts=1), fsync=False)
        asyncio.run(run_client(c, 64, "warm"))
        wall, cpu = asyncio.run(run_client(c, n, "ceil"))
        c.close()
        asyncio.run(run_httpx(srv.url, 64, 64))
        hwall, hcpu = asyncio.run(run_httpx(srv.url, n, 64))
    print(f"[3] 20 ms latency, concurrency 64 (bound 3,200 calls/s), {n} calls:")
    print(f"    harness via litellm: {n / wall:7.1f} calls/s, client-process CPU {1000 * cpu / n:.2f} ms/call")
    print(f"    bare httpx.AsyncClient: {n / hwall:7.1f} calls/s, client-process CPU {1000 * hcpu / n:.2f} ms/call")


def bench_replay(tmp: Path, n: int) -> None:
    reg = registry("http://127.0.0.1:9/v1", 64)
    from harness.providers.cache import request_key

    spec = reg.get("mock-constant")
    path = tmp / "replay" / "mock-constant.jsonl"
    cas = Cassette(path, fsync=False)
    for i in range(n):
        p = prompt(i, "rp")
        key = request_key(spec.litellm_model, spec.api_base, [dict(m) for m in p.messages],
                          spec.params, p.template_hash)
        cas.append({"v": 1, "key": key, "model": spec.name, "template_hash": p.template_hash,
                    "messages": list(p.messages), "params": spec.params, "response": "1.0",
                    "reasoning": None, "usage": {"prompt_tokens": 1100, "completion_tokens": 2},
                    "cost_usd": 0.0001, "latency_s": 0.5, "meta": {"i": i}})
    cas.close()
    mb = path.stat().st_size / 1e6
    t0 = time.perf_counter()
    c = ProviderClient(reg, cassette_dir=tmp / "replay", offline=True)
    c.cassette("mock-constant")
    load = time.perf_counter() - t0
    wall, cpu = asyncio.run(run_client(c, n, "rp"))
    assert c.stats("mock-constant").cassette_hits == n
    print(f"[4] cassette replay, {n} calls ({mb:.1f} MB file, loaded once in {load:.2f} s): "
          f"{n / wall:,.0f} calls/s (target >= 5,000)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer calls")
    a = ap.parse_args()
    q = a.quick
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs; litellm {_litellm_version()}")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        bench_throughput(tmp, 320 if not q else 128)
        bench_overhead(tmp, 2000 if not q else 500)
        bench_ceiling(tmp, 2000 if not q else 500)
        bench_replay(tmp, 10000 if not q else 2000)


def _litellm_version() -> str:
    from importlib.metadata import version

    return version("litellm")


if __name__ == "__main__":
    main()
