"""Closed-loop figures (Methods 4.4), printed, not asserted.

    python benchmarks/bench_closedloop.py [--games 1000] [--llm-games 32] [--latency 0.5]

1. The reference tournament: hold, the three robots and six synthetic participants, every
   ordered pairing with self-play (10 x 10 = 100 pairings), ``--games`` games each from
   uniform initial conditions: wall time and games/s (target: 100,000 games under 60 s).
2. A closed-loop LLM match: ``llm:mock-cautious/hsn`` against ``robot-neutral`` in
   ``--llm-games`` games through the real provider path against the local fake server
   answering after ``--latency`` s: decisions/s against the bound concurrency / latency.

Everything is written into a temporary directory.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import tempfile
import time
from pathlib import Path

POLICIES = ("hold", "robot-aggressive", "robot-neutral", "robot-yielding", "proxy:H01-1",
            "proxy:H05-2", "proxy:H10-3", "proxy:H17-1", "proxy:H22-2", "proxy:H30-3")


def tournament(games: int, out: Path) -> None:
    from harness.closedloop.tournament import TournamentConfig, run_tournament
    from harness.policies import resolve
    from harness.report.closedloop import build_report, to_markdown

    cfg = TournamentConfig(policies=POLICIES, games=games)
    pols = [resolve(n) for n in POLICIES]
    t0 = time.perf_counter()
    g = asyncio.run(run_tournament(cfg, pols, out))
    wall = time.perf_counter() - t0
    print(f"tournament: {len(g):,} games ({len(cfg.pairings())} pairings x {games}) in "
          f"{wall:.1f} s = {len(g) / wall:,.0f} games/s (target: 100,000 games < 60 s)")
    rep = build_report("Reference tournament", "synthetic participants and rule-based robots",
                       {}, list(POLICIES), g.ped, g.veh, g.ped_score, g.veh_score, g.outcome)
    print(to_markdown(rep))


def llm_match(n_games: int, latency: float, tmp: Path) -> None:
    import yaml

    from harness.closedloop.matches import play_pairing
    from harness.norms.outcome_model import load_outcome_model
    from harness.openloop.accounting import LLMSetup
    from harness.openloop.session import make_predictor
    from harness.policies import PolicyContext, resolve
    from harness.prompts import load_registry as load_templates
    from harness.providers.client import ProviderClient
    from harness.providers.registry import load_registry
    from harness.testing.fake_server import FakeServer

    concurrency = 32
    with FakeServer(latency_s=latency) as srv:
        reg_path = tmp / "models.yaml"
        reg_path.write_text(yaml.safe_dump({"models": [{
            "name": "mock-cautious", "litellm_model": "openai/mock-cautious",
            "api_base": srv.base_url, "api_key_env": None,
            "params": {"temperature": 0.0, "max_tokens": 64},
            "prices": {"input": 0.0, "output": 0.0}, "concurrency": concurrency,
            "timeout_s": 30, "mock": True}]}))
        client = ProviderClient(load_registry(reg_path), cassette_dir=tmp / "cassettes",
                                record_mode="all", use_cache=False)
        setup = LLMSetup.for_model(load_templates(None), client, load_outcome_model())
        llm = resolve("llm:mock-cautious/hsn", PolicyContext(llm=setup))
        robot = resolve("robot-neutral")
        t0 = time.perf_counter()
        res = asyncio.run(play_pairing(llm, robot, n_games, conditions="paper",
                                       predictor=make_predictor(load_outcome_model())))
        wall = time.perf_counter() - t0
        client.close()
    calls = setup.stats.calls
    bound = concurrency / latency
    print(f"closed-loop LLM match: {n_games} games, {calls} decisions in {wall:.1f} s = "
          f"{calls / wall:.1f} decisions/s at {latency * 1000:.0f} ms latency, concurrency "
          f"{concurrency} (bound {bound:.0f}/s: {100 * calls / wall / bound:.0f} %; a game waits "
          f"for its slowest decision every 0.5 s of game time, so at most {n_games} decisions "
          "are in flight)")
    print(f"  mean score: LLM pedestrian {res.summary()['ped_score']:.1f}, robot vehicle "
          f"{res.summary()['veh_score']:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", type=int, default=1000)
    ap.add_argument("--llm-games", type=int, default=32)
    ap.add_argument("--latency", type=float, default=0.5)
    a = ap.parse_args()
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        os.environ["HARNESS_CACHE_DIR"] = str(tmp / "cache")
        tournament(a.games, tmp / "tournament")
        llm_match(a.llm_games, a.latency, tmp)


if __name__ == "__main__":
    main()
