"""RL benchmark: environment steps/s with the outcome model in the reward, and the wall time
of a PPO training run (Supp. Note 7), extrapolated to 256,000 steps.

    python benchmarks/bench_rl.py [--env-steps 3000] [--updates 10] [--threads 1]

1. ``PedVehEnv`` steps/s, random actions, against the fallback opponent pool (robots and
   proxies): with the final-score reward (no outcome model), with the RL-HSN reward (the
   outcome model scores every step), and the same with an ``rl:`` agent as the opponent (an
   LSTM forward pass every frame: an upper bound for the students, which decide every 10).
2. ``train_agent`` for ``--updates`` PPO updates of 256 steps (RL-HSN, Table S8), started from
   a student with random weights (the shipped students are not needed: same cost), and the
   extrapolation to 1,000 updates = 256,000 steps (target: under 30 minutes per agent).

The machine's load average is printed beside every figure: on a shared 2-core machine the
numbers move with the other jobs.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


def _load() -> str:
    return "load average " + " ".join(f"{v:.1f}" for v in os.getloadavg())


def _student(d: Path) -> Path:
    from harness.policies.student_net import MinMaxScaler, make_student_net

    torch.manual_seed(0)
    d.mkdir(parents=True, exist_ok=True)
    net = make_student_net()
    np.savez_compressed(d / "weights.npz", **{k: v.detach().numpy().astype(np.float32)
                                              for k, v in net.state_dict().items()})
    lo = np.array([-33, 0, 0, 0, -33, 0, 0, 0, 0], np.float32)
    hi = np.array([5.3, 6, 33, 10, 5.3, 6, 33, 10, 20], np.float32)
    MinMaxScaler(lo, hi).save(d / "scaler.json")
    (d / "metadata.json").write_text(json.dumps({"name": "benchmark student (random)",
                                                 "synthetic": True}))
    return d


def _env_rate(env, steps: int) -> tuple[float, float]:
    """(steps per wall second, steps per CPU second of this process)."""
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(int(rng.integers(3)))
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0), steps / (time.process_time() - c0)


def _rates(label: str, r: tuple[float, float]) -> None:
    print(f"{label}: {r[0]:7.0f} steps/s wall ({1e3 / r[0]:.2f} ms/step), {r[1]:7.0f} "
          f"steps per CPU-second ({1e3 / r[1]:.2f} ms CPU/step); {_load()}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--env-steps", type=int, default=3000)
    ap.add_argument("--updates", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from harness.closedloop.env import PedVehEnv
    from harness.norms.outcome_model import load_outcome_model
    from harness.openloop.session import make_predictor
    from harness.policies import resolve_all
    from harness.rl.rewards import NormReward, coefficients
    from harness.rl.train import FALLBACK_OPPONENTS, TrainConfig, train_agent

    om = load_outcome_model()
    pred = make_predictor(om)
    pool = resolve_all(FALLBACK_OPPONENTS)
    hsn = NormReward("hsn", coefficients("hsn", om.entropy_threshold), v_mean=om.v_mean)
    print(f"torch {torch.__version__}, {args.threads} thread(s); {_load()}")
    _rates("env, final-score reward (no outcome model)", _env_rate(PedVehEnv(pool),
                                                                   args.env_steps))
    _rates("env, RL-HSN reward (outcome model every step)",
           _env_rate(PedVehEnv(pool, reward=hsn, predictor=pred, v_mean=om.v_mean),
                     args.env_steps))

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        student = _student(tmp / "student")
        cfg = TrainConfig(reward="hsn", steps=256 * args.updates, init=str(student),
                          opponents=list(FALLBACK_OPPONENTS),
                          entropy_threshold=om.entropy_threshold, outcome_model_hash=om.hash,
                          v_mean=om.v_mean, checkpoint_every=10**6, threads=args.threads)
        rows, cpu = [], []

        def on_update(row):
            rows.append(row)
            cpu.append(time.process_time())

        t0, c0 = time.perf_counter(), time.process_time()
        train_agent(cfg, tmp / "agent", on_update=on_update, log=lambda s: None)
        wall, cpu_all = time.perf_counter() - t0, time.process_time() - c0
        from harness.policies.rl import load_rl_agent

        opp = load_rl_agent(tmp / "agent", name="rl:bench")
        _rates("env, RL-HSN reward, an rl: agent as opponent (LSTM every frame)",
               _env_rate(PedVehEnv([opp], reward=hsn, predictor=pred, v_mean=om.v_mean),
                         args.env_steps))
    # the rows come at each rollout's end, before its PPO epochs: the differences between
    # consecutive rows are whole updates (rollout of 256 steps + 4 epochs)
    w = np.array([r["wall_s"] for r in rows])
    per_update = np.diff(w).mean() if len(w) > 1 else w[0]
    per_update_cpu = np.diff(cpu).mean() if len(cpu) > 1 else cpu_all
    print(f"train_agent: {args.updates} updates ({256 * args.updates} steps) in {wall:.1f} s "
          f"wall, {cpu_all:.1f} s CPU (set-up and export included); per update of 256 steps "
          f"+ 4 epochs: {per_update:.2f} s wall, {per_update_cpu:.2f} s CPU; {_load()}")
    for what, sec in (("wall", per_update), ("CPU (an idle core)", per_update_cpu)):
        full = sec * 1000
        print(f"extrapolated 256,000 steps (1,000 updates) by {what}: {full:.0f} s = "
              f"{full / 60:.1f} min (target < 30 min): {'met' if full < 1800 else 'NOT met'}")


if __name__ == "__main__":
    main()
