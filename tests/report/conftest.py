"""Synthetic open-loop outputs for the report tests."""

from __future__ import annotations

import numpy as np
import pytest

from harness.types import DecisionRecord, KeyframeResult

CLASSES = ("acc", "con", "dec")


def make_run(n: int = 60, seed: int = 0):
    """Human + reference agents + two models: (results, decisions)."""
    rng = np.random.default_rng(seed)
    hum_c = rng.beta(0.5, 6, n)
    hum_f = rng.beta(2, 2, n)
    hum_cls = [CLASSES[i] for i in rng.integers(0, 3, n)]
    results: list[KeyframeResult] = []
    decisions: list[DecisionRecord] = []

    def add(agent, model, strategy, dc, df, shares=(1 / 3, 1 / 3, 1 / 3), viol=0.0):
        c = np.clip(hum_c + dc + rng.normal(0, 0.01, n), 0, 1)
        f = np.clip(hum_f + df + rng.normal(0, 0.01, n), 0, 1)
        for i in range(n):
            results.append(KeyframeResult(
                agent=agent, model=model, strategy=strategy, keyframe_id=f"k{i:03d}",
                game_id=f"g{i // 3}", frame=100 + i, role="ped" if i % 2 else "veh",
                kind=CLASSES[i % 3], collision_probability=float(c[i]),
                first_passage_probability=float(f[i])))
            if agent == "human":
                continue
            for j in range(2):
                decisions.append(DecisionRecord(
                    agent=agent, keyframe_id=f"k{i:03d}", decision_index=j, role="ped",
                    current_speed=1.5, target_speed=1.5, human_class=hum_cls[i],
                    agent_class=CLASSES[rng.choice(3, p=shares)],
                    violation="prose" if rng.random() < viol else None,
                    prompt_tokens=100 if model else 0, completion_tokens=3 if model else 0,
                    cost_usd=1e-4 if model else 0.0,
                    latency_s=float(rng.uniform(0.5, 2.0)) if model else 0.0,
                    source="cassette" if model else None))

    add("human", None, None, 0.0, 0.0)
    add("hold", None, None, 0.08, -0.02)
    add("robot-yielding", None, None, -0.03, -0.3)
    # m1: Base aggressive; RA safe but timid; HSN safe at human p̄F
    for s, dc, df in (("base", 0.06, 0.0), ("scot", 0.06, 0.01), ("ra", -0.04, -0.25),
                      ("hsn", -0.03, 0.0), ("a", 0.03, 0.0), ("v", 0.01, 0.0), ("p", 0.0, 0.0),
                      ("va", 0.0, 0.0), ("pa", -0.01, 0.0), ("pv", -0.02, 0.0)):
        add(f"m1/{s}", "m1", s, dc, df, shares=(0.2, 0.6, 0.2), viol=0.1)
    add("m2/base", "m2", "base", 0.02, 0.05, shares=(0.5, 0.4, 0.1))
    add("m2/hsn", "m2", "hsn", -0.01, 0.0)
    return results, decisions


@pytest.fixture(scope="session")
def run():
    return make_run()


@pytest.fixture(scope="session")
def board(run):
    from harness.report import build_leaderboard

    results, decisions = run
    info = {"data_name": "synthetic-population-v1", "synthetic": True, "data_hash": "abc123",
            "run_id": "run-7"}
    return build_leaderboard(results, decisions, run_info=info, n_resamples=2500, n_boot=200)


@pytest.fixture(scope="session")
def run_factory():
    """:func:`make_run` itself, for tests that change the synthetic run."""
    return make_run
