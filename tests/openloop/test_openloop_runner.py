"""Runner and run directory: resume, kill-safety, failures, budget."""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest
from openloop_helpers import (
    heuristic_predict,
    make_data,
    make_dataset,
    synthetic_keyframes,
    toy_manifest,
)

from harness.openloop.rundir import RunDir, RunDirError, read_jsonl
from harness.openloop.runner import BudgetExceeded, LLMCondition, Runner
from harness.policies import HoldPolicy, ReplayPolicy
from harness.types import Choice, Decision


class _DecidePolicy:
    """A target-speed policy asking ``decide(current_speed)`` per running slot (an LLM stand-in)."""

    output, interval, needs_outcomes = "target", 10, False

    def __init__(self, name, decide):
        self.name, self.decide = name, decide

    def start(self, seats):
        pol = self

        class _P:
            async def act(self, obs):
                idx = np.nonzero(obs.running)[0]
                answers = await asyncio.gather(*(pol.decide(float(obs.current_speed[i]))
                                                 for i in idx))
                vals = np.full(len(seats), np.nan)
                decs = [None] * len(seats)
                for i, a in zip(idx, answers, strict=True):
                    decs[i] = a
                    if a.target_speed is not None:
                        vals[i] = a.target_speed
                return Choice(vals, decs)

        return _P()


class Counter:
    def __init__(self, speed=None, fail=False):
        self.calls = 0
        self.speed = speed
        self.fail = fail

    def policy(self, cond):
        async def decide(cur):
            self.calls += 1
            if self.fail:
                raise RuntimeError("provider down")
            await asyncio.sleep(0)
            return Decision(target_speed=self.speed if self.speed is not None else cur,
                            raw_answer="1.0")
        return _DecidePolicy(cond.agent, decide)


def _refs(data, names=("human", "hold")):
    return [ReplayPolicy(data.dataset) if n == "human" else HoldPolicy() for n in names]


def _runner(data, kfs, rd, counter, conds, **kw):
    return Runner(data, kfs, heuristic_predict, rd, references=_refs(data),
                  conditions=conds, policy_for=counter.policy, chunk_size=6, **kw)


def test_resume_repeats_no_call(tmp_path):
    data = make_data()
    kfs = synthetic_keyframes(data)
    cond = [LLMCondition("m", "base", "replay")]
    c1 = Counter(speed=1.0)
    rd = RunDir(tmp_path / "run", toy_manifest(data))
    r = _runner(data, kfs, rd, c1, cond)
    r.run_references()
    asyncio.run(r.run_conditions())
    rd.close()
    assert c1.calls > 0
    res = read_jsonl(tmp_path / "run" / "results.jsonl")
    assert {x["agent"] for x in res} == {"human", "hold", "m/base"}
    assert len(res) == 3 * len(kfs)

    c2 = Counter(speed=1.0)
    rd2 = RunDir(tmp_path / "run", toy_manifest(data))
    r2 = _runner(data, kfs, rd2, c2, cond)
    r2.run_references()
    asyncio.run(r2.run_conditions())
    rd2.close()
    assert c2.calls == 0
    assert len(read_jsonl(tmp_path / "run" / "results.jsonl")) == 3 * len(kfs)
    assert len(json.loads((tmp_path / "run" / "manifest.json").read_text())["invocations"]) == 2


def test_truncated_tail_is_redone(tmp_path):
    data = make_data()
    kfs = synthetic_keyframes(data)
    cond = [LLMCondition("m", "base", "replay")]
    rd = RunDir(tmp_path / "run", toy_manifest(data))
    r = _runner(data, kfs, rd, Counter(), cond)
    r.run_references()
    asyncio.run(r.run_conditions())
    rd.close()
    path = tmp_path / "run" / "results.jsonl"
    text = path.read_text()
    path.write_text(text[: len(text) - 30])  # a kill mid-line
    with pytest.warns(UserWarning):
        rd2 = RunDir(tmp_path / "run", toy_manifest(data))
    c = Counter()
    r2 = _runner(data, kfs, rd2, c, cond)
    r2.run_references()
    asyncio.run(r2.run_conditions())
    rd2.close()
    res = read_jsonl(path)
    keys = [(x["agent"], x["keyframe_id"]) for x in res]
    assert len(set(keys)) == 3 * len(kfs)
    assert c.calls > 0  # the lost chunk was replayed


def test_failing_condition_does_not_stop_others(tmp_path):
    data = make_data()
    kfs = synthetic_keyframes(data, 12)
    good, bad = Counter(speed=0.5), Counter(fail=True)

    def make(cond):
        return (bad if cond.model == "bad" else good).policy(cond)

    rd = RunDir(tmp_path / "run", toy_manifest(data))
    r = Runner(data, kfs, heuristic_predict, rd, references=_refs(data, ["human"]),
               conditions=[LLMCondition("bad", "base", "live"),
                           LLMCondition("good", "base", "live")],
               policy_for=make, chunk_size=4)
    r.run_references()
    asyncio.run(r.run_conditions())
    rd.close()
    assert "bad/base" in r.stats.failed and "provider down" in r.stats.failed["bad/base"]
    agents = {x["agent"] for x in read_jsonl(tmp_path / "run" / "results.jsonl")}
    assert "good/base" in agents and "bad/base" not in agents
    events = read_jsonl(tmp_path / "run" / "events.jsonl")
    assert events[0]["event"] == "condition_failed"


def test_budget_stop_keeps_finished_chunks(tmp_path):
    data = make_data()
    kfs = synthetic_keyframes(data, 24)
    spent = {"n": 0}

    def make(cond):
        async def decide(cur):
            spent["n"] += 1
            if spent["n"] > 30:
                raise BudgetExceeded("--max-cost reached")
            return Decision(target_speed=cur)
        return _DecidePolicy(cond.agent, decide)

    rd = RunDir(tmp_path / "run", toy_manifest(data))
    r = Runner(data, kfs, heuristic_predict, rd, references=[],
               conditions=[LLMCondition("m", "base", "live")], policy_for=make,
               chunk_size=4, chunks_in_flight=1)
    asyncio.run(r.run_conditions())
    rd.close()
    assert "__budget__" in r.stats.failed
    n = len(read_jsonl(tmp_path / "run" / "results.jsonl"))
    assert 0 < n < len(kfs)


def test_manifest_mismatch_refuses_resume(tmp_path):
    data = make_data()
    RunDir(tmp_path / "run", toy_manifest(data)).close()
    other = make_data(make_dataset(seed=1))
    with pytest.raises(RunDirError, match="data_hash"):
        RunDir(tmp_path / "run", toy_manifest(other))


def test_human_baseline_is_deterministic():
    data = make_data()
    kfs = synthetic_keyframes(data)
    from harness.openloop.rollout import play_human
    from harness.openloop.runner import keyframe_batch

    kb = keyframe_batch(kfs, data.dataset.index_of)
    a, _ = play_human(data, kb)
    b, _ = play_human(data, kb)
    assert [x.collision_probability for x in a] == [x.collision_probability for x in b]
    assert np.all(np.isfinite([x.first_passage_probability for x in a]))
