"""Fig. S12 metrics (per-update rows, moving average, CSV, figure) and the rl: registry kind."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from harness.commands.rl import app as rl_app
from harness.policies import UnknownPolicy, resolve
from harness.rl.metrics import (
    COLUMNS,
    UpdateMetrics,
    append_row,
    moving_average,
    read_rows,
    truncate_rows,
)


def test_update_metrics_means_steps_and_ended_episodes():
    m = UpdateMetrics()
    m.add({"p_col": 0.2, "svo_sum": 80.0, "cum_entropy": 1.0}, 0.5, False)
    m.add({"p_col": 0.4, "svo_sum": 100.0, "cum_entropy": 2.0, "score": 90.0,
           "outcome": "ped_first"}, -0.5, True)
    m.add({"p_col": 0.0, "svo_sum": 90.0, "cum_entropy": 0.1}, 1.0, False)
    m.add({"p_col": 1.0, "svo_sum": 60.0, "cum_entropy": 4.0, "score": -150.0,
           "outcome": "collision"}, 0.0, True)
    r = m.row(7, 2048, 12.5)
    assert r["collision_probability"] == pytest.approx((0.2 + 0.4 + 0.0 + 1.0) / 4)
    assert r["svo_sum"] == pytest.approx((80 + 100 + 90 + 60) / 4)
    assert r["cum_entropy"] == pytest.approx((2.0 + 4.0) / 2)  # totals of the ended games
    assert r["score"] == pytest.approx(-30.0) and r["collision_share"] == 0.5
    assert r["episodes"] == 2 and r["reward"] == pytest.approx(0.25)
    m.reset()
    r = m.row(8, 2304, 13.0)
    assert math.isnan(r["score"]) and r["episodes"] == 0


def test_moving_average_is_trailing_and_skips_gaps():
    v = [1.0, 2.0, math.nan, 4.0, 5.0]
    ma = moving_average(v, window=2)
    # windows: [1], [1,2], [2,nan], [nan,4], [4,5]
    assert np.allclose(ma, [1.0, 1.5, 2.0, 4.0, 4.5])
    assert np.isnan(moving_average([math.nan, math.nan], 50)).all()
    assert np.allclose(moving_average(np.arange(100.0))[-1], np.arange(50, 100).mean())


def test_csv_roundtrip_truncate_and_bad_rows(tmp_path):
    p = tmp_path / "training.csv"
    m = UpdateMetrics()
    for u in range(4):
        m.add({"p_col": 0.1 * u, "svo_sum": 90.0}, 0.0, False)
        append_row(p, m.row(u, 256 * (u + 1), float(u)))
        m.reset()
    rows = read_rows(p)
    assert [r["update"] for r in rows] == [0, 1, 2, 3] and math.isnan(rows[0]["score"])
    truncate_rows(p, 2)
    assert [r["update"] for r in read_rows(p)] == [0, 1]
    p.write_text(",".join(COLUMNS) + "\n" + "0,256,x" + "," * (len(COLUMNS) - 3) + "\n")
    with pytest.raises(ValueError, match="training.csv, line 2"):
        read_rows(p)


def test_figure_command_draws_several_agents(tmp_path):
    for name, pc in (("base", 0.15), ("hsn", 0.05)):
        d = tmp_path / name
        d.mkdir()
        m = UpdateMetrics()
        for u in range(60):
            m.add({"p_col": pc, "svo_sum": 90.0, "cum_entropy": 2.5, "score": 80.0,
                   "outcome": "ped_first"}, 0.0, True)
            append_row(d / "training.csv", m.row(u, 256 * (u + 1), float(u)))
            m.reset()
        (d / "metadata.json").write_text(json.dumps({"name": f"RL-{name}", "reward": name,
                                                     "entropy_threshold": 5.27,
                                                     "synthetic": True}))
    out = tmp_path / "s12.png"
    r = CliRunner().invoke(rl_app, ["figure", str(tmp_path / "base"), str(tmp_path / "hsn"),
                                    "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert out.stat().st_size > 10_000
    r = CliRunner().invoke(rl_app, ["figure", str(tmp_path), "--out", str(out)])
    assert r.exit_code == 2 and "no training.csv" in r.output


def test_rl_kind_errors_name_the_problem(tmp_path):
    with pytest.raises(UnknownPolicy, match="no such directory"):
        resolve(f"rl:{tmp_path / 'nothing'}")
    with pytest.raises(UnknownPolicy, match="expected rl:<agent directory>"):
        resolve("rl:")
    d = tmp_path / "agent"
    d.mkdir()
    with pytest.raises(FileNotFoundError, match="missing weights.npz"):
        resolve(f"rl:{d}")


def test_rl_agent_weights_are_checked_against_metadata(tmp_path):
    import torch

    from harness.policies.rl import load_rl_agent, make_rl_net, weights_hash
    from harness.policies.student_net import MinMaxScaler

    d = tmp_path / "agent"
    d.mkdir()
    torch.manual_seed(0)
    net = make_rl_net()
    np.savez_compressed(d / "weights.npz", **{k: v.detach().numpy() for k, v in
                                              net.state_dict().items()})
    MinMaxScaler(np.zeros(9, np.float32), np.ones(9, np.float32)).save(d / "scaler.json")
    (d / "metadata.json").write_text(json.dumps({"weights_sha256": weights_hash(
        d / "weights.npz")}))
    pol = load_rl_agent(d)
    assert pol.output == "action" and pol.interval == 1 and not pol.needs_outcomes
    (d / "metadata.json").write_text(json.dumps({"weights_sha256": "0" * 64}))
    with pytest.raises(ValueError, match="does not match"):
        load_rl_agent(d)
    np.savez_compressed(d / "weights.npz", lstm=np.zeros(3, np.float32))
    (d / "metadata.json").write_text("{}")
    with pytest.raises(ValueError, match="do not fit the architecture"):
        load_rl_agent(d)


def test_shipped_agents_resolve_by_name_even_beside_a_same_named_directory(tmp_path,
                                                                          monkeypatch):
    """rl:base / rl:hsn are the shipped RL-Base / RL-HSN (Supp. Note 7), whatever the working
    directory holds; rl:./base is the local directory."""
    from harness.policies import resolve
    from harness.policies.rl import AGENTS_DIR, agent_dir

    monkeypatch.chdir(tmp_path)
    (tmp_path / "base").mkdir()
    assert agent_dir("base") == AGENTS_DIR / "base"
    assert agent_dir("./base") == Path("./base")
    for name, label in (("base", "RL-Base"), ("hsn", "RL-HSN")):
        pol = resolve(f"rl:{name}")
        assert pol.metadata["name"] == label and pol.metadata["synthetic"] is True
        assert pol.metadata["steps"] == 256_000


def test_figure_of_the_shipped_agents_by_name_into_a_new_directory(tmp_path):
    out = tmp_path / "new" / "fig_s12.png"
    r = CliRunner().invoke(rl_app, ["figure", "base", "hsn", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = CliRunner().invoke(rl_app, ["figure", "nosuch", "--out", str(out)])
    assert r.exit_code != 0 and "nosuch" in r.output
