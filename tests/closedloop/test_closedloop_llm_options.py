"""Every closed-loop command has ``harness run``'s LLM options (issue 30): the endpoint check
(``--no-check``), ``--no-cache``, ``--strict-protocol``, ``--concurrency`` and the dry run,
against the fake server on loopback. ``humanai`` plays 432 games per LLM policy (about 100 s
against the fake server at one request in flight), too slow for the suite three times over: it
is tested for the endpoint check, the dry run and ``--concurrency`` (the plan's time) only."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from harness import exitcodes
from harness.testing.fake_server import FakeServer, Reply
from harness.testing.registry import write_registry

KEY_ENV = "HARNESS_TEST_CLOSEDLOOP_KEY"


def _registry(path: Path, base_url: str, key_env: str | None = None) -> Path:
    return write_registry(path, base_url, name="fake-a", litellm_model="openai/fake-a",
                          prices=(1.0, 2.0), key_env=key_env)


def _cli(*args):
    from harness.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


def test_a_rejected_key_refuses_every_closed_loop_command_before_any_game(tmp_path,
                                                                          monkeypatch):
    monkeypatch.setenv(KEY_ENV, "sk-wrong-key-123456")
    with FakeServer(require_key="sk-right-key-123456") as srv:
        reg = _registry(tmp_path / "models.yaml", srv.base_url, KEY_ENV)
        common = ["--registry", reg, "--cassettes", tmp_path / "cas"]
        for args in (["match", "llm:fake-a/base", "hold", "--games", "1"],
                     ["tournament", "llm:fake-a/base", "hold", "--games", "1", "--out",
                      tmp_path / "t"],
                     ["humanai", "llm:fake-a/base", "--out", tmp_path / "h"]):
            r = _cli(*args, *common)
            assert r.exit_code == exitcodes.USAGE, r.output
            assert "key rejected" in r.output and "sk-wrong" not in r.output
        chats = srv.stats.by_model.get("fake-a", 0)
        assert chats == 0  # the check lists /models only: no game, no paid call
        assert not (tmp_path / "t").exists() and not (tmp_path / "h").exists()
        # --no-check: no endpoint check; the game's calls fail on the key instead
        r = _cli("match", "llm:fake-a/base", "hold", "--games", "1", "--no-check", *common)
        assert "key rejected" not in r.output


def _decisions(out: Path) -> list[dict]:
    return [json.loads(x) for x in (out / "decisions.jsonl").read_text().splitlines()]


def test_no_cache_strict_protocol_and_concurrency_reach_the_closed_loop(tmp_path):
    with FakeServer(policy=lambda _m: Reply("I will go at 1.5 m/s.")) as srv:
        reg = _registry(tmp_path / "models.yaml", srv.base_url)
        base = ["tournament", "llm:fake-a/base", "hold", "--games", "2", "--no-self-play",
                "--conditions", "paper", "--registry", reg, "--quiet",
                "--concurrency", "1"]
        r = _cli(*base, "--out", tmp_path / "a", "--cassettes", tmp_path / "c1")
        assert r.exit_code == 0, r.output
        calls = srv.stats.requests
        assert calls > 0 and srv.stats.max_in_flight == 1  # --concurrency 1 held
        loose = _decisions(tmp_path / "a")
        assert loose and all(d["target_speed"] == 1.5 for d in loose)
        # the same prompts again: the response cache answers them ...
        r = _cli(*base, "--out", tmp_path / "b", "--cassettes", tmp_path / "c2")
        assert r.exit_code == 0, r.output
        assert srv.stats.requests == calls
        # ... unless --no-cache; --strict-protocol reads only bare numbers
        r = _cli(*base, "--out", tmp_path / "c", "--cassettes", tmp_path / "c3", "--no-cache",
                 "--strict-protocol")
        assert r.exit_code == 0, r.output
        assert srv.stats.requests > calls
    strict = _decisions(tmp_path / "c")
    assert strict and all(d["target_speed"] is None and d["violation"] for d in strict)


def _targets(games_dir: Path) -> set[str]:
    """The pedestrian's target speeds of a ``match --out`` data set (frames.csv)."""
    import csv

    with (games_dir / "frames.csv").open() as f:
        return {r["ped_target"] for r in csv.DictReader(f)}


def test_no_cache_strict_protocol_concurrency_and_dry_run_reach_match(tmp_path):
    with FakeServer(policy=lambda _m: Reply("I will go at 1.5 m/s.")) as srv:
        reg = _registry(tmp_path / "models.yaml", srv.base_url)
        base = ["match", "llm:fake-a/base", "hold", "--games", "1", "--registry", reg,
                "--concurrency", "1"]
        r = _cli(*base, "--dry-run", "--out", tmp_path / "dry", "--cassettes", tmp_path / "c0")
        assert r.exit_code == 0, r.output
        assert srv.stats.requests == 0 and not (tmp_path / "dry").exists()
        assert not (tmp_path / "c0").exists()  # the dry run writes nothing
        # one seat, at most 120 decisions (0.5 s to the 60 s limit)
        assert "1 games planned, at most 120 LLM calls" in r.output
        r = _cli(*base, "--out", tmp_path / "a", "--cassettes", tmp_path / "c1")
        assert r.exit_code == 0, r.output
        calls = srv.stats.requests
        assert calls > 0 and srv.stats.max_in_flight == 1  # --concurrency 1 held
        assert _targets(tmp_path / "a" / "llm~fake-a+base--hold") == {"1.5"}
        # the same prompts again: the response cache answers them ...
        r = _cli(*base, "--out", tmp_path / "b", "--cassettes", tmp_path / "c2")
        assert r.exit_code == 0, r.output
        assert srv.stats.requests == calls
        # ... unless --no-cache; --strict-protocol reads only bare numbers, so the
        # pedestrian keeps its initial speed's target instead of 1.5
        r = _cli(*base, "--out", tmp_path / "c", "--cassettes", tmp_path / "c3", "--no-cache",
                 "--strict-protocol")
        assert r.exit_code == 0, r.output
        assert srv.stats.requests > calls
    assert "1.5" not in _targets(tmp_path / "c" / "llm~fake-a+base--hold")


def test_dry_run_and_concurrency_reach_humanai(tmp_path):
    from harness.closedloop.humanai import humanai_games

    with FakeServer() as srv:
        reg = _registry(tmp_path / "models.yaml", srv.base_url)
        base = ["humanai", "llm:fake-a/base", "--registry", reg, "--cassettes",
                tmp_path / "cas", "--out", tmp_path / "h", "--dry-run"]
        r = _cli(*base)
        assert r.exit_code == 0, r.output
        games = humanai_games(1)
        assert f"{games} games planned, at most {games * 120:,} LLM calls" in r.output
        wide = r.output
        r = _cli(*base, "--concurrency", "1")
        assert r.exit_code == 0, r.output
        assert srv.stats.requests == 0
    assert not (tmp_path / "h").exists() and not (tmp_path / "cas").exists()
    # the plan's time is the calls over the requests in flight: one at a time is slower
    assert _est_time(r.output) > _est_time(wide)


def _est_time(output: str) -> float:
    """The dry run's estimated time of the llm: condition, in seconds."""
    import re

    line = next(ln for ln in output.splitlines() if ln.startswith("│ llm:fake-a/base"))
    value, unit = re.findall(r"([\d.]+) (s|min|h)\s*│", line)[-1]
    return float(value) * {"s": 1, "min": 60, "h": 3600}[unit]
