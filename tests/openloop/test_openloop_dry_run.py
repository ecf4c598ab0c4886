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
        assert before.live_calls == 48 and before.prompt_source in ("tokenizer", "characters")
        lo, hi = before.cost_usd  # $2 per 1M input tokens, output free (the registry's prices)
        assert lo == hi == 48 * before.prompt_tokens * 2.0 / 1e6
        harness.run(keyframes=6, quiet=True, **kw)  # half of it, live
        made = srv.stats.requests
        (after,) = harness.plan(keyframes=12, **kw).estimate()
        assert srv.stats.requests == made  # the dry run called nothing
    assert after.done == 6 * 4 and after.calls == 48
    assert after.prompt_source == "recorded" and after.replayed == min(made, 48 - 24)
    assert after.completion_tokens[0] == after.completion_tokens[1]  # the recorded mean
    res = CliRunner().invoke(app, ["run", "--models", "mock-assertive", "--strategies", "base",
                                   "--references", "none", "--data", str(DEMO / "data"),
                                   "--keyframes-file", str(DEMO / "keyframes.csv"),
                                   "--keyframes", "12", "--registry", str(reg), "--cassettes",
                                   str(tmp_path / "cas"), "--run-dir", str(tmp_path / "run"),
                                   "--dry-run"])
    assert res.exit_code == 0, res.output
    assert "48 calls planned" in res.output and "nothing was played" in res.output
