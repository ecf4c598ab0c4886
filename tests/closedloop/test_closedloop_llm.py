"""``llm:`` policies in closed-loop play share the open loop's preflight, dry run, progress,
usage table and ``--max-cost`` budget (issue 23; docs/closedloop.md "LLM policies"): through
the fake server on loopback, with a registry price, and replayed from the cassettes it
recorded."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from harness import exitcodes
from harness.testing.fake_server import FakeServer

LLM = "llm:priced-cautious/base"
#: USD per 1M tokens of the test model (the registry's ``prices``).
PRICE_IN, PRICE_OUT = 1.0, 2.0


def _registry(path: Path, base_url: str, *, priced: bool = True, key_env: str | None = None
              ) -> Path:
    prices = f"    prices: {{input: {PRICE_IN}, output: {PRICE_OUT}}}\n" if priced else ""
    path.write_text(f"""models:
  - name: {"priced-cautious" if priced else "unpriced-cautious"}
    litellm_model: openai/mock-cautious{"" if priced else "-unpriced"}
    api_base: {base_url}
    api_key_env: {key_env or "null"}
    params: {{temperature: 0.0, max_tokens: 64}}
{prices}    concurrency: 8
    timeout_s: 10
    mock: true
""")
    return path


def _cli(*args: str):
    from harness.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def _usage_row(output: str, agent: str) -> list[str]:
    """The cells of ``agent``'s row of the usage table."""
    line = next(ln for ln in output.splitlines() if agent in ln and "│" in ln
                and re.search(r"\d", ln.split(agent, 1)[1]))
    return [c.strip() for c in line.strip("│ ").split("│")]


def test_dry_run_estimates_and_plays_nothing(tmp_path):
    with FakeServer() as srv:
        reg = _registry(tmp_path / "models.yaml", srv.base_url)
        out = tmp_path / "t"
        r = _cli("tournament", LLM, "robot-neutral", "--games", "2", "--conditions", "paper",
                 "--registry", reg, "--cassettes", tmp_path / "cas", "--out", out, "--dry-run")
        assert srv.stats.requests == 0  # no call
    assert r.exit_code == 0, r.output
    assert not out.exists() and not (tmp_path / "cas").exists()  # nothing written
    assert "nothing was played" in r.output and "calls (at most)" in r.output
    # the LLM holds 4 seats per game index: both seats of its self-play, one in each of the
    # two pairings with the robot; at most 120 decisions per seat (0.5 s to the 60 s limit)
    row = _usage_row(r.output, LLM)
    assert row[1] == "live" and row[2] == "8" and row[3] == "960"
    assert row[5] == "960"  # nothing recorded: every call live
    usd = re.findall(r"\$([\d.]+)-([\d.]+)", row[8])
    assert usd and 0 < float(usd[0][0]) < float(usd[0][1])  # priced: a USD range
    assert "8 games planned, at most 960 LLM calls" in r.output


def test_preflight_refuses_a_keyless_uncached_model_in_one_line(tmp_path):
    reg = _registry(tmp_path / "models.yaml", "http://127.0.0.1:9/v1",
                    key_env="HARNESS_TEST_ONLY_KEY")
    for args in (["match", LLM, "robot-neutral", "--games", "1"],
                 ["humanai", LLM, "--dry-run"],
                 ["tournament", LLM, "hold", "--games", "1", "--out", tmp_path / "t"]):
        r = _cli(*args, "--registry", reg, "--cassettes", tmp_path / "cas")
        assert r.exit_code == exitcodes.USAGE, r.output
        lines = r.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), r.output
        assert LLM in lines[0] and "set HARNESS_TEST_ONLY_KEY" in lines[0]
        assert "--cassettes" in lines[0]  # the other way to enable it
    assert not (tmp_path / "t").exists()


def test_max_cost_cannot_start_an_unpriced_live_model(tmp_path):
    with FakeServer() as srv:
        reg = _registry(tmp_path / "models.yaml", srv.base_url, priced=False)
        base = ["match", "llm:unpriced-cautious/base", "hold", "--games", "1", "--registry",
                reg, "--cassettes", tmp_path / "cas"]
        r = _cli(*base, "--max-cost", "1")
        assert r.exit_code == exitcodes.USAGE, r.output
        assert "cannot bound unpriced-cautious" in r.output and "--allow-unpriced" in r.output
        assert srv.stats.requests == 0
        r = _cli(*base, "--max-cost", "1", "--allow-unpriced")
        assert r.exit_code == 0, r.output
        assert srv.stats.requests > 0
    assert "warning:" in r.output and _usage_row(r.output, "unpriced-cautious/base")[-1] == "?"


def test_live_match_shows_usage_and_cost(tmp_path):
    with FakeServer() as srv:
        reg = _registry(tmp_path / "models.yaml", srv.base_url)
        r = _cli("match", LLM, "robot-neutral", "--games", "2", "--registry", reg,
                 "--cassettes", tmp_path / "cas")
        requests = srv.stats.requests
    assert r.exit_code == 0, r.output
    assert "preflight" in r.output and "games" in r.output
    _, calls, live, replayed, _, _, p_tok, c_tok, usd = _usage_row(r.output, "priced-cautious/base")
    assert int(calls) == int(live) == requests > 0 and replayed == "0"
    p_tok, c_tok = int(p_tok.replace(",", "")), int(c_tok.replace(",", ""))
    assert p_tok > 0 and c_tok > 0
    assert float(usd) == pytest.approx((p_tok * PRICE_IN + c_tok * PRICE_OUT) / 1e6, abs=1e-4)
    assert float(usd) > 0


def test_max_cost_stops_a_tournament_with_exit_3_and_keeps_completed_games(tmp_path):
    out = tmp_path / "t"
    with FakeServer() as srv:
        reg = _registry(tmp_path / "models.yaml", srv.base_url)
        args = ["tournament", "hold", "robot-neutral", LLM, "--games", "2", "--no-self-play",
                "--conditions", "paper", "--registry", reg, "--cassettes", tmp_path / "cas",
                "--out", out]
        # one answer costs about 3 prompt-kilotokens at $1/M: the first decision point of the
        # first LLM pairing spends the budget
        r = _cli(*args, "--max-cost", "0.001")
        assert r.exit_code == exitcodes.BUDGET, r.output
        assert "stopped:" in r.output and "--max-cost" in r.output
        rows = (out / "games.csv").read_text().splitlines()[1:]
        # (hold, robot-neutral), the first pairing, was played before the LLM's and is kept
        assert [ln.split(",")[:2] for ln in rows] == [["hold", "robot-neutral"]] * 2
        assert not (out / "report.json").exists()
        assert _usage_row(r.output, "priced-cautious/base")
        # the same command without the budget resumes: the kept pairing is not played again
        r = _cli(*args)
        assert r.exit_code == 0, r.output
    rows = (out / "games.csv").read_text().splitlines()[1:]
    assert len(rows) == 6 * 2 and rows[:2] == [ln for ln in rows if ln.startswith("hold,robot")]
    assert json.loads((out / "report.json").read_text())["ranking"]


def test_library_tournament_plays_llm_policies_and_replays_them_from_cassettes(tmp_path):
    import harness
    from harness.closedloop.tournament import TournamentConfig
    from harness.openloop.display import SilentDisplay

    class Recorder(SilentDisplay):
        def __init__(self):
            self.done, self.preflights, self.usages = [], [], []

        def preflight(self, plan):
            self.preflights.append(plan)

        def games(self, total, stats=None):
            import contextlib

            @contextlib.contextmanager
            def cm():
                yield lambda d: self.done.append((d, total))
            return cm()

        def usage(self, stats):
            self.usages.append(stats)

    cfg = TournamentConfig(policies=(LLM, "robot-neutral"), games=1, conditions="paper",
                           self_play=False)
    with FakeServer() as srv:
        reg = _registry(tmp_path / "models.yaml", srv.base_url)
        rec = Recorder()
        _, live = harness.tournament(cfg, out=tmp_path / "live", display=rec,
                                     llm={"registry": reg, "cassettes": tmp_path / "cas"})
        calls = srv.stats.requests
    assert calls > 0 and len(live) == 2
    assert [r.mode for r in rec.preflights[0].preflight] == ["live"]
    assert rec.done[-1] == (2, 2) and rec.usages[0].live_calls == calls
    # the server is gone: offline, every answer comes from the cassette, the same games
    rec = Recorder()
    _, again = harness.tournament(cfg, out=tmp_path / "replay", display=rec,
                                  llm={"registry": reg, "cassettes": tmp_path / "cas",
                                       "offline": True})
    assert [r.mode for r in rec.preflights[0].preflight] == ["replay"]
    assert (tmp_path / "replay" / "games.csv").read_text() == \
        (tmp_path / "live" / "games.csv").read_text()
    decisions = [json.loads(x) for x in
                 (tmp_path / "replay" / "decisions.jsonl").read_text().splitlines()]
    assert len(decisions) == calls and {d["source"] for d in decisions} == {"cassette"}
    assert rec.usages[0].calls == calls and rec.usages[0].live_calls == 0


def test_match_out_with_an_llm_policy_writes_its_games(tmp_path):
    # issue 30 item 4: `match robot-neutral llm:... --out DIR` against the fake server failed
    # after its calls ("game 'g00000' has not ended within 112 frames", exit 2, empty
    # directories): the written key presses could not replay a speed landed on a target
    from harness.data.io import load_dataset

    reg = tmp_path / "models.yaml"
    with FakeServer() as srv:
        reg.write_text(f"""models:
  - name: fake-mini
    litellm_model: openai/fake-mini
    api_base: {srv.base_url}
    api_key_env: null
    params: {{temperature: 0.0, max_tokens: 64}}
    concurrency: 8
    timeout_s: 10
    mock: true
""")
        base = ["match", "robot-neutral", "llm:fake-mini/hsn", "--games", "2", "--registry",
                reg, "--cassettes", tmp_path / "cas", "--conditions", "paper"]
        shown = _cli(*base)  # the played games, as the table reports them
        out = tmp_path / "games"
        r = _cli(*base, "--out", out, "--offline")  # the same games, replayed and written
    assert shown.exit_code == 0 and r.exit_code == 0, r.output
    row = next(ln for ln in shown.output.splitlines() if ln.startswith("│ robot-neutral"))
    assert row in r.output  # the same games
    ds = load_dataset(out / "robot-neutral--llm~fake-mini+hsn")
    sim = ds.simulate()
    cells = [c.strip() for c in row.strip("│ ").split("│")]
    assert len(ds) == 2
    assert float(cells[3]) == pytest.approx(sim.ped_score.mean(), abs=0.005)
    assert float(cells[4]) == pytest.approx(sim.veh_score.mean(), abs=0.005)
    # the fake server's constant model answers 1.0 m/s: played, the vehicle lands on it
    # exactly, which no whole number of 0.05 s key presses from its initial speed reaches
    assert np.any(ds.states()[:, 3] == 1.0)
    assert set(ds.targets) == {"ped_target", "veh_target"}


def test_the_budget_is_the_tournament_directory_s_over_every_invocation(tmp_path):
    """issue 31: ``--max-cost`` caps the directory's total. The second invocation with the
    same budget makes no live call and stops again (exit 3); its spend is the first's, read
    back from events.jsonl; a larger budget continues from there."""
    from harness.openloop.accounting import spent_in_run

    out = tmp_path / "t"
    with FakeServer() as srv:
        reg = _registry(tmp_path / "models.yaml", srv.base_url)
        args = ["tournament", "hold", LLM, "--games", "2", "--no-self-play", "--conditions",
                "paper", "--registry", reg, "--cassettes", tmp_path / "cas", "--out", out,
                "--no-cache"]
        r = _cli(*args, "--max-cost", "0.001")
        assert r.exit_code == exitcodes.BUDGET, r.output
        first = srv.stats.requests
        spent = spent_in_run(out)
        assert first > 0 and spent >= 0.001
        events = [json.loads(ln) for ln in (out / "events.jsonl").read_text().splitlines()]
        assert sum(e["live_calls"] for e in events if e["event"] == "spend") > 0
        r = _cli(*args, "--max-cost", "0.001")
        assert r.exit_code == exitcodes.BUDGET, r.output
        assert "stopped:" in r.output and "spent in this run" in r.output
        # no request reached the server; the cassette may replay what the first one recorded
        assert srv.stats.requests == first
        assert spent_in_run(out) == pytest.approx(spent)
        r = _cli(*args, "--max-cost", "5")  # a larger budget continues and completes
        assert r.exit_code == 0, r.output
        assert srv.stats.requests > first
    assert spent_in_run(out) > spent
    assert json.loads((out / "report.json").read_text())["ranking"]
