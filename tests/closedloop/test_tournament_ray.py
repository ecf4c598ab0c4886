"""``harness tournament --backend ray`` on a local Ray instance: every pairing a Ray task, the
tournament directory the same as a local run's. Skipped when Ray is not installed."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'harness[ray]'): "
                          "the --backend ray test needs it")

POLICIES = ["hold", "robot-yielding", "proxy:H01-1", "student:h1-2"]


def test_ray_tournament_writes_the_local_games(tmp_path, monkeypatch):
    from harness.cli import app
    from harness.openloop.raybackend import ray_init

    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    args = ["tournament", *POLICIES, "--games", "3", "--quiet"]
    local = CliRunner().invoke(app, [*args, "--out", str(tmp_path / "local")])
    assert local.exit_code == 0, local.output
    if ray.is_initialized():
        ray.shutdown()
    ray_init(num_cpus=2)
    try:
        r = CliRunner().invoke(app, [*args, "--backend", "ray", "--out", str(tmp_path / "ray")])
        assert r.exit_code == 0, r.output
        llm = CliRunner().invoke(app, ["tournament", "hold", "llm:mock-cautious/base",
                                       "--games", "1", "--backend", "ray", "--offline",
                                       "--out", str(tmp_path / "llm")])
    finally:
        ray.shutdown()
    games = (tmp_path / "ray" / "games.csv").read_text()
    assert games == (tmp_path / "local" / "games.csv").read_text()
    assert len(games.splitlines()) == 1 + 16 * 3  # 4 x 4 ordered pairings, self-play included
    assert llm.exit_code == 2 and "LLM policies" in llm.output
