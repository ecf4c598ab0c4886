"""Issue 31: the estimate is the bill. The dry run's live calls and USD bound the calls and
spend the run then makes (made <= estimate <= 1.1 x made + 2), counting a call as replayed
only when the cassette holds its exact request key: for a fresh run, a half-done run, after a
budget stop, with a cassette recorded through another endpoint and with a foreign cassette."""

from __future__ import annotations

import shutil

from openloop_helpers import DEMO, NEEDS_DEMO

import harness
from harness.openloop.accounting import spent_in_run
from harness.testing.fake_server import FakeServer
from harness.testing.registry import write_registry

pytestmark = NEEDS_DEMO


def registry(tmp_path, url: str, *, litellm_model: str = "openai/mock-assertive",
             name: str = "models.yaml"):
    """mock-assertive served by the fake server at ``url``, priced in and out."""
    return write_registry(tmp_path / name, url, litellm_model=litellm_model,
                          prices=(10.0, 20.0), concurrency=4)


def options(tmp_path, reg, **kw):
    return dict(models="mock-assertive", strategies="base", references="none",
                data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv", registry=reg,
                cassettes=tmp_path / "cas", run_dir=tmp_path / "run", use_cache=False,
                workers=1, quiet=True, keyframes=12) | kw


def bill(srv, kw) -> tuple[tuple[int, float], tuple[int, float]]:
    """``((estimated live calls, estimated USD high), (calls made, USD spent))`` of one run."""
    est = harness.plan(**kw).estimate()
    live = sum(e.live_calls for e in est)
    usd = sum(e.cost_usd[1] for e in est)
    before, spent = srv.stats.requests, spent_in_run(kw["run_dir"])
    harness.run(**kw)
    return (live, usd), (srv.stats.requests - before, spent_in_run(kw["run_dir"]) - spent)


def bounded(est: tuple[int, float], made: tuple[int, float]) -> None:
    for e, m in zip(est, made, strict=True):
        assert m <= e <= 1.1 * m + 2, (est, made)


def counter():
    from harness.providers.lite import litellm_module

    count = litellm_module().token_counter
    return lambda model, messages: count(model="openai/mock-assertive", messages=messages)


def test_fresh_half_done_and_after_a_budget_stop(tmp_path):
    """(One test: the outcome model's outputs on the recorded frames are computed once.)"""
    with FakeServer(token_counter=counter()) as srv:
        kw = options(tmp_path, registry(tmp_path, srv.base_url))
        est, made = bill(srv, kw | {"keyframes": 6})  # fresh
        assert made[0] > 0
        bounded(est, made)
        est, made = bill(srv, kw)  # half done: the first 6 keyframes count zero
        assert made[0] > 0
        bounded(est, made)
        # the cassette's answers are those of the keyframes done: none flagged as foreign
        assert all(e.unmatched == 0 for e in harness.plan(**kw).estimate())
        kw = options(tmp_path, kw["registry"], run_dir=tmp_path / "stopped",
                     cassettes=tmp_path / "cas-stopped", keyframes=12)
        stopped = harness.run(**kw, max_cost=0.05)
        assert stopped.stats.budget_stop is not None
        # the stopped chunk's answers are in the cassette: replayed by key, not billed
        plan = harness.plan(**kw)
        assert sum(e.replayed for e in plan.estimate()) > 0
        assert all(e.unmatched == 0 for e in plan.estimate())
        assert "match no request" not in plan.preflight[0].reason
        est, made = bill(srv, kw)
        assert made[0] > 0
        bounded(est, made)


def test_a_cassette_from_another_endpoint_or_a_foreign_one(tmp_path):
    with FakeServer(token_counter=counter()) as other:
        kw = options(tmp_path, registry(tmp_path, other.base_url, name="other.yaml"),
                     run_dir=tmp_path / "recorded")
        harness.run(**kw)  # records the cassette through another port
        foreign = options(tmp_path, registry(tmp_path, other.base_url, name="foreign.yaml",
                                             litellm_model="openai/mock-cautious"),
                          cassettes=tmp_path / "foreign-rec", run_dir=tmp_path / "frec")
        harness.run(**foreign)  # another model's answers, under this model's name
    with FakeServer(token_counter=counter()) as srv:
        reg = registry(tmp_path, srv.base_url)
        kw = options(tmp_path, reg)
        plan = harness.plan(**kw)
        (reason,) = [r.reason for r in plan.preflight]
        est = plan.estimate()
        assert sum(e.replayed for e in est) == 0 and all(e.unmatched > 0 for e in est)
        assert "match no request of this run" in plan.preflight[0].reason, reason
        est, made = bill(srv, kw)
        bounded(est, made)
        (tmp_path / "cas2").mkdir()
        shutil.copy(tmp_path / "foreign-rec" / "mock-assertive.jsonl.gz", tmp_path / "cas2")
        est, made = bill(srv, kw | {"cassettes": tmp_path / "cas2", "run_dir": tmp_path / "r2"})
        assert made[0] > 0
        bounded(est, made)


def test_a_model_without_its_key_is_planned_as_live_never_a_silent_zero(tmp_path, monkeypatch):
    """No key: the preflight skips the model, the dry run still gives its calls, tokens and
    USD, marked "key missing"; and the decisions a keyframe can reach, counted at once, are
    those counted one keyframe at a time."""
    from typer.testing import CliRunner

    from harness.cli import app
    from harness.openloop.probe import reachable_counts, reachable_decisions

    monkeypatch.delenv("MONEY_TEST_KEY", raising=False)
    reg = tmp_path / "models.yaml"
    reg.write_text("""models:
  - name: keyed
    litellm_model: openai/keyed
    api_base: http://127.0.0.1:9/v1
    api_key_env: MONEY_TEST_KEY
    params: {temperature: 0.0, max_tokens: 64}
    prices: {input: 10.0, output: 20.0}
""")
    kw = options(tmp_path, reg, models="keyed")
    plan = harness.plan(**kw)
    assert plan.conditions == [] and plan.preflight[0].mode == "skip"
    est = plan.estimate()
    assert [e.mode for e in est] == ["key missing"]
    counts = reachable_counts(plan, plan.keyframes)
    assert counts == {k["keyframe_id"]: len(reachable_decisions(plan, k)) for k in plan.keyframes}
    for e in est:
        assert e.live_calls == sum(counts.values()) > 0 and e.prompt_tokens > 0
        assert e.cost_usd[1] > e.cost_usd[0] > 0
    res = CliRunner().invoke(app, [
        "run", "--models", "keyed", "--strategies", "base", "--references", "none",
        "--data", str(DEMO / "data"), "--keyframes-file", str(DEMO / "keyframes.csv"),
        "--keyframes", "12", "--registry", str(reg), "--run-dir", str(tmp_path / "run"),
        "--dry-run"])
    assert res.exit_code == 0, res.output
    assert "48 calls planned" in res.output and "key missing" in res.output
    assert "est. $0.00" not in res.output
