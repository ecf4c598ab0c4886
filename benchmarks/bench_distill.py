"""Student benchmark: training time (100 epochs on 27,700 decisions) and batched inference in
the closed loop.

    python benchmarks/bench_distill.py [--threads 2] [--epochs 100] [--decisions 27700]
                                       [--games 2000] [--skip-train] [--data DIR]

Training: the Hum. decisions of the default synthetic population (or ``--data``), the first
``--decisions`` of them (27,700 = the 6,924 keyframes x 4 decisions of an LLM run), trained as
``harness distill train`` does (80 % of the games, batch 256, Adam, deterministic algorithms);
prints the wall time, CPU time and time per epoch (target: 100 epochs under 20 min).

Inference: ``StudentModel.predict`` windows/s per batch size, then ``--games`` closed-loop games
of two shipped students (``student:hum`` as the pedestrian, ``student:h1-6`` as the vehicle,
uniform initial conditions), counting three rates over the wall time of the whole loop: network
forward passes (windows/s), decisions on the 0.5-s query clock (every running slot every 10
frames, whether or not the controller could adopt a target: it runs the network only where it
can) and the controller's per-frame actions; in float32 (the default) and under the opt-in
bfloat16 autocast. Target: >= 50,000 decisions/s. Figures depend on the load of the machine:
the load average is printed. Run from the repository root with ``PYTHONPATH=.`` in a worktree
(otherwise the installed checkout is imported).
"""

from __future__ import annotations

import argparse
import os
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


def bench_train(args) -> None:
    from harness.data import load_dataset
    from harness.distill import dataset_from_data, train_student
    from harness.openloop.session import ensure_default_data

    path = args.data or ensure_default_data()
    ds = dataset_from_data(load_dataset(path, cache=True), "all")
    n = min(args.decisions, len(ds))
    sub = ds.take(np.arange(n))
    print(f"training: {n} decisions of {len(set(sub.game_id.tolist()))} games "
          f"({ds.meta['data_name']}, synthetic={ds.synthetic}), {args.epochs} epochs, "
          f"{args.threads} threads")
    times: list[float] = []
    t0 = time.perf_counter()
    c0 = time.process_time()
    last = [t0]

    def on_epoch(ep: int, total: int, loss: float) -> None:
        now = time.perf_counter()
        times.append(now - last[0])
        last[0] = now
        if ep % 10 == 9 or ep == total - 1:
            print(f"  epoch {ep + 1:3d}/{total}: loss {loss:.4f}, {np.mean(times[-10:]):.2f} s "
                  f"per epoch")

    model, res = train_student(sub, epochs=args.epochs, threads=args.threads, on_epoch=on_epoch)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    per100 = wall / args.epochs * 100
    print(f"trained {res.train_idx.size} decisions x {args.epochs} epochs in {wall:.0f} s wall "
          f"({cpu:.0f} s CPU, {os.getloadavg()[0]:.1f} load): {per100 / 60:.1f} min per 100 "
          f"epochs (target < 20 min): {'met' if per100 < 1200 else 'NOT met'}")
    print(f"held-out intent accuracy {res.heldout['accuracy']:.3f} "
          f"(majority {res.heldout['majority_accuracy']:.3f})")


def bench_infer(args) -> None:
    from harness.policies import resolve
    from harness.policies.student import StudentPolicy

    ped, veh = resolve("student:hum"), resolve("student:h1-6")
    assert isinstance(ped, StudentPolicy) and isinstance(veh, StudentPolicy)
    rng = np.random.default_rng(0)
    total = 8192
    w = np.empty((total, 20, 4))
    w[..., 0] = rng.uniform(-15, 2, (total, 1))
    w[..., 1] = rng.uniform(0, 3, (total, 1))
    w[..., 2] = rng.uniform(-30, 4, (total, 1))
    w[..., 3] = rng.uniform(0, 6, (total, 1))
    frames = np.broadcast_to(np.arange(20), (total, 20)) + rng.integers(0, 200, (total, 1))
    role = rng.random(total) < 0.5
    cur = np.where(role, w[:, -1, 3], w[:, -1, 1])
    m = ped.model
    for bf16 in (False, True):
        m.bfloat16 = bf16
        for bs in (256, 1024, 4096, 8192):
            r = _rate(lambda bs=bs: m.predict(w[:bs], frames[:bs], role[:bs], cur[:bs]), bs,
                      args.seconds)
            print(f"predict ({'bfloat16' if bf16 else 'float32'}), batch {bs:5d}: {r:9.0f} "
                  f"windows/s")
    m.bfloat16 = False

    for bf16 in (False, True):
        ped.model.bfloat16 = veh.model.bfloat16 = bf16
        _closed_loop(args.games, ped, veh, "bfloat16 autocast" if bf16 else "float32")
    ped.model.bfloat16 = veh.model.bfloat16 = False


def _closed_loop(n: int, ped, veh, label: str) -> None:
    from harness.game import random_conditions
    from harness.game.episode import Assignment, Episode, GameBatch

    c = random_conditions(np.random.default_rng(1), n)
    batch = GameBatch.from_initial(c["ped_x0"], c["veh_y0"], c["ped_v0"], c["veh_v0"])
    g = np.arange(n)
    calls = {"windows": 0}
    for pol in (ped, veh):
        orig = type(pol.model).predict.__get__(pol.model)

        def counted(*a, _orig=orig, **k):
            calls["windows"] += len(a[3])
            return _orig(*a, **k)

        pol.model.predict = counted  # count forward windows (instance attribute)
    ep = Episode(batch, [Assignment(ped, g, np.zeros(n, bool)),
                         Assignment(veh, g, np.ones(n, bool))])
    clock = actions = 0
    t0 = time.perf_counter()
    while True:
        running = int(ep.game.running.sum())
        if ep.step_no % 10 == 0:
            clock += 2 * running
        actions += 2 * running
        if ep.step_sync():
            break
    wall = time.perf_counter() - t0
    for pol in (ped, veh):
        del pol.model.predict
    res = ep.result()
    print(f"closed loop ({label}): {n} games of student:hum (ped) vs student:h1-6 (veh), "
          f"{res.steps} steps, {wall:.2f} s wall, {os.getloadavg()[0]:.1f} load")
    print(f"  network forward passes: {calls['windows'] / wall:9.0f} windows/s "
          f"({calls['windows']} windows)")
    print(f"  decisions on the 0.5-s clock: {clock / wall:9.0f} decisions/s ({clock}; target "
          f"50,000: {'met' if clock / wall >= 50000 else 'NOT met'})")
    print(f"  controller actions at 20 Hz: {actions / wall:9.0f} actions/s ({actions}; "
          f"{'meets' if actions / wall >= 50000 else 'below'} 50,000)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument("--decisions", type=int, default=27700)
    ap.add_argument("--games", type=int, default=2000)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--data", default=None)
    ap.add_argument("--skip-train", action="store_true")
    ap.add_argument("--skip-infer", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} threads, load {os.getloadavg()[0]:.1f}")
    if not args.skip_infer:
        bench_infer(args)
    if not args.skip_train:
        bench_train(args)


if __name__ == "__main__":
    main()
