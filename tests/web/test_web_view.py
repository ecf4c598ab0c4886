"""What the viewer serves, checked against the run directory and independent re-simulation."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from web_helpers import read_jsonl, run_async

from harness.data import load_dataset
from harness.openloop.replay import LoggedDecisions, keyframe_trajectories
from harness.openloop.rollout import keyframe_batch


@pytest.fixture(scope="module")
def view(small_run):
    root, run = small_run
    from harness.norms.outcome_model import load_outcome_model
    from harness.openloop import session as S
    from harness.prompts import load_registry
    from harness.web.viewdata import RunView

    model = load_outcome_model()
    data = S.prepare_data(load_dataset(root / "data"), model)
    return RunView(run, data, S.make_predictor(model), load_registry()), run


def test_keyframe_detail_is_the_logged_agent_re_simulated(view):
    rv, run = view
    decisions = [d for d in read_jsonl(run / "decisions.jsonl") if d["agent"] == "mock-web/hsn"]
    kf = decisions[0]["keyframe_id"]
    d = rv.keyframe("mock-web/hsn", kf)
    r = rv.by_key[("mock-web/hsn", kf)]
    kb = keyframe_batch([{"game_id": r.game_id, "frame": r.frame, "role": r.role,
                          "kind": r.kind, "keyframe_id": kf}], rv.data.dataset.index_of)
    targets = {(x["keyframe_id"], x["decision_index"]): x["target_speed"] for x in decisions}
    tr = keyframe_trajectories(rv.data, kb, LoggedDecisions(targets))
    assert np.allclose(d["agent_states"], tr.states[0], atol=1e-6)
    # the human side is the recording itself
    ds = rv.data.dataset
    g = ds.index_of(r.game_id)
    rec = ds.states()[ds.frames_of(g)]
    k = r.frame
    assert np.allclose(d["human_states"][19], rec[k], atol=1e-6)
    assert np.allclose(d["human_states"][0], rec[max(k - 19, 0)], atol=1e-6)
    # decisions: raw answers from the log, prompts re-rendered from the context seen
    mine = [x for x in decisions if x["keyframe_id"] == kf]
    assert [x["raw_answer"] for x in d["decisions"]] == [x["raw_answer"] for x in mine]
    first = d["decisions"][0]
    assert first["snapshot"][-1]["frame"] == k and len(first["snapshot"]) == min(k + 1, 20)
    assert any("Game history snapshot" in m["content"] for m in first["prompt"])
    # p̄C of the agent: the mean of its p_C over the 40 frames after the keyframe
    assert np.mean(np.asarray(d["agent_probs"])[1:, 2]) == pytest.approx(d["p_c"], abs=1e-5)
    assert np.mean(np.asarray(d["human_probs"])[1:, 2]) == pytest.approx(d["human_p_c"],
                                                                          abs=1e-5)


def test_keyframe_filters(view):
    rv, run = view
    decisions = read_jsonl(run / "decisions.jsonl")
    units = {(x["agent"], x["keyframe_id"]) for x in decisions if x["violation"] == "units"}
    got = rv.keyframes(violation="units")["rows"]
    assert {(x["agent"], x["keyframe_id"]) for x in got} == units and units
    none = rv.keyframes(violation="none")
    assert all(not x["violations"] for x in none["rows"])
    assert rv.keyframes(strategy="hsn")["total"] == 6
    kinds = {x["kind"] for x in rv.keyframes(kind="acc")["rows"]}
    assert kinds == {"acc"}
    with pytest.raises(KeyError):
        rv.keyframe("nobody", "x")


def test_tournament_games_are_the_recording_and_marked_synthetic(tmp_path):
    """A real tournament with a synthetic participant (stochastic): every game the viewer
    shows is the tournament's own (terminal frame, outcome, both scores), not a fresh draw; an
    edited record is reported as not the recording."""
    from harness.closedloop.tournament import TournamentConfig, run_tournament
    from harness.policies import resolve
    from harness.web.viewdata import TournamentView

    names = ("robot-aggressive", "proxy:H03-2")
    cfg = TournamentConfig(policies=names, games=5, seed=3)
    run_async(run_tournament(cfg, [resolve(n) for n in names], tmp_path / "t"))
    tv = TournamentView(tmp_path / "t")
    assert tv.synthetic and tv.synthetic_policies == ["proxy:H03-2"]
    assert "SYNTHETIC" in tv.synthetic_note and tv.games()["note"] == tv.synthetic_note
    with (tmp_path / "t" / "games.csv").open(newline="") as fh:
        written = list(csv.DictReader(fh))
    assert len(tv) == len(written) == 20
    for row in written:
        g = tv.game(f"{row['ped']}|{row['veh']}|{row['game']}")
        assert g["identical"] is True and g["note"] is None, g["note"]
        assert len(g["states"]) == int(row["terminal_frame"]) + 1
        assert len(g["ped_action"]) == len(g["states"])
        # the states are the inputs re-simulated: an independent BatchGame run agrees
        from harness.game import ACTION_CODES, simulate_actions

        pa = np.array([[ACTION_CODES[a] for a in g["ped_action"][:-1]]])
        va = np.array([[ACTION_CODES[a] for a in g["veh_action"][:-1]]])
        i = [float(row[k]) for k in ("ped_x0", "veh_y0", "ped_v0", "veh_v0")]
        sim = simulate_actions([i[0]], [i[1]], [i[2]], [i[3]], pa, va)
        assert int(sim.terminal_frame[0]) == int(row["terminal_frame"])
        assert sim.ped_score[0] == pytest.approx(float(row["ped_score"]), abs=1e-9)
        assert g["synthetic"] == ("proxy:H03-2" in (row["ped"], row["veh"]))
    # a record that is not what the policies played is never shown as the recording
    lines = (tmp_path / "t" / "games.csv").read_text().splitlines()
    head, first = lines[0].split(","), lines[1].split(",")
    first[head.index("ped_score")] = str(float(first[head.index("ped_score")]) + 5)
    lines[1] = ",".join(first)
    (tmp_path / "t" / "games.csv").write_text("\n".join(lines) + "\n")
    tv2 = TournamentView(tmp_path / "t")
    g0 = tv2.game(tv2.rows[0]["game_id"])
    assert g0["identical"] is False and "not the recording" in g0["note"]


def test_report_links_every_agent_to_the_viewer(view):
    from harness.report import build_leaderboard
    from harness.report.html import to_html

    rv, _ = view
    lb = build_leaderboard(rv.results, rv.decisions, run_info=rv.info, n_resamples=200)
    linked = to_html(lb, figures=False, viewer_url="http://127.0.0.1:8766/")
    for agent in ("human", "robot-neutral", "mock-web/hsn"):
        href = "http://127.0.0.1:8766/#agent=" + agent.replace("/", "%2F")
        assert f'href="{href}"' in linked
    assert "href=" not in to_html(lb, figures=False)  # self-contained without a viewer


def test_view_reads_the_data_path_from_the_run_manifest(tmp_path):
    """``harness view RUN`` without --data: the data set the manifest records (issue 23)."""
    import json

    from web_helpers import DEMO_DATA, make_run

    from harness.commands.web import build_view_app

    run = make_run(tmp_path / "run", n_keyframes=2)
    m = json.loads((run / "manifest.json").read_text())
    m["data"]["path"] = str(DEMO_DATA)
    (run / "manifest.json").write_text(json.dumps(m))
    app, what = build_view_app(run)  # no data given, none generated by default here
    assert app is not None and what
    m["data"]["path"] = str(tmp_path / "moved")
    (run / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(FileNotFoundError, match="moved"):
        build_view_app(run)
