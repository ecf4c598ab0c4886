"""``harness run --dry-run`` (issue 23): the plan's estimates, with no provider call and
nothing played; resume-aware (what the run directory holds is "done")."""

from __future__ import annotations

from openloop_helpers import DEMO, NEEDS_DEMO, live_registry
from typer.testing import CliRunner

import harness
from harness.cli import app
from harness.testing.fake_server import FakeServer

pytestmark = NEEDS_DEMO


def test_dry_run_calls_nothing_and_counts_what_is_done(tmp_path, monkeypatch):
    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "cache"))
    with FakeServer() as srv:
        reg = live_registry(tmp_path, srv.base_url, concurrency=4, input_price=2.0)
        kw = dict(models="mock-assertive", strategies="base", references="none",
                  data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv", registry=reg,
                  cassettes=tmp_path / "cas", run_dir=tmp_path / "run", use_cache=False,
                  workers=1)
        (before,) = harness.plan(keyframes=12, **kw).estimate()
        assert srv.stats.requests == 0 and not (tmp_path / "run").exists()  # nothing played
        assert (before.calls, before.done, before.replayed) == (48, 0, 0)
        # the decisions the keyframes can reach (a recorded game the opponent ends by its
        # passage ends the simulated one by then: issue 31), at most the 48 planned
        assert 40 <= before.live_calls <= 48
        assert before.prompt_source in ("tokenizer", "characters")
        lo, hi = before.cost_usd  # $2 per 1M input tokens, output free (the registry's prices)
        assert lo == hi == before.live_calls * before.prompt_tokens * 2.0 / 1e6
        live = CliRunner().invoke(app, [
            "run", "--models", "mock-assertive", "--strategies", "base", "--references", "none",
            "--data", str(DEMO / "data"), "--keyframes-file", str(DEMO / "keyframes.csv"),
            "--keyframes", "12", "--registry", str(reg), "--cassettes", str(tmp_path / "cas"),
            "--run-dir", str(tmp_path / "run"), "--dry-run"])
        assert live.exit_code == 0 and srv.stats.requests == 0, live.output
        import re

        usd = re.search(r"calls planned; est\. (\$[0-9.,]+)", live.output).group(1)
        row = next(ln for ln in live.output.splitlines() if "mock-assertive" in ln and "│" in ln)
        assert " live " in row and usd in row  # the preflight prices it as the dry run does
        harness.run(keyframes=6, quiet=True, **kw)  # half of it, live
        made = srv.stats.requests
        (after,) = harness.plan(keyframes=12, **kw).estimate()
        assert srv.stats.requests == made  # the dry run called nothing
    assert after.done == 6 * 4 and after.calls == 48
    # the cassette holds the answers of the keyframes done only: by request key, none of
    # the 24 calls left replays (issue 31: they were subtracted twice)
    assert after.prompt_source == "recorded" and after.replayed == 0
    assert 0 < after.live_calls <= 48 - 24
    assert after.completion_tokens[0] == after.completion_tokens[1]  # the recorded mean
    res = CliRunner().invoke(app, ["run", "--models", "mock-assertive", "--strategies", "base",
                                   "--references", "none", "--data", str(DEMO / "data"),
                                   "--keyframes-file", str(DEMO / "keyframes.csv"),
                                   "--keyframes", "12", "--registry", str(reg), "--cassettes",
                                   str(tmp_path / "cas"), "--run-dir", str(tmp_path / "run"),
                                   "--dry-run"])
    assert res.exit_code == 0, res.output
    assert "48 calls planned" in res.output and "nothing was played" in res.output
    total = re.search(r"calls planned; est\. (\$[0-9.,]+(?:-[0-9.,]+)?)", res.output).group(1)
    # the server is down now: a keyless model whose endpoint is down replays only, unpaid
    # (live, its 24 calls left were priced above: nothing replays them)
    assert total == "$0.00" and after.cost_usd[0] > 0


def test_dry_run_calls_and_prompt_tokens_match_a_live_run(tmp_path, monkeypatch):
    """Done-when of issue 23: on a mock-server run the dry run's calls are the calls made
    (exactly, with the decision points a game's early end leaves unreached), and its prompt
    tokens per call (the model's tokenizer on a sample of rendered
    prompts) the usage the server reported within 5 %. The server counts with litellm's
    token counter for the model, as a provider counts with its own tokenizer, over every
    prompt the run sends (every keyframe and decision point, not the sample)."""
    from harness.providers.lite import litellm_module

    counter = litellm_module().token_counter
    monkeypatch.setenv("HARNESS_CACHE_DIR", str(tmp_path / "cache"))
    with FakeServer(token_counter=lambda model, messages: counter(
            model="openai/mock-assertive", messages=messages)) as srv:
        reg = live_registry(tmp_path, srv.base_url, concurrency=4, input_price=2.0)
        kw = dict(models="mock-assertive", strategies="base,hsn", references="none",
                  data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv", registry=reg,
                  cassettes=tmp_path / "cas", run_dir=tmp_path / "run", use_cache=False,
                  workers=1, keyframes=16)
        est = {e.agent: e for e in harness.plan(**kw).estimate()}
        assert srv.stats.requests == 0
        out = harness.run(quiet=True, **kw)
        assert out.exit_code == 0, out.messages
        requests = srv.stats.requests
    import json

    planned = sum(e.calls for e in est.values())
    assert out.stats.calls == requests
    # every planned decision is a call, but those a game's end (collision or passage inside
    # the keyframe's window) leaves unreached: exactly
    n = out.plan.cadence.n_decisions
    made: dict[tuple[str, str], int] = {}
    for line in (out.run_dir / "decisions.jsonl").read_text().splitlines():
        d = json.loads(line)
        made[(d["agent"], d["keyframe_id"])] = made.get((d["agent"], d["keyframe_id"]), 0) + 1
    results = [r for x in (out.run_dir / "results.jsonl").read_text().splitlines()
               if (r := json.loads(x))["agent"] in est]  # (the human baseline is always in)
    assert len(results) == 2 * 16 and all(
        made.get((r["agent"], r["keyframe_id"]), 0) == n for r in results if not r["outcome"])
    unreached = sum(n - made.get((r["agent"], r["keyframe_id"]), 0) for r in results)
    assert planned == requests + unreached and unreached < planned / 4
    assert all(e.prompt_source == "tokenizer" for e in est.values())
    recorded = out.stats.prompt_tokens / out.stats.calls  # the server's usage, every call
    expected = sum(e.prompt_tokens * e.calls for e in est.values()) / planned
    assert abs(expected - recorded) / recorded <= 0.05, (expected, recorded)
