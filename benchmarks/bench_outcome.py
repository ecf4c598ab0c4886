"""Outcome-model benchmark: batched CPU inference throughput (windows/s) and training time.

    python benchmarks/bench_outcome.py [--threads 2] [--seconds 3] [--train-steps 30]

Prints windows per second per batch size (torch.inference_mode, float32, already standardised
windows and the full path from raw features), the best figure against the 15,000 windows/s
target, and the time of one training step (batch 256) with and without
``torch.use_deterministic_algorithms(True)``. Uses the shipped model when present, otherwise a
randomly initialised one (same cost). Figures depend on the load of the machine.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def _rate(fn, n: int, seconds: float) -> float:
    fn()
    t0, done = time.perf_counter(), 0
    while time.perf_counter() - t0 < seconds:
        fn()
        done += n
    return done / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--train-steps", type=int, default=20)
    ap.add_argument("--batches", default="256,512,1024,2048,4096,8192")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from harness.norms.outcome_model import OutcomeModel, OutcomeNet, load_outcome_model

    try:
        model = load_outcome_model()
        src = f"shipped model {model.hash[:12]}"
    except FileNotFoundError:
        from harness.norms.features import Scaler

        model = OutcomeModel(OutcomeNet(), Scaler(np.zeros(8, np.float32), np.ones(8, np.float32)))
        src = "random model (no shipped model)"
    print(f"torch {torch.__version__}, {args.threads} threads, {src}")
    rng = np.random.default_rng(0)
    total = 16384
    raw = rng.normal(size=(total, 20, 8)).astype(np.float32)
    best = (0.0, 0)
    for bs in (int(b) for b in args.batches.split(",")):
        r_full = _rate(lambda bs=bs: model.predict_windows(raw, batch_size=bs), total,
                       args.seconds)
        print(f"batch {bs:5d}: predict_windows {r_full:9.0f} windows/s")
        best = max(best, (r_full, bs))
    print(f"best: {best[0]:.0f} windows/s at batch {best[1]} (target 15,000): "
          f"{'met' if best[0] >= 15000 else 'NOT met'}")

    net = OutcomeNet()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    loss_fn = torch.nn.CrossEntropyLoss()
    x = torch.randn(256, 20, 8)
    y = torch.randint(0, 3, (256,))

    def step():
        opt.zero_grad()
        loss_fn(net(x), y).backward()
        opt.step()

    for det in (False, True):
        torch.use_deterministic_algorithms(det)
        step()
        t0 = time.perf_counter()
        for _ in range(args.train_steps):
            step()
        ms = (time.perf_counter() - t0) / args.train_steps * 1000
        print(f"training step (batch 256), deterministic={det}: {ms:.0f} ms "
              f"-> 25 epochs of 355k windows (thin 1) ~ {ms * 25 * 355000 / 256 / 6e4:.0f} min, "
              f"thin 8 ~ {ms * 25 * 48000 / 256 / 6e4:.1f} min")
    torch.use_deterministic_algorithms(False)


if __name__ == "__main__":
    main()
