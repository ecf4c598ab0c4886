"""The lab platform in Debian's chromium (issue 25, "Done when"): a three-computer session
through a non-default loopback address with the token, a page of another origin refused, two
servers on one data directory without loss, an abandoned game flagged, the viewer's marks equal
to the run's own leaderboard, a replay identical to its recording."""

from __future__ import annotations

import csv
import json
import re
import shutil
import time

import numpy as np
import pytest
from lab_helpers import FAST as FAST_ARGS
from lab_helpers import PlayProcess

from harness.data import load_dataset, verify_dataset
from harness.data.games_csv import abandoned_mask
from harness.data.keyframes import extract_candidates
from harness.data.summary import population_summary
from harness.web.live import Timing
from harness.web.modes import PlayContext, SoloMode
from harness.web.protocol import ProtocolMode, Trial, human_human_trials
from harness.web.recorder import DataRecorder
from harness.web.server import play_app

FAST = Timing(speed=3.0, countdown_s=0.3, feedback_s=0.8, break_s=0.5)


def _register(page, member, gender="F", age_group="<30"):
    page.wait_for_selector("#register")
    page.select_option("#member", str(member))
    page.check(f"input[name=gender][value='{gender}']")
    page.check(f"input[name=age_group][value='{age_group}']")
    page.check("#agree")
    page.click("#register")


def test_three_computers_reach_a_lab_server_with_the_token(tmp_path, serve, pages, browser):
    from harness.web.server import ServerThread

    ctx = PlayContext(DataRecorder(tmp_path / "data"), Timing(speed=4.0, countdown_s=0.3,
                      feedback_s=0.4, break_s=0.5), session="lab", seed=0)
    trials = [Trial(t.number, 1, t.games) for t in human_human_trials(group=4, seed=0)[:1]]
    mode = ProtocolMode(ctx, "human-human", 4, consent="Consent for the test.", trials=trials)
    console: list[str] = []
    srv = ServerThread(play_app(mode, on_event=console.append), host="127.0.0.2",
                       token="lab-token-123")
    try:
        assert srv.url.startswith("http://127.0.0.2:") and srv.url.endswith("?k=lab-token-123")
        stranger = pages.new()
        resp = stranger.goto(srv.base)  # the address without the token
        assert resp.status == 403 and "token" in stranger.content()
        people = [pages.new(900, 700) for _ in range(3)]  # three computers: three contexts
        for p in people:
            assert p.goto(srv.url).status == 200
        for m, p in enumerate(people, start=1):
            _register(p, m)
        for p in people:
            p.wait_for_selector("#ready")
            assert "recorded" in p.text_content("#recording")
            assert p.text_content("#cost-rate") == "16.7"  # 50/3 points per second held
            p.click("#ready")
        for p in people:
            p.wait_for_selector("body[data-screen=done]", timeout=60_000)
        connected = [x for x in console if x.startswith("connected: ")]
        assert len(connected) >= 3  # the console shows who is connected
    finally:
        srv.stop()
    ds = load_dataset(tmp_path / "data")
    assert sorted(ds.game_id) == sorted(g.game_id for g in trials[0].games)
    assert verify_dataset(ds).mismatches == []
    assert set(ds.meta["pairing"]) == {trials[0].games[0].extra["pairing"]}  # not dropped
    players = set(ds.meta["ped_player"]) | set(ds.meta["veh_player"])
    assert {"H04-1", "H04-2", "H04-3"} <= players


EVIL = """<!DOCTYPE html><html><body><script>
window.__result = {opened: false, closed: false, messages: 0};
const ws = new WebSocket("ws://127.0.0.1:%d/ws");
ws.onopen = () => { window.__result.opened = true;
  ws.send(JSON.stringify({t: "hello", token: null}));
  ws.send(JSON.stringify({t: "start", name: "evil", consent: true})); };
ws.onmessage = () => { window.__result.messages += 1; };
ws.onclose = () => { window.__result.closed = true; };
</script></body></html>"""


def test_a_page_of_another_origin_cannot_play_or_record(tmp_path, serve, pages):
    from starlette.applications import Starlette
    from starlette.responses import HTMLResponse
    from starlette.routing import Route

    ctx = PlayContext(DataRecorder(tmp_path / "data"), FAST, session="t")
    srv = serve(play_app(SoloMode(ctx, "hold")))
    # another site, with its own policy (inline script allowed there, as on most sites)
    evil_csp = {"Content-Security-Policy": "script-src 'unsafe-inline'; connect-src *"}
    evil = serve(Starlette(routes=[Route("/", lambda r: HTMLResponse(EVIL % srv.port,
                                                                     headers=evil_csp))]))
    page = pages.new()
    page.goto(evil.url)  # another origin: http://127.0.0.1:<another port>
    page.wait_for_function("() => window.__result.closed", timeout=10_000)
    res = page.evaluate("window.__result")
    assert res == {"opened": False, "closed": True, "messages": 0}
    time.sleep(1.0)
    assert len(ctx.recorder.records) == 0
    # the same script from the server's own origin is what a real page does: it plays
    own = pages.new()
    own.goto(srv.url)
    own.check("#agree-record")
    own.click("#start")
    own.wait_for_selector("body[data-phase=play]")


def _play_one(page, url, name):
    page.goto(url)
    page.fill("#name", name)
    page.check("#agree-record")
    page.click("#start")
    page.wait_for_selector("body[data-phase=play]")
    page.keyboard.down("+")
    time.sleep(0.3)
    page.keyboard.up("+")
    page.wait_for_selector("body[data-phase=feedback]", timeout=40_000)
    page.wait_for_selector("body[data-screen=home] #last", timeout=20_000)  # recorded
    assert re.fullmatch(r"-?\d+\.\d\d", page.text_content("#last-score"))  # one format
    assert page.text_content("#who") == ""  # the header does not keep the last role


def test_two_servers_on_one_data_directory_lose_no_game(tmp_path, pages):
    d = tmp_path / "d"
    args = ["--data", str(d), "--port", "0", "--opponent", "hold", "--role", "ped", *FAST_ARGS]
    a = PlayProcess([*args, "--session", "labA"], tmp_path)
    try:
        _play_one(pages.new(), a.url, "alice")
        b = PlayProcess([*args, "--session", "labB"], tmp_path)  # the second server: refused
        assert b.wait() == 2 and "another harness process" in b.output
    finally:
        a.kill()  # kill -9 of the first
    c = PlayProcess([*args, "--session", "labB"], tmp_path)
    try:
        assert "1 games so far" in c.output
        _play_one(pages.new(), c.url, "bob")
    finally:
        c.kill()
    again = PlayProcess(args, tmp_path)
    try:
        assert "2 games so far" in again.output  # the next start rebuilds both from the journal
    finally:
        again.kill()
    ds = load_dataset(d)
    assert len(ds) == 2 and len(set(ds.game_id)) == 2
    assert sorted(ds.meta["ped_player"]) == ["alice", "bob"]
    assert sorted(ds.meta["session"]) == ["labA", "labB"]
    assert verify_dataset(ds).mismatches == []
    assert len(list((d / ".journal").glob("[0-9]*.json"))) == 2


@pytest.fixture(scope="module")
def played(tmp_path_factory, browser):
    """Two solo games recorded by a real server: one played to the end, one whose player
    closed the tab mid-game."""
    from harness.web.server import ServerThread

    root = tmp_path_factory.mktemp("played")
    ctx = PlayContext(DataRecorder(root / "data"), Timing(speed=2.0, countdown_s=0.3,
                                                          feedback_s=0.5), session="t", seed=2)
    contexts = []
    with ServerThread(play_app(SoloMode(ctx, "robot-neutral", "ped"))) as srv:
        for name, leave in (("stays", False), ("leaves", True)):
            c = browser.new_context(viewport={"width": 1100, "height": 820})
            contexts.append(c)
            page = c.new_page()
            page.set_default_timeout(30_000)
            page.goto(srv.url)
            page.fill("#name", name)
            page.check("#agree-record")
            page.click("#start")
            page.wait_for_selector("body[data-phase=play]")
            page.keyboard.down("+")
            time.sleep(0.4)
            page.keyboard.up("+")
            n = len(ctx.recorder.records)
            if leave:
                c.close()  # the tab is closed mid-game
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and len(ctx.recorder.records) == n:
                time.sleep(0.05)
    for c in contexts[:1]:
        c.close()
    ctx.recorder.close()
    return root / "data"


def test_an_abandoned_game_is_flagged(played):
    ds = load_dataset(played)
    assert len(ds) == 2 and verify_dataset(ds).mismatches == []
    by = {ds.meta["ped_player"][i]: i for i in range(len(ds))}
    flags = abandoned_mask(ds.meta, len(ds))
    assert flags[by["leaves"]] and not flags[by["stays"]]
    assert int(ds.meta["disconnected_frames"][by["leaves"]]) > 0
    assert ds.meta["disconnected_frames"][by["stays"]] == "0"
    # excluded from keyframes by default, counted in the summary
    assert set(extract_candidates(ds).game_id.tolist()) <= {str(ds.game_id[by["stays"]])}
    assert population_summary(ds).n_abandoned == 1


def test_a_replay_is_identical_to_its_recording(played, serve, pages):
    from harness.commands.web import build_view_app

    app, _ = build_view_app(played)
    srv = serve(app)
    page = pages.new(1300, 950)
    page.goto(srv.url)
    page.wait_for_selector("body[data-view=games]")
    rows = page.locator("#games tbody tr")
    assert rows.count() == 2
    assert page.locator("#games .abandoned").count() == 1
    with (played / "frames.csv").open(newline="") as fh:
        frames = list(csv.DictReader(fh))
    gid = next(r["game_id"] for r in csv.DictReader((played / "games.csv").open())
               if r["ped_player"] == "stays")
    mine = [r for r in frames if r["game_id"] == gid]
    page.click(f"#games tbody tr[data-g='{gid}']")
    page.wait_for_selector("body[data-view=game]")
    assert page.text_content("#identical") == "identical to the recording"
    assert page.locator("#playpause").count() == 1 and page.locator("#speed option").count() == 5
    page.click("#playpause")  # pause
    n = len(mine)
    for i in (0, n // 3, n // 2, n - 1):
        page.eval_on_selector("#scrub", "(e, i) => { e.value = i; e.dispatchEvent("
                              "new Event('input')); }", i)
        page.wait_for_selector(f"#anim-game[data-frame='{i}']")
        shown = json.loads(page.get_attribute("#anim-game", "data-state"))
        rec = [float(mine[i][k]) for k in ("ped_x", "ped_v", "veh_y", "veh_v")]
        assert np.allclose(shown, rec, atol=1e-6), (i, shown, rec)
        assert mine[i]["ped_action"] in page.text_content("#in-ped")
        assert mine[i]["veh_action"] in page.text_content("#in-veh")
    # play again at 4x from the start: the frames advance
    page.select_option("#speed", "4")
    page.eval_on_selector("#scrub", "e => { e.value = 0; e.dispatchEvent(new Event('input')); }")
    page.click("#playpause")
    page.wait_for_function(  # a function: the page's CSP forbids evaluating a string
        "() => Number(document.getElementById('anim-game').dataset.frame) > 10")


def test_the_viewers_marks_are_the_runs_own_leaderboard(small_run, tmp_path, serve, pages):
    from harness.commands.web import build_view_app
    from harness.report import build_leaderboard
    from harness.report.formats import to_json
    from harness.report.rundir import load_run

    root, run = small_run
    mine = tmp_path / "run"
    shutil.copytree(run, mine)
    results, decisions, info = load_run(mine)
    # what harness run writes at the end of a run (harness.api): the default 10,000 resamples
    (mine / "leaderboard.json").write_text(to_json(build_leaderboard(results, decisions,
                                                                     run_info=info)))
    board = json.loads((mine / "leaderboard.json").read_text())
    assert board["n_resamples"] == 10_000
    # a planted mark shows that the page reads the file rather than recomputing it
    planted = next(r for r in board["rows"] if r["agent"] == "robot-neutral")
    planted["p_f_mark"] = "PLANTED"
    (mine / "leaderboard.json").write_text(json.dumps(board))
    app, note = build_view_app(mine, data=root / "data")
    assert "read from leaderboard.json" in note
    srv = serve(app)
    page = pages.new(1400, 900)
    page.goto(srv.url)
    page.wait_for_selector("body[data-view=leaderboard]")
    assert page.text_content("#resamples") == "10000"
    for r in board["rows"]:
        tr = page.locator(f"#board tbody tr[data-agent='{r['agent']}']")
        cells = [c.strip() for c in tr.locator("td").all_text_contents()]
        assert cells[0] == str(r["rank"]) and cells[1] == str(r["tier"])
        for col, key in ((5, "p_c"), (7, "p_f")):
            if r[f"{key}_diff"] is None:
                assert cells[col] == "(baseline)"
            else:
                # as the report prints it: signed (harness.report.formats)
                assert cells[col] == f"{r[f'{key}_diff']:+.4f} {r[f'{key}_mark']}".strip()
    row = page.locator("#board tbody tr[data-agent='robot-neutral'] td").all_text_contents()
    assert row[7].endswith("PLANTED")


def test_the_page_says_when_the_connection_is_lost(tmp_path, pages):
    from harness.web.server import ServerThread

    ctx = PlayContext(DataRecorder(tmp_path / "data"), FAST, session="t")
    srv = ServerThread(play_app(SoloMode(ctx, "hold")))
    page = pages.new()
    page.goto(srv.url)
    page.wait_for_selector("body[data-screen=home]")
    assert page.locator("#conn").is_hidden()
    assert "16.7" in page.text_content("#rules") and "60" in page.text_content("#time-limit")
    # how a game ends (docs/game.md): the first arrival, or a collision
    end = " ".join(page.text_content("#game-end").split())
    assert "as soon as one of the two players reaches their finish line" in end
    assert "collide" in end and "both have crossed" not in page.text_content("#rules")
    assert "recorded" in page.text_content("#recording")
    srv.stop()  # the server dies
    page.wait_for_selector("body[data-conn=lost]", timeout=15_000)
    assert page.locator("#conn").is_visible() and "Connection lost" in page.text_content("#conn")
    ctx.recorder.close()
