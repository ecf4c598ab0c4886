"""The ledger and the in-process executor over a run directory: resume, kill-safety,
failures, budget, commits in plan order."""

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

from harness.openloop.accounting import BudgetExceeded
from harness.openloop.executors import InProcessExecutor, execute
from harness.openloop.ledger import Ledger
from harness.openloop.rundir import RunDir, RunDirError, read_jsonl
from harness.openloop.work import LLMCondition, PlayerSpec, UnitOutcome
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


def _play(data, kfs, rd, make, conds, refs=("human", "hold"), chunk_size=6,
          chunks_in_flight=4):
    """Plan the ledger's units and play them in this process with ``make(cond)`` policies."""
    ledger = Ledger(rd, kfs, references=list(refs), conditions=conds, chunk_size=chunk_size)
    spec = PlayerSpec(data, None, list(refs), predictor=heuristic_predict)
    execute(InProcessExecutor(llm_policy=make), spec, ledger, chunks_in_flight=chunks_in_flight)
    return ledger


def test_resume_repeats_no_call(tmp_path):
    data = make_data()
    kfs = synthetic_keyframes(data)
    cond = [LLMCondition("m", "base", "replay")]
    c1 = Counter(speed=1.0)
    rd = RunDir(tmp_path / "run", toy_manifest(data))
    _play(data, kfs, rd, c1.policy, cond)
    rd.close()
    assert c1.calls > 0
    res = read_jsonl(tmp_path / "run" / "results.jsonl")
    assert {x["agent"] for x in res} == {"human", "hold", "m/base"}
    assert len(res) == 3 * len(kfs)

    c2 = Counter(speed=1.0)
    rd2 = RunDir(tmp_path / "run", toy_manifest(data))
    _play(data, kfs, rd2, c2.policy, cond)
    rd2.close()
    assert c2.calls == 0
    assert len(read_jsonl(tmp_path / "run" / "results.jsonl")) == 3 * len(kfs)
    assert len(json.loads((tmp_path / "run" / "manifest.json").read_text())["invocations"]) == 2


def test_truncated_tail_is_redone(tmp_path):
    data = make_data()
    kfs = synthetic_keyframes(data)
    cond = [LLMCondition("m", "base", "replay")]
    rd = RunDir(tmp_path / "run", toy_manifest(data))
    _play(data, kfs, rd, Counter().policy, cond)
    rd.close()
    path = tmp_path / "run" / "results.jsonl"
    text = path.read_text()
    path.write_text(text[: len(text) - 30])  # a kill mid-line
    with pytest.warns(UserWarning):
        rd2 = RunDir(tmp_path / "run", toy_manifest(data))
    c = Counter()
    _play(data, kfs, rd2, c.policy, cond)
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
    r = _play(data, kfs, rd, make, [LLMCondition("bad", "base", "live"),
                                     LLMCondition("good", "base", "live")],
              refs=["human"], chunk_size=4)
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
    r = _play(data, kfs, rd, make, [LLMCondition("m", "base", "live")], refs=[],
              chunk_size=4, chunks_in_flight=1)
    rd.close()
    assert "--max-cost" in r.stats.budget_stop and not r.stats.failed
    n = len(read_jsonl(tmp_path / "run" / "results.jsonl"))
    assert 0 < n < len(kfs)
    events = [e["event"] for e in read_jsonl(tmp_path / "run" / "events.jsonl")]
    assert events == ["budget_stop"]


def test_manifest_mismatch_refuses_resume(tmp_path):
    data = make_data()
    RunDir(tmp_path / "run", toy_manifest(data)).close()
    other = make_data(make_dataset(seed=1))
    with pytest.raises(RunDirError, match="data_hash"):
        RunDir(tmp_path / "run", toy_manifest(other))


def test_human_baseline_is_deterministic():
    data = make_data()
    kfs = synthetic_keyframes(data)
    from harness.openloop.rollout import keyframe_batch, play_human

    kb = keyframe_batch(kfs, data.dataset.index_of)
    a, _ = play_human(data, kb)
    b, _ = play_human(data, kb)
    assert [x.collision_probability for x in a] == [x.collision_probability for x in b]
    assert np.all(np.isfinite([x.first_passage_probability for x in a]))


def test_units_are_committed_in_plan_order_whatever_order_they_finish(tmp_path):
    """The ledger buffers a unit that finishes early until the units before it are in: the
    run directory's lines do not depend on the executor or on finishing order."""
    data = make_data()
    kfs = synthetic_keyframes(data, 12)
    played = []
    for name, order in (("forward", None), ("reversed", -1)):
        rd = RunDir(tmp_path / name, toy_manifest(data))
        ledger = Ledger(rd, kfs, references=["hold"], chunk_size=4)
        from harness.openloop.work import UnitPlayer

        player = UnitPlayer(PlayerSpec(data, None, ["hold"], predictor=heuristic_predict))
        units = ledger.units()
        outs = [(u, asyncio.run(player.play(u))) for u in units]
        for u, out in outs[::order] if order else outs:
            ledger.finish(u, out)
        rd.close()
        played.append((tmp_path / name / "results.jsonl").read_bytes())
        played.append((tmp_path / name / "decisions.jsonl").read_bytes())
    assert played[0] == played[2] and played[1] == played[3] and played[0]


def test_a_stopped_condition_starts_no_new_unit_and_skips_count(tmp_path):
    data = make_data()
    kfs = synthetic_keyframes(data, 12)
    rd = RunDir(tmp_path / "run", toy_manifest(data))
    cond = LLMCondition("m", "base", "live")
    ledger = Ledger(rd, kfs, conditions=[cond], chunk_size=4)
    first, second, third = ledger.units()
    assert [u.seq for u in (first, second, third)] == [0, 1, 2]
    ledger.finish(second, UnitOutcome("error", message="boom"))  # arrives before the first
    assert ledger.stopped(third) and not ledger.stats.failed  # not committed yet: in order
    ledger.finish(third, None)  # skipped
    ledger.finish(first, UnitOutcome("done"))
    assert ledger.stats.failed == {"m/base": "boom"}
    rd.close()


def _clean_and_damaged(tmp_path, data, kfs, cond):
    clean = RunDir(tmp_path / "clean", toy_manifest(data))
    _play(data, kfs, clean, Counter(speed=1.0).policy, cond)
    clean.close()
    rd = RunDir(tmp_path / "run", toy_manifest(data))
    _play(data, kfs, rd, Counter(speed=1.0).policy, cond)
    rd.close()
    return tmp_path / "clean", tmp_path / "run"


def _committed(path):
    from harness.openloop.rundir import read_run

    rec = read_run(path)
    return (sorted((r.agent, r.keyframe_id, r.collision_probability) for r in rec.results),
            sorted((d.agent, d.keyframe_id, d.decision_index, d.target_speed)
                   for d in rec.decisions))


@pytest.mark.parametrize("name", ["results.jsonl", "decisions.jsonl"])
def test_a_corrupt_line_in_the_middle_is_repaired_on_resume(tmp_path, name):
    """Issue 26: a garbled line in the middle of results.jsonl or decisions.jsonl is dropped
    with the chunk(s) it belonged to on resume (named, kept as *.damaged), those keyframes are
    played again, and the directory then reads as a clean run's."""
    data = make_data()
    kfs = synthetic_keyframes(data, 12)
    cond = [LLMCondition("m", "base", "replay")]
    clean, run = _clean_and_damaged(tmp_path, data, kfs, cond)
    path = run / name
    lines = path.read_text().splitlines(keepends=True)
    llm = [i for i, x in enumerate(lines) if '"agent":"m/base"' in x]
    mid = llm[len(llm) // 2]  # a line of the LLM condition's (its replay makes calls)
    lines[mid] = lines[mid][:20] + "\x00garbled" + lines[mid][40:]
    path.write_text("".join(lines))
    with pytest.raises(ValueError, match=rf"{name}:{mid + 1}: invalid JSON.*repair"):
        from harness.openloop.rundir import read_run

        read_run(run)  # the reports refuse it, naming file and line
    with pytest.warns(UserWarning, match=rf"{name}: dropped unreadable line\(s\) {mid + 1}"):
        rd = RunDir(run, toy_manifest(data))
    counter = Counter(speed=1.0)
    _play(data, kfs, rd, counter.policy, cond)
    rd.close()
    # only the dropped keyframes played again: one result's keyframe, or for a decisions
    # line the chunk(s) on either side of it (here the line sits between the two chunks)
    assert 0 < counter.calls <= (4 if name == "results.jsonl" else 4 * len(kfs))
    assert (run / f"{name}.damaged").exists()
    assert _committed(run) == _committed(clean)
    events = [e for e in read_jsonl(run / "events.jsonl") if e["event"] == "repaired"]
    assert len(events) >= 1 and name in events[0]["message"]


def test_a_wrong_field_is_refused_with_file_and_line(tmp_path):
    data = make_data()
    kfs = synthetic_keyframes(data, 6)
    _, run = _clean_and_damaged(tmp_path, data, kfs, [])
    path = run / "results.jsonl"
    lines = path.read_text().splitlines(keepends=True)
    row = json.loads(lines[2])
    row["collision_probability"] = "high"
    lines[2] = json.dumps(row) + "\n"
    path.write_text("".join(lines))
    from harness.openloop.rundir import read_run

    # reading only (the reports): refused, naming file, line and the remedy
    with pytest.raises(ValueError, match=r"results.jsonl:3: field collision_probability: "
                                         r"expected a number in \[0, 1\], got 'high'.*"
                                         r"`harness run` with the run's options repairs"):
        read_run(run)
    # resuming: repaired like an unreadable line (issue 31), the keyframe played again
    with pytest.warns(UserWarning, match=r"results.jsonl: dropped unreadable line\(s\) 3"):
        rd = RunDir(run, toy_manifest(data))
    assert row["keyframe_id"] not in rd.done.get(row["agent"], set())
    assert (run / "results.jsonl.damaged").exists()
    rd.close()
