"""Open-loop figures (issue: `harness run`), printed, not asserted.

    python benchmarks/bench_openloop.py [--keyframes 6924] [--live-keyframes 160] [--skip-fresh]

1. fresh ``harness run --models all --strategies hsn`` without keys: reference agents on the
   keyframes (cold: empty data/cache dirs, so the synthetic population is generated; warm:
   second invocation in a new run directory);
2. full-size replay: one model (mock-assertive) x HSN on the keyframes x 4 decisions, every
   answer from a cassette (first recorded against the local fake server with no latency),
   wall time and peak RSS of the replay;
3. live run against the local fake server with 500 ms latency and concurrency 32: decisions
   per second against the bound concurrency / latency = 64.

Everything runs in a temporary directory (HARNESS_DATA_DIR, HARNESS_CACHE_DIR,
HARNESS_RUNS_DIR), except that the fresh run's cold figure reuses nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from harness.providers.cassette import cassette_path, read_cassette  # noqa: E402
from harness.testing.fake_server import ServerProcess  # noqa: E402

PORT = 18765  # the mock models' api_base in scenarios/models.yaml


def harness(args: list[str], env: dict[str, str]) -> tuple[float, int, str]:
    """Run the CLI; return (wall s, peak RSS MiB of the child, stderr tail)."""
    t0 = time.monotonic()
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    p = subprocess.run([sys.executable, "-m", "harness.cli", *args], env=env, cwd=REPO,
                       capture_output=True, text=True)
    wall = time.monotonic() - t0
    rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    if p.returncode not in (0,):
        print(p.stdout[-3000:], p.stderr[-3000:], sep="\n")
        raise SystemExit(f"harness {' '.join(args)} exited {p.returncode}")
    return wall, max(rss, before) // 1024, p.stderr[-400:]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--keyframes", type=int, default=6924)
    ap.add_argument("--live-keyframes", type=int, default=160)
    ap.add_argument("--skip-fresh", action="store_true")
    ap.add_argument("--skip-replay", action="store_true")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-openloop-"))
    env = {k: v for k, v in os.environ.items() if not k.endswith("_API_KEY")}
    env.update(HARNESS_DATA_DIR=str(tmp / "data"), HARNESS_CACHE_DIR=str(tmp / "cache"),
               HARNESS_RUNS_DIR=str(tmp / "runs"), LITELLM_LOCAL_MODEL_COST_MAP="True",
               PYTHONUNBUFFERED="1")
    n = str(a.keyframes)
    figures: dict[str, object] = {"keyframes": a.keyframes}

    if not a.skip_fresh:
        wall, rss, _ = harness(["run", "--models", "all", "--strategies", "hsn", "--keyframes",
                                n, "--quiet"], env)
        figures["fresh_cold_s"] = round(wall, 1)
        figures["fresh_cold_peak_rss_mib"] = rss
        wall, rss, _ = harness(["run", "--models", "all", "--strategies", "hsn", "--keyframes",
                                n, "--quiet", "--run-dir", str(tmp / "runs" / "warm")], env)
        figures["fresh_warm_s"] = round(wall, 1)
        print(f"[1] fresh run, reference agents on {n} keyframes: cold {figures['fresh_cold_s']} s"
              f" (incl. generating the population), warm {figures['fresh_warm_s']} s,"
              f" peak RSS {rss} MiB")
    else:  # the live and replay runs need the default data: generate it outside the timing
        harness(["data", "synth", "--out", str(tmp / "data" / "synthetic-seed0"), "--seed", "0"],
                env)

    if not a.skip_replay:
        replay(a, tmp, env, n, figures)
    live(a, tmp, env, figures)
    print(json.dumps(figures))


def replay(a, tmp: Path, env, n: str, figures: dict) -> None:
    """[2] record one model x HSN against the fake server (no latency), then replay offline."""
    cas = tmp / "cassettes"
    with ServerProcess(PORT, 0.0, env=env, cwd=str(REPO)):
        t0 = time.monotonic()
        harness(["run", "--models", "mock-assertive", "--strategies", "hsn", "--keyframes", n,
                 "--references", "none", "--cassettes", str(cas), "--record-mode", "all",
                 "--no-cache", "--quiet", "--run-dir", str(tmp / "runs" / "record")], env)
        figures["record_s"] = round(time.monotonic() - t0, 1)
    lines = len(read_cassette(cassette_path(cas, "mock-assertive")))  # (a gzip cassette)
    wall, rss, _ = harness(["run", "--models", "mock-assertive", "--strategies", "hsn",
                            "--keyframes", n, "--references", "none", "--offline",
                            "--cassettes", str(cas), "--quiet",
                            "--run-dir", str(tmp / "runs" / "replay")], env)
    figures.update(replay_s=round(wall, 1), replay_peak_rss_mib=rss, cassette_exchanges=lines)
    summ = json.loads((tmp / "runs" / "replay" / "summary.json").read_text())
    figures["replay_decisions"] = summ["calls"]
    print(f"[2] full-size replay: {summ['calls']} decisions from a {lines}-exchange cassette in "
          f"{wall:.1f} s wall (whole command), peak RSS {rss} MiB (recording took "
          f"{figures['record_s']} s)")



def live(a, tmp: Path, env, figures: dict) -> None:
    """[3] live against 500 ms latency, concurrency 32."""
    with ServerProcess(PORT, 0.5, env=env, cwd=str(REPO)):
        wall, _, _ = harness(["run", "--models", "mock-cautious", "--strategies", "base",
                              "--keyframes", str(a.live_keyframes), "--references", "none",
                              "--cassettes", str(tmp / "cas-live"), "--no-cache",
                              "--concurrency", "32", "--quiet",
                              "--run-dir", str(tmp / "runs" / "live")], env)
    summ = json.loads((tmp / "runs" / "live" / "summary.json").read_text())
    rate = summ["calls"] / summ["wall_s"]
    figures.update(live_decisions=summ["calls"], live_play_s=round(summ["wall_s"], 1),
                   live_decisions_per_s=round(rate, 1), live_share_of_bound=round(rate / 64, 3))
    print(f"[3] live, 500 ms latency, concurrency 32: {summ['calls']} decisions in "
          f"{summ['wall_s']:.1f} s of play = {rate:.1f} decisions/s = {rate / 64:.0%} of the "
          f"64/s bound (command wall {wall:.1f} s)")


if __name__ == "__main__":
    main()
