"""Money that never lies (issue 31): the estimate against the bill, the paper plan's dry run,
and how fast a hanging chat endpoint is refused. Prints figures; not a test.

    python benchmarks/bench_money.py [--keyframes 24] [--skip-paper] [--skip-stall]

1. **Estimate vs bill**, mock-assertive served live by the fake server (loopback, priced
   $10 / $20 per 1M tokens in / out, the server counting prompt tokens with litellm's counter),
   the demo data, strategies base and hsn: for each case the dry run's live calls and USD
   (its upper end), then the calls the run made (server requests) and what it spent (the run
   directory's spend records), and whether made <= estimate <= 1.1 x made + 2 holds. Cases:
   a fresh run, a half-done run (the first half played), after a budget stop (--max-cost
   0.05), with a cassette recorded through another endpoint (another port), with a foreign
   cassette (another litellm model's answers under this model's name).
2. **The paper plan's dry run**, ``harness run --models all --strategies paper --dry-run``
   with no key set, in a fresh process (wall time; the default population must exist: the
   first run generates it).
3. **A hanging chat endpoint** (``GET /models`` answers, chat never does), timeout_s 10 and
   5, concurrency 32: seconds until ``harness run`` ends, exit code, and the refusal line.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import harness  # noqa: E402
from harness.openloop.accounting import spent_in_run  # noqa: E402
from harness.testing.fake_server import FakeServer  # noqa: E402

DEMO = REPO / "cassettes" / "demo"


def registry(d: Path, url: str, name: str, *, litellm_model: str = "openai/mock-assertive",
             timeout_s: float = 10, concurrency: int = 8) -> Path:
    from harness.testing.registry import write_registry

    return write_registry(d / name, url, litellm_model=litellm_model, prices=(10.0, 20.0),
                          concurrency=concurrency, timeout_s=timeout_s, mock=False)


def counter():
    from harness.providers.lite import litellm_module

    count = litellm_module().token_counter
    return lambda model, messages: count(model="openai/mock-assertive", messages=messages)


def options(d: Path, reg: Path, **kw):
    return dict(models="mock-assertive", strategies="base,hsn", references="none",
                data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv", registry=reg,
                cassettes=d / "cas", run_dir=d / "run", use_cache=False, workers=1,
                quiet=True) | kw


def bill(srv, kw):
    est = harness.plan(**kw).estimate()
    live, usd = sum(e.live_calls for e in est), sum(e.cost_usd[1] for e in est)
    r0, s0 = srv.stats.requests, spent_in_run(kw["run_dir"])
    harness.run(**kw)
    return live, usd, srv.stats.requests - r0, spent_in_run(kw["run_dir"]) - s0


def estimate_vs_bill(n: int) -> list[tuple]:
    rows = []
    with tempfile.TemporaryDirectory() as t:
        d = Path(t)
        os.environ["HARNESS_CACHE_DIR"] = str(d / "cache")
        with FakeServer(token_counter=counter()) as srv:
            reg = registry(d, srv.base_url, "m.yaml")
            rows.append(("fresh", *bill(srv, options(d / "a", reg, keyframes=n))))
            kw = options(d / "b", reg, keyframes=n)
            harness.run(**(kw | {"keyframes": n // 2}))
            rows.append(("half-done", *bill(srv, kw)))
            kw = options(d / "c", reg, keyframes=n)
            harness.run(**kw, max_cost=0.05)
            rows.append(("after a budget stop", *bill(srv, kw)))
        with FakeServer(token_counter=counter()) as other:
            harness.run(**options(d / "e", registry(d, other.base_url, "o.yaml"), keyframes=n))
            harness.run(**options(d / "f", registry(d, other.base_url, "f.yaml",
                                                    litellm_model="openai/mock-cautious"),
                                  keyframes=n))
        with FakeServer(token_counter=counter()) as srv:
            reg = registry(d, srv.base_url, "m2.yaml")
            rows.append(("cassette from another endpoint",
                         *bill(srv, options(d / "e", reg, keyframes=n, run_dir=d / "e2"))))
            (d / "g" / "cas").mkdir(parents=True)
            shutil.copy(d / "f" / "cas" / "mock-assertive.jsonl.gz", d / "g" / "cas")
            rows.append(("foreign cassette", *bill(srv, options(d / "g", reg, keyframes=n))))
    return rows


def paper_dry_run() -> tuple[float, str]:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    env.pop("HARNESS_CACHE_DIR", None)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "harness.cli", "run", "--models", "all",
                        "--strategies", "paper", "--dry-run"], env=env, cwd=tempfile.gettempdir(),
                       capture_output=True, text=True)
    dt = time.perf_counter() - t0
    last = next((ln for ln in p.stdout.splitlines() if "calls planned" in ln), p.stderr[-300:])
    return dt, last


def stall(timeout_s: float) -> tuple[float, int, str]:
    with tempfile.TemporaryDirectory() as t, FakeServer(hang_chat=True) as srv:
        d = Path(t)
        reg = registry(d, srv.base_url, "h.yaml", timeout_s=timeout_s, concurrency=32)
        env = dict(os.environ, HARNESS_CACHE_DIR=str(d / "cache"))
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "harness.cli", "run", "--models",
                            "mock-assertive", "--strategies", "base", "--references", "none",
                            "--data", str(DEMO / "data"), "--keyframes-file",
                            str(DEMO / "keyframes.csv"), "--registry", str(reg), "--cassettes",
                            str(d / "cas"), "--run-dir", str(d / "run"), "--no-cache",
                            "--workers", "1", "--quiet"], env=env, cwd=t,
                           capture_output=True, text=True)
        dt = time.perf_counter() - t0
    line = next((ln for ln in p.stderr.splitlines() if "failed" in ln), p.stderr[-200:])
    return dt, p.returncode, line


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--keyframes", type=int, default=24)
    ap.add_argument("--skip-paper", action="store_true")
    ap.add_argument("--skip-stall", action="store_true")
    a = ap.parse_args()
    print(f"estimate vs bill ({a.keyframes} keyframes x base,hsn; made <= est <= 1.1 made + 2)")
    print(f"{'case':32} {'est calls':>9} {'made':>5} {'est USD':>8} {'spent':>8}  holds")
    for case, live, usd, made, spent in estimate_vs_bill(a.keyframes):
        ok = made <= live <= 1.1 * made + 2 and spent <= usd <= 1.1 * spent + 2
        print(f"{case:32} {live:9,} {made:5,} {usd:8.4f} {spent:8.4f}  {'yes' if ok else 'NO'}")
    if not a.skip_paper:
        dt, line = paper_dry_run()
        print(f"\npaper plan dry run, no keys: {dt:.1f} s\n  {line}")
    if not a.skip_stall:
        for ts in (10, 5):
            dt, rc, line = stall(ts)
            print(f"\nhanging chat endpoint, timeout_s {ts:g}, concurrency 32: {dt:.1f} s, "
                  f"exit {rc}\n  {line}")


if __name__ == "__main__":
    main()
