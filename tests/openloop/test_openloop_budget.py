"""Issue 31: the budget belongs to the run. ``--max-cost`` caps the run directory's total
over every invocation (read from its own records), raising it continues, and the spend read
back is what the provider billed."""

from __future__ import annotations

import json

from openloop_helpers import DEMO, NEEDS_DEMO, live_registry

import harness
from harness import exitcodes
from harness.openloop.accounting import budget_check, spent_in_run
from harness.testing.fake_policies import estimate_tokens
from harness.testing.fake_server import FakeServer

pytestmark = NEEDS_DEMO

PRICE = 10.0  # USD per 1M input tokens (output free): about 2 cents a call


def _billed(srv) -> float:
    """What the fake provider billed: its own token count of every prompt it answered, at
    the registry's price (independent of the harness's accounting)."""
    tokens = sum(estimate_tokens("".join(str(m.get("content") or "")
                                         for m in b.get("messages") or []))
                 for b in srv.stats.bodies)
    return tokens * PRICE / 1e6


def test_the_same_max_cost_twice_spends_once_and_raising_it_continues(tmp_path, monkeypatch):
    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "cache"))
    with FakeServer() as srv:
        reg = live_registry(tmp_path, srv.base_url, concurrency=2, input_price=PRICE)
        kw = dict(models="mock-assertive", strategies="base", references="none",
                  data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv", registry=reg,
                  cassettes=tmp_path / "cas", run_dir=tmp_path / "run", use_cache=False,
                  workers=1, keyframes=24, quiet=True)
        first = harness.run(max_cost=0.2, **kw)
        made = srv.stats.requests
        assert first.exit_code == exitcodes.BUDGET and 0 < made < 96, first.messages
        spent = spent_in_run(tmp_path / "run")
        assert 0.2 <= spent < 0.2 + 2 * 0.03 and abs(spent - _billed(srv)) < 1e-9  # the run's records = the bill
        second = harness.run(max_cost=0.2, **kw)
        assert srv.stats.requests == made  # no call at all the second time
        assert second.exit_code == exitcodes.BUDGET
        assert second.stats.budget_stop == budget_check(spent, 0.2)  # one line, the run's total
        assert "\n" not in second.stats.budget_stop and "raise --max-cost" in second.stats.budget_stop
        assert spent_in_run(tmp_path / "run") == spent
        summary = json.loads((tmp_path / "run" / "summary.json").read_text())
        assert summary["spent_usd"] == spent and summary["max_cost"] == 0.2
        third = harness.run(max_cost=0.5, **kw)  # raising it continues from where it stopped
        assert srv.stats.requests > made and third.exit_code == exitcodes.BUDGET
        total = spent_in_run(tmp_path / "run")
        # at most the calls in flight (concurrency 2) past the budget
        assert abs(total - _billed(srv)) < 1e-9 and 0.5 <= total < 0.5 + 2 * 0.03
        assert third.stats.budget_stop == budget_check(total, 0.5)  # the figure of the end


def test_spent_in_run_reads_spend_events_and_old_directories(tmp_path):
    """The spend events are summed (a line cut short by a kill is ignored); a directory
    without any counts its committed live decisions."""
    run = tmp_path / "run"
    assert spent_in_run(run) == 0.0
    run.mkdir()
    (run / "events.jsonl").write_text(
        '{"event":"spend","usd":0.25,"live_calls":3}\n{"event":"budget_stop"}\n'
        '{"event":"spend","usd":0.5,"live_calls":1}\n{"event":"spend","usd":9')
    assert spent_in_run(run) == 0.75
    old = tmp_path / "old"
    old.mkdir()
    (old / "events.jsonl").write_text('{"event":"condition_failed"}\n')
    (old / "decisions.jsonl").write_text(
        '{"source":"live","cost_usd":0.125}\n{"source":"replay","cost_usd":1.0}\n'
        '{"source":"live","cost_usd":null}\n{"source":"live","cost_usd":0.25}\n')
    assert spent_in_run(old) == 0.375
    assert budget_check(0.1, None) is None and budget_check(0.1, 0.2) is None
    assert budget_check(0.2, 0.2).startswith("--max-cost 0.2 USD reached: 0.2000 USD spent")


def test_a_budget_below_the_estimate_is_said_before_the_first_call(tmp_path, monkeypatch):
    """--max-cost under the estimate's lower bound: one line before the first live call, how
    far the budget goes; a budget above it says nothing."""
    from harness.openloop.accounting import budget_reach
    from harness.openloop.display import SilentDisplay

    class Warnings(SilentDisplay):
        def __init__(self):
            self.lines = []

        def warn(self, text):
            self.lines.append(text)

    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "cache"))
    with FakeServer() as srv:
        reg = live_registry(tmp_path, srv.base_url, concurrency=2, input_price=PRICE)
        kw = dict(models="mock-assertive", strategies="base", references="none",
                  data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv", registry=reg,
                  cassettes=tmp_path / "cas", run_dir=tmp_path / "run", use_cache=False,
                  workers=1, keyframes=12)
        (est,) = harness.plan(**kw).estimate()
        assert est.cost_usd[0] > 0.1
        assert budget_reach([est], est.cost_usd[0] + 0.01) is None
        shown = Warnings()
        out = harness.run(max_cost=0.1, display=shown, **kw)
        assert out.exit_code == exitcodes.BUDGET
    (line,) = [w for w in shown.lines if "--max-cost" in w]
    assert line == budget_reach([est], 0.1, per_keyframe=4) and "\n" not in line
    share = 0.1 / est.cost_usd[0]
    assert f"about {100 * share:.0f}% of the way" in line
    assert f"~{int(share * 12):,} of 12 keyframes of each of 1 live condition(s)" in line
