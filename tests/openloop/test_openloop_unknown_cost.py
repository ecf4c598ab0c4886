"""A model whose price is unknown (no registry ``prices``, not in litellm's price map): its cost
stays unknown from the answer to the reports, and ``--max-cost`` refuses to bound it unless
``--allow-unpriced``, then warns
(docs/decisions.md "Unknown prices")."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest
from rich.console import Console

from harness.api import run
from harness.commands.display import RichDisplay
from harness.openloop.config import ConfigError
from harness.testing.fake_server import FakeServer

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "cassettes" / "demo"

pytestmark = pytest.mark.skipif(not (DEMO / "keyframes.csv").exists(), reason="no demo data")


def test_an_unknown_price_stays_unknown_and_the_budget_says_so(tmp_path, monkeypatch):
    with FakeServer() as srv:
        reg = tmp_path / "models.yaml"
        reg.write_text(f"""models:
  - name: mock-unpriced
    litellm_model: openai/mock-unpriced-model
    api_base: {srv.base_url}
    api_key_env: null
    params: {{temperature: 0.0, max_tokens: 64}}
    concurrency: 4
    timeout_s: 10
    mock: true
""")
        buf = io.StringIO()
        kw = dict(models="mock-unpriced", strategies="base", references="none",
                  data=DEMO / "data", keyframes_file=DEMO / "keyframes.csv", keyframes=3,
                  registry=reg, cassettes=tmp_path / "cas", run_dir=tmp_path / "run",
                  use_cache=False, workers=1, max_cost=1.0)
        # a budget that cannot bound a live model is refused before any call (issue 23) ...
        with pytest.raises(ConfigError, match="cannot bound mock-unpriced.*--allow-unpriced"):
            run(**kw)
        assert srv.stats.requests == 0 and not (tmp_path / "run").exists()
        # ... unless the user says so; then one warning line, and the run goes on
        out = run(**kw, allow_unpriced=True, display=RichDisplay(Console(file=buf, width=80)))
        assert srv.stats.requests > 0
    assert out.exit_code == 0, out.messages  # not stopped: the spend never reaches the budget
    warning = [ln for ln in buf.getvalue().splitlines() if "warning:" in ln]
    assert len(warning) == 1 and "cannot bound mock-unpriced" in warning[0]  # one line
    decisions = [json.loads(x) for x in (out.run_dir / "decisions.jsonl").read_text().splitlines()]
    llm = [d for d in decisions if d["agent"] == "mock-unpriced/base"]
    assert llm and all(d["cost_usd"] is None and d["source"] == "live" for d in llm)
    summary = json.loads((out.run_dir / "summary.json").read_text())
    assert summary["cost_usd"] is None
    assert summary["per_agent"]["mock-unpriced/base"]["cost_usd"] is None
    row = next(r for r in out.leaderboard.rows if r.agent == "mock-unpriced/base")
    assert row.cost_usd is None and row.calls == len(llm)
    md = (out.run_dir / "leaderboard.md").read_text()
    line = next(ln for ln in md.splitlines() if "mock-unpriced/base" in ln)
    assert "?" in line and "0.0000" not in line
