"""Small in-memory data for open-loop tests (no files, no trained model)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from harness.data.dataset import Dataset
from harness.game import BatchGame, factorial_conditions

REPO = Path(__file__).resolve().parents[2]
#: The shipped demo: data, keyframes (cassettes/record_demo.sh).
DEMO = REPO / "cassettes" / "demo"
#: Skip a module when the demo is not recorded.
NEEDS_DEMO = pytest.mark.skipif(not (DEMO / "keyframes.csv").exists(), reason="no demo data")


def run_records(run_dir: Path) -> list[list[dict]]:
    """A run directory's results and decisions, order- and chunk-free (what a run computed)."""
    out = []
    for name, key in (("results.jsonl", ("agent", "keyframe_id")),
                      ("decisions.jsonl", ("agent", "keyframe_id", "decision_index"))):
        rows = [json.loads(x) for x in (run_dir / name).read_text().splitlines()]
        for r in rows:
            r.pop("chunk")
        out.append(sorted(rows, key=lambda r, key=key: tuple(r[k] for k in key)))
    return out


def live_registry(tmp_path: Path, url: str, concurrency: int, *,
                  input_price: float = 0.0) -> Path:
    """A registry file with mock-assertive served live by the fake server at ``url``."""
    p = tmp_path / "models.yaml"
    p.write_text(f"""models:
  - name: mock-assertive
    litellm_model: openai/mock-assertive
    api_base: {url}
    api_key_env: null
    params: {{temperature: 0.0, max_tokens: 64}}
    prices: {{input: {input_price}, output: 0.0}}
    concurrency: {concurrency}
    timeout_s: 10
    mock: true
""")
    return p


def make_dataset(n: int = 36, seed: int = 0) -> Dataset:
    """Random-burst games from the nine factorial conditions, cut at their terminal frame."""
    rng = np.random.default_rng(seed)
    conds = factorial_conditions()
    ic = [conds[i % 9] for i in range(n)]
    g = BatchGame([c.ped_x0 for c in ic], [c.veh_y0 for c in ic], [c.ped_v0 for c in ic],
                  [c.veh_v0 for c in ic], record=True)
    acts = []
    pa = np.zeros(n, dtype=np.int8)
    va = np.zeros(n, dtype=np.int8)
    while not g.done:
        flip = rng.random(n) < 0.08
        pa = np.where(flip, rng.integers(-1, 2, n), pa).astype(np.int8)
        flip = rng.random(n) < 0.08
        va = np.where(flip, rng.integers(-1, 2, n), va).astype(np.int8)
        acts.append((pa.copy(), va.copy()))
        g.step(pa, va)
    lens = g.terminal_frame + 1
    ped = np.stack([a[0] for a in acts] + [np.zeros(n, np.int8)], axis=1)
    veh = np.stack([a[1] for a in acts] + [np.zeros(n, np.int8)], axis=1)
    rows_p = [ped[i, : lens[i]] for i in range(n)]
    rows_v = [veh[i, : lens[i]] for i in range(n)]
    return Dataset(
        game_id=np.array([f"g{i:03d}" for i in range(n)], dtype=object),
        ped_x0=np.array([c.ped_x0 for c in ic]), veh_y0=np.array([c.veh_y0 for c in ic]),
        ped_v0=np.array([c.ped_v0 for c in ic]), veh_v0=np.array([c.veh_v0 for c in ic]),
        offsets=np.concatenate([[0], np.cumsum(lens)]).astype(np.int64),
        ped_action=np.concatenate(rows_p), veh_action=np.concatenate(rows_v),
        meta={"position_condition": np.array([c.position_condition for c in ic], dtype=object),
              "speed_condition": np.array([c.speed_condition for c in ic], dtype=object)},
        name="toy", synthetic=True,
    )


def heuristic_predict(win: np.ndarray) -> np.ndarray:
    """A deterministic stand-in for the outcome model: from the last frame's times to the
    conflict point (ped_x, ped_v, veh_y, veh_v), softmax of simple scores."""
    last = win[:, -1]
    tp = np.clip(-last[:, 0] / np.maximum(last[:, 1], 1e-3), 0, 10)
    tv = np.clip(-last[:, 2] / np.maximum(last[:, 3], 1e-3), 0, 10)
    z = np.stack([tv - tp, tp - tv, -np.abs(tp - tv) * 2 + 0.5], axis=1)
    e = np.exp(z - z.max(axis=1, keepdims=True))
    return e / e.sum(axis=1, keepdims=True)


class FnPolicy:
    """A test policy: ``fn(obs, seats) -> values`` (sync or async), target speeds by default."""

    def __init__(self, fn, name="fn", output="target", interval=10, needs_outcomes=False):
        self.fn, self.name, self.output = fn, name, output
        self.interval, self.needs_outcomes = interval, needs_outcomes

    def start(self, seats):
        pol = self

        class _P:
            def act(self, obs):
                return pol.fn(obs, seats)

        return _P()


def make_data(ds=None):
    """Open-loop data over toy games, recorded outputs from :func:`heuristic_predict`.

    The windows are built frame by frame as Supp. Note 6.1 defines them (frames f-19 .. f of
    the game, the first frame repeated before the start): an expectation independent of the
    vectorised :func:`harness.norms.features.window_indices` the harness uses."""
    from harness.openloop.rollout import OpenLoopData

    ds = ds or make_dataset()
    st = ds.states()
    probs = np.concatenate([
        heuristic_predict(np.stack([st[ds.offsets[g] + np.clip(np.arange(f - 19, f + 1), 0, None)]
                                    for f in range(ds.n_frames[g])]))
        for g in range(len(ds))
    ])
    return OpenLoopData.prepare(ds, probs, v_mean=3.0, entropy_threshold=5.27,
                                opening_advantage=lambda role, *a: role == "veh")


def synthetic_keyframes(data, n: int = 20) -> list[dict]:
    """``n`` keyframes over the games of ``data`` (frames 25.., roles and kinds alternating)."""
    ds = data.dataset
    out = []
    for i in range(n):
        g = i % len(ds)
        f = int(min(25 + i, data.terminal[g] - 1))
        role = "veh" if i % 2 else "ped"
        out.append({"game_id": str(ds.game_id[g]), "frame": f, "role": role,
                    "kind": ("acc", "dec", "con")[i % 3],
                    "keyframe_id": f"{ds.game_id[g]}:{f}:{role}"})
    return out


def toy_manifest(data) -> dict:
    """A run-directory manifest for ``data`` with a toy outcome model."""
    return {"data_hash": data.dataset.content_hash(), "outcome_model_hash": "toy",
            "keyframe_seed": 0, "data": {"name": "toy", "synthetic": True}}
