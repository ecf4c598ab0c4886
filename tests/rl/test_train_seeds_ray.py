"""`harness rl train --seeds 0,1 --backend ray`: one Ray task per seed on a local instance;
each agent is the one a local `--seed K` run trains (same weights). Skipped without Ray."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from harness.commands.rl import app as rl_app

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'harness[ray]'): "
                          "the --backend ray test needs it")


def test_seeds_on_ray_train_the_local_agents(tmp_path, student, monkeypatch):
    from harness.openloop.raybackend import ray_init

    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    common = ["--reward", "base", "--steps", "256", "--init", str(student),
              "--opponents", "robot-neutral", "--checkpoint-every", "1"]
    local = CliRunner().invoke(rl_app, ["train", *common, "--seed", "1",
                                        "--out", str(tmp_path / "local")])
    assert local.exit_code == 0, local.output
    if ray.is_initialized():
        ray.shutdown()
    ray_init(num_cpus=2)
    try:
        r = CliRunner().invoke(rl_app, ["train", *common, "--seeds", "0,1", "--backend", "ray",
                                        "--out", str(tmp_path / "ray")])
    finally:
        ray.shutdown()
    assert r.exit_code == 0, r.output

    def sha(d):
        return json.loads((d / "metadata.json").read_text())["weights_sha256"]

    assert sha(tmp_path / "ray" / "seed-1") == sha(tmp_path / "local")
    assert sha(tmp_path / "ray" / "seed-0") != sha(tmp_path / "local")
    bad = CliRunner().invoke(rl_app, ["train", *common, "--seeds", "0,x",
                                      "--out", str(tmp_path / "bad")])
    assert bad.exit_code != 0 and "--seeds" in bad.output
