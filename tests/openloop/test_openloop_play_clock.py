"""The play clock (RunStats.play_started): rates are calls over play time, which starts once
everything a run plays with is loaded (harness/openloop/executors.py, docs/decisions.md)."""

from __future__ import annotations

import json

import pytest
from openloop_helpers import DEMO, NEEDS_DEMO

from harness.openloop import executors
from harness.openloop.counters import RunStats


class _Clock:
    """A monotonic clock the test moves by hand (no wall-clock assertion)."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_rates_are_over_play_time(monkeypatch):
    from types import SimpleNamespace

    from harness.openloop import counters

    clock = _Clock()
    monkeypatch.setattr(counters, "time", SimpleNamespace(monotonic=clock))
    st = RunStats(started=clock())
    assert st.play_s() == 0.0 and st.calls_per_s() == 0.0  # nothing played yet
    clock.t += 5.0  # setup: on the run's clock, not on the play clock
    st.start_play()
    first = st.play_started
    clock.t += 1.0
    st.start_play()  # a second start keeps the first
    assert st.play_started == first == 105.0
    st.calls = 10
    clock.t += 1.5
    assert st.play_s() == 2.5 and clock() - st.started == 7.5
    assert st.calls_per_s() == 10 / 2.5


@NEEDS_DEMO
@pytest.mark.parametrize("workers", [1, 2])
def test_play_starts_after_torch_is_loaded(tmp_path, monkeypatch, workers):
    from harness.api import run

    order = []
    real_threads, real_start = executors.set_torch_threads, RunStats.start_play
    monkeypatch.setattr(executors, "set_torch_threads",
                        lambda n=1: (order.append("torch"), real_threads(n))[1])
    monkeypatch.setattr(RunStats, "start_play",
                        lambda self: (order.append("play"), real_start(self))[1])
    out = run(models="mock-*", strategies="base", references="human,hold", offline=True,
              data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv",
              run_dir=tmp_path / "run", quiet=True, workers=workers)
    assert out.exit_code == 0, out.messages
    assert "play" in order and order.index("torch") < order.index("play"), order
    s = json.loads((out.run_dir / "summary.json").read_text())
    assert s["calls"] > 0 and 0 < s["play_s"] <= s["wall_s"]
