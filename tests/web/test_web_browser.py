"""The game and the viewer in a real browser (Debian's chromium, headless, via Playwright).

The play tests run the server's clock faster (``Timing.speed``; the recorded game is the same
frame by frame) and shorten the countdown and the breaks, so that a ~6 s game lasts ~2 s.
"""

from __future__ import annotations

import io
import time

import numpy as np
import pytest
from web_helpers import read_jsonl

from harness.data import load_dataset, verify_dataset
from harness.data.summary import game_table
from harness.game import ACC, DEC
from harness.web.live import Timing
from harness.web.modes import PairMode, PlayContext, SoloMode
from harness.web.protocol import ProtocolMode, Trial, human_human_trials
from harness.web.recorder import DataRecorder
from harness.web.server import play_app

FAST = Timing(speed=3.0, countdown_s=0.3, feedback_s=1.5, break_s=0.6)


def _context(tmp_path, seed=0, timing=FAST):
    return PlayContext(DataRecorder(tmp_path / "data"), timing, seed=seed, session="test")


def _press(page, key, seconds):
    page.keyboard.down(key)
    time.sleep(seconds)
    page.keyboard.up(key)


def test_a_whole_game_with_key_presses_re_simulates_and_scores_as_shown(tmp_path, serve, pages):
    ctx = _context(tmp_path, seed=3)
    srv = serve(play_app(SoloMode(ctx, "robot-neutral", "ped")))
    page = pages.new()
    page.goto(srv.url)
    page.fill("#name", "tester")
    page.click("#start")  # without agreeing to the recording: refused
    page.wait_for_selector("#error:has-text('recorded')")
    assert len(ctx.recorder.records) == 0
    page.check("#agree-record")
    page.click("#start")
    page.wait_for_selector("body[data-phase=play]")
    _press(page, "+", 0.5)
    time.sleep(0.15)
    _press(page, "-", 0.2)
    page.wait_for_selector("body[data-phase=feedback]", timeout=40_000)
    shown = float(page.get_attribute("#fb-score", "data-score"))
    frames_seen = page.evaluate("window.__frames")

    ds = load_dataset(tmp_path / "data")
    assert len(ds) == 1 and ds.synthetic is False
    assert verify_dataset(ds).mismatches == []
    tab = game_table(ds)
    assert shown == pytest.approx(float(tab.ped_score[0]), abs=0.01)
    assert ds.meta["ped_player"][0] == "tester" and ds.meta["veh_player"][0] == "robot-neutral"
    acts = ds.ped_action
    acc_frames, dec_frames = np.flatnonzero(acts == ACC), np.flatnonzero(acts == DEC)
    # 0.5 s of "+" at 3x = ~30 frames; 0.2 s of "-" = ~12 (loose: the machine is shared)
    assert acc_frames.size >= 10 and dec_frames.size >= 3
    assert acc_frames.max() < dec_frames.min()
    assert frames_seen >= ds.n_frames[0] - 5  # the page was sent (and drew) the whole game


def test_two_people_on_two_browsers_play_one_game(tmp_path, serve, pages):
    ctx = _context(tmp_path, seed=1)
    srv = serve(play_app(PairMode(ctx)))
    a, b = pages.new(), pages.new()
    for page, name in ((a, "alice"), (b, "bob")):
        page.goto(srv.url)
        page.fill("#name", name)
        page.check("#agree-record")
        page.click("#start")
    a.wait_for_selector("body[data-phase=play]")
    b.wait_for_selector("body[data-phase=play]")
    _press(a, "ArrowUp", 0.3)
    _press(b, "ArrowDown", 0.2)
    a.wait_for_selector("body[data-phase=feedback]", timeout=40_000)
    b.wait_for_selector("body[data-phase=feedback]", timeout=40_000)
    ds = load_dataset(tmp_path / "data")
    assert len(ds) == 1 and verify_dataset(ds).mismatches == []
    tab = game_table(ds)
    roles = {ds.meta["ped_player"][0]: "ped", ds.meta["veh_player"][0]: "veh"}
    assert set(roles) == {"alice", "bob"}
    for page, name in ((a, "alice"), (b, "bob")):
        score = tab.ped_score[0] if roles[name] == "ped" else tab.veh_score[0]
        assert float(page.get_attribute("#fb-score", "data-score")) == pytest.approx(score,
                                                                                   abs=0.01)
    act = {"ped": ds.ped_action, "veh": ds.veh_action}
    assert (act[roles["alice"]] == ACC).sum() >= 5
    assert (act[roles["bob"]] == DEC).sum() >= 3


def _register(page, member, gender="F", age_group="<30", consent=True):
    page.wait_for_selector("#register")
    page.select_option("#member", str(member))
    page.check(f"input[name=gender][value='{gender}']")
    page.check(f"input[name=age_group][value='{age_group}']")
    if consent:
        page.check("#agree")
    page.click("#register")


def test_a_protocol_session_survives_a_page_reload(tmp_path, serve, pages):
    # speed 2: the reload below must come back within the game, and the break must last
    # while three pages are checked in turn (a loaded machine is slow)
    ctx = _context(tmp_path, timing=Timing(speed=2.0, countdown_s=0.3, feedback_s=0.4,
                                           break_s=2.0))
    real = human_human_trials(group=1, seed=0)[:2]  # two trials of the real schedule
    trials = [Trial(t.number, k + 1, t.games) for k, t in enumerate(real)]
    mode = ProtocolMode(ctx, "human-human", 1, consent="Consent text for the test.",
                        practice=0, trials=trials)
    srv = serve(play_app(mode))
    people = [pages.new(900, 700) for _ in range(3)]
    for p in people:
        p.goto(srv.url)
    _register(people[0], 1, consent=False)  # consent is required
    people[0].wait_for_selector("#error:has-text('consent')")
    for m, p in enumerate(people, start=1):
        _register(p, m, gender="MF"[m % 2], age_group="<30" if m < 3 else ">=30")
    for p in people:
        p.wait_for_selector("#ready")
        p.click("#ready")
    first = people[0]
    first.wait_for_selector("body[data-phase=play]")
    title = first.text_content("#title")
    first.reload()  # mid-game
    first.wait_for_selector("body[data-screen=game]")
    assert first.text_content("#title") == title  # the same trial, not the registration
    for p in people:
        p.wait_for_selector("body[data-screen=break]", timeout=40_000)
    for p in people:
        p.wait_for_selector("body[data-screen=done]", timeout=40_000)
    ds = load_dataset(tmp_path / "data")
    assert sorted(ds.game_id) == sorted(g.game_id for t in trials for g in t.games)
    assert verify_dataset(ds).mismatches == [] and not ds.synthetic
    assert set(ds.meta["block"]) == {"1", "2"}
    players = set(ds.meta["ped_player"]) | set(ds.meta["veh_player"])
    assert {"H01-1", "H01-2", "H01-3"} <= players
    ctx.recorder.close()  # one writer per data directory: the session's server has stopped
    rec = DataRecorder(tmp_path / "data")
    assert sorted(rec.participants) == ["H01-1", "H01-2", "H01-3"]
    assert rec.participants["H01-3"]["cohort"] == "F>=30"
    mean = float(people[0].text_content("#mean-score"))
    tab = game_table(ds)
    mine = [tab.ped_score[i] if ds.meta["ped_player"][i] == "H01-1" else tab.veh_score[i]
            for i in range(len(ds)) if "H01-1" in (ds.meta["ped_player"][i],
                                                    ds.meta["veh_player"][i])]
    assert mean == pytest.approx(np.mean(mine), abs=0.005)
    assert people[0].text_content("#mean-score") == f"{np.mean(mine):.2f}"  # one format
    assert people[0].text_content("#total-score") == f"{np.sum(mine):.2f}"


# -- the viewer ----------------------------------------------------------------------------

def _blob(img: np.ndarray, rgb, tol=14):
    m = (np.abs(img[:, :, :3].astype(int) - np.array(rgb)) <= tol).all(axis=2)
    ys, xs = np.nonzero(m)
    assert xs.size > 4, f"no {rgb} pixels drawn"
    return xs.min(), xs.max(), ys.min(), ys.max()


def _to_px(canvas_attrs, x, y):
    k, ox, oy = (float(canvas_attrs[a]) for a in ("k", "ox", "oy"))
    u, v = (y, -x) if canvas_attrs["orientation"] == "vertical" else (x, y)
    return ox + k * u, oy - k * v


def _check_drawn(page, canvas_id, state):
    from PIL import Image

    loc = page.locator(canvas_id)
    attrs = loc.evaluate("c => ({...c.dataset})")
    img = np.asarray(Image.open(io.BytesIO(loc.screenshot())).convert("RGB"))
    border = 1  # the canvas's CSS border is part of the element's screenshot
    for (x, y), rgb in (((state[0], 0.0), (31, 111, 209)), ((0.0, state[2]), (198, 40, 40))):
        ex, ey = _to_px(attrs, x, y)
        x0, x1, y0, y1 = _blob(img, rgb)
        assert x0 - 2 <= ex + border <= x1 + 2 and y0 - 2 <= ey + border <= y1 + 2, \
            (canvas_id, rgb, (ex, ey), (x0, x1, y0, y1))
    return img


def test_view_shows_a_keyframes_animation(small_run, serve, pages):
    from harness.commands.web import build_view_app

    root, run = small_run
    app, _ = build_view_app(run, data=root / "data")
    srv = serve(app)
    decisions = read_jsonl(run / "decisions.jsonl")
    mine = [d for d in decisions if d["agent"] == "mock-web/hsn" and d["decision_index"] == 0]
    kf = mine[0]["keyframe_id"]
    page = pages.new(1400, 1000)
    page.goto(srv.url)
    page.wait_for_selector("body[data-view=leaderboard]")
    page.click("#board tbody tr[data-agent='mock-web/hsn']")
    page.wait_for_selector("body[data-view=keyframes]")
    page.click(f"#kflist tbody tr[data-kf='{kf}']")
    page.wait_for_selector("body[data-view=keyframe]")
    detail = page.evaluate(
        "async kf => (await (await fetch('/api/keyframe?agent=mock-web/hsn&keyframe_id='"
        " + encodeURIComponent(kf))).json())", kf)
    assert len(detail["agent_states"]) == len(detail["human_states"]) == 60
    # the raw answer, the parsed target and the snapshot of the logged decision are shown
    assert page.text_content("#raw") == mine[0]["raw_answer"]
    assert page.locator("pre.prompt").count() >= 1
    assert "Game history snapshot" in page.text_content("#decision")
    moved = []
    for i in (detail["takeover_index"], 59):
        page.eval_on_selector("#scrub", "(e, i) => { e.value = i; e.dispatchEvent("
                              "new Event('input')); }", i)
        page.wait_for_selector(f"#anim-agent[data-frame='{i}']")
        _check_drawn(page, "#anim-agent", detail["agent_states"][i])
        _check_drawn(page, "#anim-human", detail["human_states"][i])
        moved.append(detail["agent_states"][i])
    # the animation moves the players (the frames differ where the states do)
    assert moved[0] != moved[1]
    pc = page.text_content("#pc")
    assert f"{detail['p_c']:.4f}" in pc and f"{detail['human_p_c']:.4f}" in pc
