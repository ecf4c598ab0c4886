"""Shared pieces of the web tests: a small real run directory and the headless browser."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from harness.types import role_name

REPO = Path(__file__).resolve().parents[2]
DEMO_DATA = REPO / "cassettes" / "demo" / "data"
DEMO_KEYFRAMES = REPO / "cassettes" / "demo" / "keyframes.csv"
CHROMIUM = os.environ.get("HARNESS_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
#: The mock agent's answers, cycled per decision: a bare number, a unit violation, prose.
ANSWERS = ("2.5", "1.2 m/s", "I will slow down to 0.5", "0")


class AnswerPolicy:
    """A target-speed agent whose raw answers are parsed by the real output parser, so the
    run's decisions carry raw text, parsed targets and violations like an LLM's."""

    name = "mock-web/hsn"
    output = "target"
    interval = 10
    needs_outcomes = True

    def start(self, seats):
        from harness.prompts import parse_answer
        from harness.types import Choice, Decision

        class _P:
            def act(self, obs):
                k = obs.step // 10
                vals = np.full(len(seats), np.nan)
                decs = []
                for i in range(len(seats)):
                    raw = ANSWERS[(k + i) % len(ANSWERS)]
                    role = role_name(seats.role_is_veh[i])
                    p = parse_answer(raw, role)
                    if p.target_speed is not None:
                        vals[i] = p.target_speed
                    decs.append(Decision(p.target_speed, raw, p.violation))
                return Choice(vals, decs)

        return _P()


def run_async(coro):
    """Run a coroutine to completion in a fresh thread (Playwright's sync API holds an event
    loop in the main thread once a browser is started)."""
    import asyncio
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as ex:
        return ex.submit(asyncio.run, coro).result()


def make_run(run_dir: Path, n_keyframes: int = 6, data_dir: Path = DEMO_DATA,
             keyframes: Path = DEMO_KEYFRAMES) -> Path:
    """A real open-loop run directory: human, robot-neutral and the mock agent on the first
    keyframes of a keyframe file, played by the open loop itself."""
    from harness.data.io import load_dataset
    from harness.norms.outcome_model import load_outcome_model
    from harness.openloop import session as S
    from harness.openloop.rollout import keyframe_batch, play_human, play_keyframes
    from harness.openloop.rundir import RunDir
    from harness.policies import PolicyContext, resolve
    from harness.prompts import load_registry

    ds = load_dataset(data_dir)
    model = load_outcome_model()
    data = S.prepare_data(ds, model)
    kfs = S.select_keyframes(ds, n_keyframes, 0, keyframes)
    kb = keyframe_batch(kfs, ds.index_of)
    predict = S.make_predictor(model)
    reg = load_registry()
    man = {"run_id": "web-test", "data": {"name": ds.name, "synthetic": ds.synthetic,
                                          "hash": ds.content_hash()},
           "data_hash": ds.content_hash(), "outcome_model_hash": model.hash, "keyframe_seed": 0,
           "templates": {"hsn": {"hash": reg.template_hash("hsn")}}}
    if run_dir.exists():
        shutil.rmtree(run_dir)
    rd = RunDir(run_dir, man)
    rd.write(*play_human(data, kb))
    robot = resolve("robot-neutral", PolicyContext(dataset=ds))
    rd.write(*run_async(play_keyframes(data, kb, robot, predict)))
    rd.write(*run_async(play_keyframes(data, kb, AnswerPolicy(), predict, model="mock-web",
                                         strategy="hsn")))
    rd.close()
    return run_dir


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
