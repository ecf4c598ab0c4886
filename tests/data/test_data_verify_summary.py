"""verify (re-simulation against the recording) and summary (Methods 4.1, Results 2.3)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from harness.commands.data import app
from harness.data import (
    condition_levels,
    contingency_test,
    dataset_from_actions,
    game_table,
    load_dataset,
    population_summary,
    random_policy_dataset,
    verify_dataset,
    write_dataset,
)
from harness.game import LEVELS

runner = CliRunner()


@pytest.fixture
def data_dir(tmp_path):
    return write_dataset(random_policy_dataset(30, seed=5), tmp_path / "ok")


def _edit_frames(d, fn):
    lines = (d / "frames.csv").read_text().splitlines()
    lines = fn(lines)
    (d / "frames.csv").write_text("\n".join(lines) + "\n")


def test_verify_clean(data_dir):
    rep = verify_dataset(load_dataset(data_dir))
    assert rep.ok and rep.n_games == 30
    assert rep.checked == ["terminal_frame", "ped_x", "ped_v", "veh_y", "veh_v"]
    r = runner.invoke(app, ["verify", str(data_dir)])
    assert r.exit_code == 0, r.output
    assert "OK" in r.output and "SYNTHETIC" in r.output


def test_verify_catches_tampered_state(data_dir):
    def tamper(lines):
        head = lines[0].split(",")
        col = head.index("veh_y")
        parts = lines[11].split(",")  # game g00000, frame 10
        parts[col] = f"{float(parts[col]) + 0.01:.6f}"
        lines[11] = ",".join(parts)
        # a rounding-size change elsewhere is within tolerance
        parts = lines[12].split(",")
        parts[col] = f"{float(parts[col]) + 2e-6:.6f}"
        lines[12] = ",".join(parts)
        return lines

    _edit_frames(data_dir, tamper)
    rep = verify_dataset(load_dataset(data_dir))
    assert not rep.ok
    assert [(m.game_id, m.what, m.column, m.frame) for m in rep.mismatches] == \
        [("g00000", "state", "veh_y", 10)]
    r = runner.invoke(app, ["verify", str(data_dir)])
    assert r.exit_code == 1
    assert "g00000" in r.output and "veh_y" in r.output


def test_verify_catches_wrong_terminal_frame(data_dir):
    ds = load_dataset(data_dir)
    last_row_of_first = int(ds.offsets[1])  # line index of g00000's terminal frame (1-based+1)

    _edit_frames(data_dir, lambda lines: lines[:last_row_of_first] + lines[last_row_of_first + 1:])
    rep = verify_dataset(load_dataset(data_dir))
    assert [m.what for m in rep.mismatches] == ["terminal_frame"]
    m = rep.mismatches[0]
    assert m.game_id == "g00000"
    assert m.recorded == int(ds.n_frames[0]) - 2
    assert m.simulated == int(ds.n_frames[0]) - 1


def test_verify_catches_extra_frame_after_end(tmp_path):
    ds = random_policy_dataset(3, seed=2)
    d = write_dataset(ds, tmp_path / "x", include_states=False)
    end = int(ds.offsets[1])  # data line index after g00000's last row

    def add(lines):
        last = lines[end].split(",")
        extra = [last[0], str(int(last[1]) + 1), "hold", "hold"]
        return lines[:end + 1] + [",".join(extra)] + lines[end + 1:]

    _edit_frames(d, add)
    rep = verify_dataset(load_dataset(d))
    assert [(m.game_id, m.what) for m in rep.mismatches] == [("g00000", "terminal_frame")]


def test_verify_compares_recorded_outcome_and_scores(tmp_path):
    ds = random_policy_dataset(6, seed=4)
    t = game_table(ds)
    ds.meta["outcome"] = t.outcome.copy()
    ds.meta["ped_score"] = np.array([f"{x:.2f}" for x in t.ped_score], dtype=object)
    ds.meta["veh_score"] = np.array([f"{x:.4f}" for x in t.veh_score], dtype=object)
    d = write_dataset(ds, tmp_path / "o")
    assert verify_dataset(load_dataset(d), score_tol=0.01).ok
    ds.meta["outcome"][2] = "collision" if t.outcome[2] != "collision" else "ped_first"
    ds.meta["veh_score"][4] = "12345"
    d = write_dataset(ds, tmp_path / "o2")
    rep = verify_dataset(load_dataset(d), score_tol=0.01)
    assert [(m.game_id, m.what) for m in rep.mismatches] == \
        [("g00002", "outcome"), ("g00004", "veh_score")]


# --- summary -----------------------------------------------------------------------------------


def test_contingency_against_hand_computation():
    # rows: 3 levels x 20 games; observed [[10,5,5],[5,10,5],[5,5,10]], expected 20/3 each:
    # chi2 = 3 * (10/3)^2 / (20/3) + 6 * (5/3)^2 / (20/3) = 5 + 2.5 = 7.5, V = sqrt(7.5 / 120)
    table = [[10, 5, 5], [5, 10, 5], [5, 5, 10]]
    outs = ("ped_first", "veh_first", "collision")
    levels, outcomes = [], []
    for lv, row in zip(LEVELS, table, strict=True):
        for o, k in zip(outs, row, strict=True):
            levels += [lv] * k
            outcomes += [o] * k
    levels += ["balanced"] * 4
    outcomes += ["timeout"] * 4  # left out
    r = contingency_test(levels, outcomes, "position")
    assert r.chi2 == pytest.approx(7.5)
    assert r.dof == 4 and r.n == 60
    assert r.cramers_v == pytest.approx(0.25)
    from scipy.stats import chi2

    assert r.p_value == pytest.approx(chi2.sf(7.5, 4))
    assert r.table == table and r.rows == list(LEVELS)
    # 2 x 3 (orientation): dof 2
    r2 = contingency_test(["h"] * 30 + ["v"] * 30, ["ped_first", "veh_first"] * 15 +
                          ["ped_first"] * 20 + ["collision"] * 10)
    assert r2.dof == 2
    assert contingency_test(["h"] * 5, ["ped_first"] * 5) is None


def _hand_set():
    """9 games ending on frame 1: ped_first (ped at 2.45), veh_first (veh at 4.9), collision."""
    kinds = {"P": (2.45, -30.0, 3.0, 3.0), "V": (-15.0, 4.9, 1.5, 6.0), "C": (0.0, 0.0, 0.0, 0.0)}
    plan = ["P", "P", "V", "V", "V", "C", "P", "C", "V"]
    px, vy, pv, vv = (np.array([kinds[k][j] for k in plan]) for j in range(4))
    acts = np.zeros((len(plan), 2), dtype=np.int8)
    meta = {"position_condition": np.array(["balanced"] * 3 + ["vehicle-advantaged"] * 3 +
                                           ["pedestrian-advantaged"] * 3, dtype=object)}
    return plan, dataset_from_actions(px, vy, pv, vv, acts, acts, meta=meta, name="hand")


def test_summary_hand_set():
    plan, ds = _hand_set()
    t = game_table(ds)
    expect = {"P": "ped_first", "V": "veh_first", "C": "collision"}
    assert t.outcome.tolist() == [expect[k] for k in plan]
    assert t.category.tolist() == [{"P": "C2", "V": "C1", "C": "C7"}[k] for k in plan]
    np.testing.assert_allclose(t.duration_s, 0.05)
    s = population_summary(ds)
    assert s.n_games == 9 and s.synthetic is False and s.name == "hand"
    assert s.outcome_shares == pytest.approx({"ped_first": 3 / 9, "veh_first": 4 / 9,
                                              "collision": 2 / 9})
    assert s.category_shares["C1"] == pytest.approx(4 / 9)
    assert s.category_shares["C3"] == 0.0
    ped = {"P": 100, "V": 50, "C": -150}
    veh = {"P": 50, "V": 100, "C": -100}
    assert s.ped_score_mean == pytest.approx(np.mean([ped[k] for k in plan]))
    assert s.veh_score_mean == pytest.approx(np.mean([veh[k] for k in plan]))
    assert s.duration_mean_s == pytest.approx(0.05) and s.duration_sd_s == pytest.approx(0.0)
    # position: balanced P P V | vehicle-adv V V C | pedestrian-adv P C V
    obs = np.array([[1, 1, 1], [2, 1, 0], [0, 2, 1]])  # rows in LEVELS order: ped, bal, veh
    e = obs.sum(1, keepdims=True) * obs.sum(0, keepdims=True) / obs.sum()
    chi2 = float(((obs - e) ** 2 / e).sum())
    assert s.tests["position"].table == obs.tolist()
    assert s.tests["position"].chi2 == pytest.approx(chi2)
    assert s.tests["position"].cramers_v == pytest.approx(np.sqrt(chi2 / (9 * 2)))
    assert s.tests["orientation"] is None  # no orientation column


def test_levels_derived_from_state_when_absent():
    rng = np.random.default_rng(0)
    ds = random_policy_dataset(27, seed=0)
    truth_p = ds.meta.pop("position_condition")
    truth_s = ds.meta.pop("speed_condition")
    ds.ped_x0 = ds.ped_x0 + rng.uniform(-0.3, 0.3, 27)
    ds.veh_v0 = ds.veh_v0 + rng.uniform(-0.2, 0.2, 27)
    assert condition_levels(ds, "position").tolist() == truth_p.tolist()
    assert condition_levels(ds, "speed").tolist() == truth_s.tolist()
    ds.meta["speed_condition"] = np.array(["custom"] + [""] * 26, dtype=object)
    lv = condition_levels(ds, "speed")
    assert lv[0] == "custom" and lv[1:].tolist() == truth_s[1:].tolist()


def test_summary_cli(data_dir):
    r = runner.invoke(app, ["summary", str(data_dir), "--json"])
    assert r.exit_code == 0, r.output
    lines = [json.loads(x) for x in r.output.strip().splitlines()]
    assert len(lines) == 31
    assert set(lines[0]) == {"game_id", "outcome", "ped_score", "veh_score", "duration_s",
                             "category", "abandoned"}
    assert lines[0]["abandoned"] is False
    summ = lines[-1]["summary"]
    assert summ["n_games"] == 30 and summ["synthetic"] is True and summ["n_abandoned"] == 0
    assert summ["tests"]["position"]["dof"] == 4
    assert summ["tests"]["orientation"]["dof"] == 2
    r = runner.invoke(app, ["summary", str(data_dir)])
    assert r.exit_code == 0 and "χ²(4)" in r.output and "SYNTHETIC" in r.output


def test_cli_format_error_exit_code(tmp_path):
    (tmp_path / "games.csv").write_text("game_id\n")
    (tmp_path / "frames.csv").write_text("")
    r = runner.invoke(app, ["verify", str(tmp_path)])
    assert r.exit_code == 2
