"""A toy population of games with random (Markov) key-press policies, for tests, benchmarks
and development before a real or synthetic data set is available. Not a human proxy."""

from __future__ import annotations

import numpy as np

from harness.game import ACC, DEC, HOLD, BatchGame, factorial_conditions


def toy_dataset(n: int = 200, seed: int = 0, switch: float = 0.08, max_frames: int = 600):
    """``n`` games from the nine factorial conditions, each player pressing keys at random.

    Each player has a per-game bias towards accelerating or decelerating; every frame it
    switches its key (acc / hold / dec) with probability ``switch``.

    Returns:
        :class:`harness.data.Dataset` (``name="toy"``, ``synthetic=True``).
    """
    from harness.data.dataset import Dataset

    rng = np.random.default_rng(seed)
    conds = factorial_conditions()
    ci = rng.integers(0, len(conds), n)
    px0 = np.array([conds[i].ped_x0 for i in ci])
    vy0 = np.array([conds[i].veh_y0 for i in ci])
    pv0 = np.array([conds[i].ped_v0 for i in ci])
    vv0 = np.array([conds[i].veh_v0 for i in ci])
    g = BatchGame(px0, vy0, pv0, vv0)
    bias = rng.dirichlet([2.0, 2.0, 1.0], size=(2, n))  # (role, game, [acc, hold, dec])
    cur = np.zeros((2, n), np.int64)
    acts: list[np.ndarray] = []
    codes = np.array([ACC, HOLD, DEC])
    for _ in range(max_frames):
        if g.done:
            break
        sw = rng.random((2, n)) < switch
        u = rng.random((2, n))[..., None]
        new = (u > np.cumsum(bias, axis=-1)).sum(-1)
        cur = np.where(sw, np.minimum(new, 2), cur)
        a = codes[cur]
        acts.append(a)
        g.step(a[0], a[1])
    tf = np.where(g.terminal_frame < 0, len(acts), g.terminal_frame)
    lens = tf + 1
    offsets = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
    acts.append(np.zeros((2, n), np.int64))
    A = np.stack(acts, axis=-1)  # (2, n, T+1)
    rows = np.repeat(np.arange(n), lens)
    cols = np.arange(offsets[-1]) - np.repeat(offsets[:-1], lens)
    pa = A[0][rows, cols].astype(np.int8)
    va = A[1][rows, cols].astype(np.int8)
    term = offsets[1:] - 1
    pa[term] = HOLD
    va[term] = HOLD
    meta = {"position_condition": np.array([conds[i].position_condition for i in ci], object),
            "speed_condition": np.array([conds[i].speed_condition for i in ci], object)}
    return Dataset(game_id=np.array([f"toy{seed}-{i:05d}" for i in range(n)]), ped_x0=px0,
                   veh_y0=vy0, ped_v0=pv0, veh_v0=vv0, offsets=offsets, ped_action=pa,
                   veh_action=va, meta=meta, name="toy", synthetic=True)
