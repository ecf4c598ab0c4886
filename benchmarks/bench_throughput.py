"""Throughput figures of issue 16, printed, not asserted (docs/benchmarks.md, "Throughput").

    python benchmarks/bench_throughput.py [--only workers|replay|first-run] [--profile]
        [--workdir DIR] [--live-keyframes 1024] [--replay-keyframes 6924] [--workers 2]
        [--rounds 1] [--case 500ms|20ms]

Every figure is one ``harness run`` command line (a subprocess, as a user runs it):

1. ``workers``: live runs against the local fake server (a separate process), one process
   (``--workers 1``) beside ``--workers N`` in the same benchmark run: at 500 ms latency and
   concurrency 32 (bound: 32 / 0.5 s = 64 calls/s; target >= 95 % of it) and at 20 ms latency
   and concurrency 64 (target >= 1.6x the single process's calls/s). Calls/s are the run's
   live calls over its play time (``summary.json``: ``calls / play_s``, from the start of
   play, once torch, the provider client and the workers are loaded), rounds interleaved;
   ``calls / wall_s`` (from the runner's start) is printed beside.
2. ``replay``: the full-size replay, one model (mock-assertive) x HSN on the default
   synthetic population's 6,924 keyframes x 4 decisions, every answer from a cassette (made
   once by a live run against the fake server with no latency, kept in ``--workdir``): wall
   time of the whole command with the default workers and with ``--workers 1`` (target
   < 30 s); with ``--profile`` also a cProfile top 10 of the one-process replay.
3. ``first-run``: ``harness run --models all --strategies hsn`` without keys, cold (empty
   HARNESS_DATA_DIR and HARNESS_CACHE_DIR: the population is generated, the shipped
   recorded-frame outputs and reference results read and checked; issue 33's target <= 30 s),
   the same command again (the complete run shows its stored reports; target < 5 s) and warm
   in a new run directory (the caches hit; target <= 5 s). On an AVX-512 machine,
   ``ONEDNN_MAX_CPU_ISA=AVX2`` measures what an AVX2-only CPU sees.

API keys are removed from the environment. The machine's load average is printed at the start
and the end (the figures are only as good as the machine is idle).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import pstats
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from harness.providers.cassette import cassette_path  # noqa: E402
from harness.testing.fake_server import ServerProcess  # noqa: E402

PORT = 18765  # the mock models' api_base in scenarios/models.yaml


def load() -> str:
    """The load average and a CPU-speed probe (ms of one fixed pure-Python loop, best of 3:
    this shared VM's speed varies by 20 % or more from hour to hour, load average or not)."""
    best = float("inf")
    for _ in range(3):
        t0 = time.process_time()
        x = 0
        for i in range(2_000_000):
            x += i & 7
        best = min(best, time.process_time() - t0)
    return " ".join(f"{x:.2f}" for x in os.getloadavg()) + f", CPU probe {1000 * best:.0f} ms"


def isa() -> str:
    """The vector instructions the CPU has and oneDNN may use (``ONEDNN_MAX_CPU_ISA=AVX2``
    measures an AVX-512 machine as an AVX2-only one sees it: the outcome LSTM is oneDNN's)."""
    try:
        flags = Path("/proc/cpuinfo").read_text().split("flags", 2)[1].split("\n", 1)[0].split()
    except (OSError, IndexError):
        flags = []
    have = "AVX-512" if "avx512f" in flags else "AVX2" if "avx2" in flags else "no AVX2"
    return f"CPU {have}, ONEDNN_MAX_CPU_ISA={os.environ.get('ONEDNN_MAX_CPU_ISA', 'unset')}"


LAST_CPU = {"s": 0.0}
CPU_PER_CALL: dict[int, list[float]] = {}  # ms of CPU (whole command, all processes) per call
OVER_WALL: dict[int, list[float]] = {}  # calls / wall_s of each run, beside calls / play_s


def harness(args: list[str], env: dict[str, str], *, prefix: list[str] | None = None
            ) -> float:
    """Run the CLI from the repository root; return its wall time (s). The CPU time of the
    command and its worker processes (user + system) is left in ``LAST_CPU["s"]``."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, *(prefix or []), "-m", "harness.cli", *args], env=env,
                       cwd=REPO, capture_output=True, text=True)
    wall = time.monotonic() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    LAST_CPU["s"] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if p.returncode != 0:
        print(p.stdout[-3000:], p.stderr[-3000:], sep="\n")
        raise SystemExit(f"harness {' '.join(args)} exited {p.returncode}")
    return wall


def environment(work: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    env.update(HARNESS_DATA_DIR=str(work / "data"), HARNESS_CACHE_DIR=str(work / "cache"),
               HARNESS_RUNS_DIR=str(work / "runs"), LITELLM_LOCAL_MODEL_COST_MAP="True",
               PYTHONUNBUFFERED="1", HARNESS_NO_DOTENV="1")
    return env


def ensure_data(env: dict[str, str], work: Path) -> None:
    """The default synthetic population, generated outside any timing."""
    if not (work / "data" / "synthetic-seed0").exists():
        harness(["data", "synth", "--out", str(work / "data" / "synthetic-seed0"), "--seed",
                 "0"], env)


def live_rate(env: dict[str, str], work: Path, tag: str, *, keyframes: int, concurrency: int,
              workers: int) -> tuple[float, int]:
    """One live run (mock-cautious x base, a fresh cassette, no cache): (calls/s, calls)."""
    run_dir = work / "runs" / tag
    shutil.rmtree(run_dir, ignore_errors=True)
    shutil.rmtree(work / f"cas-{tag}", ignore_errors=True)
    harness(["run", "--models", "mock-cautious", "--strategies", "base", "--keyframes",
             str(keyframes), "--references", "none", "--cassettes", str(work / f"cas-{tag}"),
             "--no-cache", "--concurrency", str(concurrency), "--workers", str(workers),
             "--quiet", "--run-dir", str(run_dir)], env)
    s = json.loads((run_dir / "summary.json").read_text())
    CPU_PER_CALL.setdefault(workers, []).append(1000 * LAST_CPU["s"] / max(s["calls"], 1))
    OVER_WALL.setdefault(workers, []).append(s["calls"] / s["wall_s"])
    return s["calls"] / s["play_s"], s["calls"]


def bench_workers(a, env: dict[str, str], work: Path) -> None:
    ensure_data(env, work)
    for latency, conc in ((0.5, 32), (0.02, 64)):
        if a.case and f"{latency * 1000:.0f}ms" != a.case:
            continue
        rates: dict[int, list[float]] = {1: [], a.workers: []}
        calls = 0
        with ServerProcess(PORT, latency, env=env, cwd=str(REPO)):
            live_rate(env, work, "warm", keyframes=16, concurrency=conc, workers=1)
            CPU_PER_CALL.clear()
            OVER_WALL.clear()
            for r in range(a.rounds):
                for w in rates:
                    rate, calls = live_rate(env, work, f"w{w}-{r}", keyframes=a.live_keyframes,
                                            concurrency=conc, workers=w)
                    rates[w].append(rate)
        one = max(rates[1])
        many = max(rates[a.workers])
        bound = conc / latency
        print(f"[1] live, {latency * 1000:.0f} ms latency, concurrency {conc} (bound "
              f"{bound:.0f} calls/s), {a.live_keyframes} keyframes = {calls} calls, best of "
              f"{a.rounds}:")
        print(f"    --workers 1: {one:6.1f} calls/s = {100 * one / bound:5.1f} % of the bound")
        print(f"    --workers {a.workers}: {many:6.1f} calls/s = {100 * many / bound:5.1f} % of "
              f"the bound = {many / one:.2f}x one process")
        print(f"    all rounds: {json.dumps({w: [round(x, 1) for x in v] for w, v in rates.items()})}"
              "; CPU per call, whole command with its workers (ms): "
              f"{json.dumps({w: [round(x, 1) for x in v] for w, v in CPU_PER_CALL.items()})}")
        print("    calls over wall_s (from the runner's start, with torch's import and the "
              f"workers' start): {json.dumps({w: [round(x, 1) for x in v] for w, v in OVER_WALL.items()})}")


def replay_cassette(env: dict[str, str], work: Path, keyframes: int) -> Path:
    cas = work / f"cas-replay-{keyframes}"
    if not cassette_path(cas, "mock-assertive").exists():
        with ServerProcess(PORT, 0.0, env=env, cwd=str(REPO)):
            t = harness(["run", "--models", "mock-assertive", "--strategies", "hsn",
                         "--keyframes", str(keyframes), "--references", "none", "--cassettes",
                         str(cas), "--record-mode", "all", "--no-cache", "--quiet",
                         "--run-dir", str(work / "runs" / f"record-{keyframes}")], env)
        print(f"    (cassette recorded live against the fake server in {t:.0f} s)")
    return cas


def bench_replay(a, env: dict[str, str], work: Path) -> None:
    ensure_data(env, work)
    n = str(a.replay_keyframes)
    cas = replay_cassette(env, work, a.replay_keyframes)
    common = ["run", "--models", "mock-assertive", "--strategies", "hsn", "--keyframes", n,
              "--references", "none", "--offline", "--cassettes", str(cas), "--quiet"]
    walls, cpus = {}, {}
    for w in (None, 1):
        run_dir = work / "runs" / f"replay-{w}"
        shutil.rmtree(run_dir, ignore_errors=True)
        walls[w] = harness([*common, *([] if w is None else ["--workers", str(w)]),
                            "--run-dir", str(run_dir)], env)
        cpus[w] = LAST_CPU["s"]
    s = json.loads((work / "runs" / "replay-None" / "summary.json").read_text())
    print(f"[2] full-size replay, mock-assertive x HSN, {n} keyframes, {s['calls']} decisions "
          f"from the cassette, whole command (target < 30 s): {walls[None]:.1f} s wall, "
          f"{cpus[None]:.1f} s CPU (default workers); {walls[1]:.1f} s wall, {cpus[1]:.1f} s "
          f"CPU (--workers 1)")
    if a.profile:
        prof = work / "replay.prof"
        run_dir = work / "runs" / "replay-prof"
        shutil.rmtree(run_dir, ignore_errors=True)
        t = harness([*common, "--workers", "1", "--run-dir", str(run_dir)], env,
                    prefix=["-m", "cProfile", "-o", str(prof)])
        for key in ("tottime", "cumulative"):
            out = io.StringIO()
            pstats.Stats(str(prof), stream=out).sort_stats(key).print_stats(10)
            print(f"    cProfile of the --workers 1 replay ({t:.1f} s under the profiler), top 10 "
                  f"by {key}:")
            for line in out.getvalue().splitlines():
                if line.strip()[:1].isdigit() or line.strip().startswith("ncalls"):
                    print("      " + line.rstrip()[:160])


def bench_first_run(a, env: dict[str, str], work: Path) -> None:
    cold = work / "first-run"
    shutil.rmtree(cold, ignore_errors=True)
    env = environment(cold)  # nothing generated, nothing cached
    args = ["run", "--models", "all", "--strategies", "hsn", "--quiet"]
    t_cold = harness([*args, "--run-dir", str(cold / "runs" / "cold")], env)
    c_cold = LAST_CPU["s"]
    t_same = harness([*args, "--run-dir", str(cold / "runs" / "cold")], env)
    c_same = LAST_CPU["s"]
    t_warm = harness([*args, "--run-dir", str(cold / "runs" / "warm")], env)
    print(f"[3] harness run --models all --strategies hsn, no keys: cold {t_cold:.1f} s wall "
          f"({c_cold:.1f} s CPU; target <= 30 s); the same command again (the complete run's "
          f"stored reports) {t_same:.1f} s wall ({c_same:.1f} s CPU; target < 5 s); a new run "
          f"directory on the warm caches {t_warm:.1f} s wall ({LAST_CPU['s']:.1f} s CPU; "
          "target <= 5 s)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--only", choices=["workers", "replay", "first-run"])
    ap.add_argument("--profile", action="store_true", help="cProfile top 10 of the replay")
    ap.add_argument("--workdir", type=Path, help="keep data and the replay cassette here")
    ap.add_argument("--live-keyframes", type=int, default=1024)
    ap.add_argument("--replay-keyframes", type=int, default=6924)
    ap.add_argument("--workers", type=int, default=2, help="the worker count beside 1")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--case", choices=["500ms", "20ms"], help="workers: one latency only")
    a = ap.parse_args()
    work = a.workdir or Path(tempfile.mkdtemp(prefix="bench-throughput-"))
    work.mkdir(parents=True, exist_ok=True)
    env = environment(work)
    from harness.openloop.loop import loop_name

    print(f"{time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} CPUs, load average {load()}, "
          f"event loop {loop_name()}, {isa()}")
    sections = {"workers": bench_workers, "replay": bench_replay, "first-run": bench_first_run}
    for name, fn in sections.items():
        if a.only in (None, name):
            fn(a, env, work)
    print(f"load average at the end: {load()}")


if __name__ == "__main__":
    main()
