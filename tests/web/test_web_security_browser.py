"""What a page of ours runs, in Debian's chromium (issue 32, items 2, 3): hostile values (the
URL hash, a tampered run directory) are shown as text and run nothing; every page carries the
CSP and breaks none of it; two play servers and a viewer on one machine keep their pages
through a WebSocket drop and a reload without ``?k``; a restarted server is said to need the
new address."""

from __future__ import annotations

from urllib.parse import urlsplit

from web_helpers import DEMO_DATA

from harness.web.live import Timing
from harness.web.modes import PlayContext, SoloMode
from harness.web.recorder import DataRecorder
from harness.web.server import ServerThread, play_app, view_app

FAST = Timing(speed=3.0, countdown_s=0.3, feedback_s=0.5)
#: Every payload sets window.__xss and asks for /static/xss-probe: either is detected.
PAYLOAD = '"><img src="/static/xss-probe" onerror="window.__xss=1"><script>window.__xss=2</script>'
WATCH = """
  window.__csp = [];
  document.addEventListener('securitypolicyviolation',
    e => window.__csp.push(e.violatedDirective + ' ' + e.blockedURI));
"""


def _watched(pages, width=1300, height=900):
    page = pages.new(width, height)
    page.add_init_script(WATCH)
    probes: list[str] = []
    page.on("request", lambda r: probes.append(r.url)
            if urlsplit(r.url).path.endswith("/xss-probe") else None)
    return page, probes


def _clean(page, probes) -> None:
    """Nothing of the payload ran or loaded, and no part of the page broke the CSP."""
    page.wait_for_timeout(300)  # an inserted <img> would have errored by now
    assert page.evaluate("window.__xss === undefined")
    assert probes == []
    assert page.evaluate("window.__csp") == []
    assert page.locator("#app img, #app script").count() == 0


def test_a_hostile_url_hash_runs_nothing_in_the_viewer(serve, pages):
    from harness.commands.web import build_view_app

    app, _ = build_view_app(DEMO_DATA)
    srv = serve(app)
    page, probes = _watched(pages)
    page.goto(srv.url)
    page.wait_for_selector("body[data-view=games]")
    gid = page.get_attribute("#games tbody tr", "data-g")
    from urllib.parse import quote

    for frag in (f"game={quote(gid)}&offset={PAYLOAD}", f"view=games&offset={PAYLOAD}",
                 f"view=keyframes&agent={PAYLOAD}&offset={PAYLOAD}"):
        page.goto(srv.url + "#" + frag)
        page.wait_for_selector("body[data-view=game], body[data-view=games], "
                               "body[data-view=error]")
        _clean(page, probes)
        if "game=" in frag:
            assert "<img" not in (page.get_attribute("#back", "href") or "")


class HostileRun:
    """A run whose files were tampered with: every value the viewer shows is a payload (what
    a run directory from elsewhere may hold: leaderboard.json, results, decisions)."""

    class _DS:
        name, synthetic = PAYLOAD, True

    class _Data:
        pass

    def __init__(self, tmp_path):
        self.path = tmp_path / "run"
        self.info = {"note": PAYLOAD}
        self.data_matches = True
        self.data = self._Data()
        self.data.dataset = self._DS()

    def facets(self):
        return {f: [PAYLOAD] for f in ("agent", "model", "strategy", "kind", "role",
                                       "violation")}

    def leaderboard(self):
        row = {"agent": PAYLOAD, "rank": PAYLOAD, "tier": PAYLOAD, "n_keyframes": PAYLOAD,
               "p_c": PAYLOAD, "p_f": PAYLOAD, "p_c_diff": PAYLOAD, "p_f_diff": 0.01,
               "p_c_mark": PAYLOAD, "p_f_mark": PAYLOAD, "violation_rate": PAYLOAD}
        return {"rows": [row], "n_resamples": PAYLOAD, "test": PAYLOAD, "source": PAYLOAD,
                "ranking_rule": PAYLOAD, "disclaimer": PAYLOAD}

    def keyframes(self, **kw):
        return {"total": PAYLOAD, "offset": 0, "rows": [{
            "agent": PAYLOAD, "keyframe_id": PAYLOAD, "kind": PAYLOAD, "role": PAYLOAD,
            "p_c": PAYLOAD, "human_p_c": PAYLOAD, "p_f": PAYLOAD, "human_p_f": PAYLOAD,
            "outcome": PAYLOAD, "violations": [PAYLOAD]}]}

    def keyframe(self, agent, kf):
        states = [[-10.0, 1.0, -20.0, 3.0]] * 3
        dec = {"decision_index": PAYLOAD, "frame": PAYLOAD, "current_speed": PAYLOAD,
               "target_speed": PAYLOAD, "agent_class": PAYLOAD, "human_class": PAYLOAD,
               "violation": PAYLOAD, "raw_answer": PAYLOAD, "prompt_error": PAYLOAD,
               "prompt": [{"role": PAYLOAD, "content": PAYLOAD}],
               "snapshot": [{k: PAYLOAD for k in ("frame", "t", "ped_x", "ped_v", "ped_ttc",
                                                  "veh_y", "veh_v", "veh_ttc", "cum_entropy",
                                                  "svo_sum")}]}
        return {"agent": PAYLOAD, "keyframe_id": PAYLOAD, "game_id": PAYLOAD, "frame": PAYLOAD,
                "role": PAYLOAD, "kind": PAYLOAD, "p_c": PAYLOAD, "human_p_c": PAYLOAD,
                "p_f": PAYLOAD, "human_p_f": PAYLOAD, "outcome": PAYLOAD,
                "human_outcome": PAYLOAD, "template_note": PAYLOAD, "initial": [-10, -20, 1, 3],
                "orientation": "horizontal", "takeover_index": 1, "first_frame": 0,
                "agent_states": states, "human_states": states,
                "agent_probs": [[0.1, 0.2, 0.3]] * 3, "human_probs": [[0.1, 0.2, 0.3]] * 3,
                "decisions": [dec]}


def test_tampered_run_files_are_shown_as_text_and_run_nothing(tmp_path, serve, pages):
    srv = serve(view_app(HostileRun(tmp_path)))
    page, probes = _watched(pages)
    page.goto(srv.url)
    page.wait_for_selector("body[data-view=leaderboard]")
    _clean(page, probes)
    cells = page.locator("#board tbody tr td").all_text_contents()
    assert cells[0] == PAYLOAD and cells[1] == PAYLOAD and cells[3] == PAYLOAD  # rank, tier
    assert page.text_content("#resamples") == PAYLOAD
    page.goto(srv.url + "#view=keyframes")
    page.wait_for_selector("body[data-view=keyframes]")
    _clean(page, probes)
    page.click("#kflist tbody tr")
    page.wait_for_selector("body[data-view=keyframe]")
    _clean(page, probes)
    assert "decision – (frame –)" in page.text_content("#dtabs")  # not numbers: shown as –


def test_every_page_carries_the_csp_and_breaks_none_of_it(small_view_app, tmp_path, serve,
                                                          pages):
    view = serve(small_view_app)
    ctx = PlayContext(DataRecorder(tmp_path / "d"), FAST, session="t")
    play = serve(play_app(SoloMode(ctx, "hold")))
    page, probes = _watched(pages)
    resp = page.goto(play.url)
    assert "script-src 'self'" in resp.headers["content-security-policy"]
    page.wait_for_selector("body[data-screen=home]")
    page.check("#agree-record")
    page.click("#start")
    page.wait_for_selector("body[data-phase=play]")
    assert page.evaluate("window.__csp") == []
    resp = page.goto(view.url)
    assert "frame-ancestors 'none'" in resp.headers["content-security-policy"]
    for frag, view_name in (("", "leaderboard"), ("view=keyframes", "keyframes"),
                            ("view=games", "games")):
        page.goto(view.url + "#" + frag)
        page.wait_for_selector(f"body[data-view={view_name}]")
        assert page.evaluate("window.__csp") == [], view_name
    page.click("#games tbody tr")
    page.wait_for_selector("body[data-view=game]")
    page.goto(view.url + "#view=keyframes")
    page.click("#kflist tbody tr")
    page.wait_for_selector("body[data-view=keyframe]")
    assert page.evaluate("window.__csp") == []
    resp = page.goto(view.url + "report")
    assert "script-src 'self'" in resp.headers["content-security-policy"]
    assert page.evaluate("window.__csp") == []
    # the policy is the second wall: markup a page failed to escape still runs nothing
    page.goto(view.url)
    page.wait_for_selector("body[data-view=leaderboard]")
    page.evaluate("() => { document.getElementById('app').innerHTML = "
                  "'<img src=x onerror=\"window.__xss=3\">'; }")
    page.wait_for_timeout(300)
    assert page.evaluate("window.__xss === undefined")
    assert any(v.startswith("script-src") for v in page.evaluate("window.__csp"))
    ctx.recorder.close()


def _solo_lab(tmp_path, name: str, token: str, port: int = 0):
    ctx = PlayContext(DataRecorder(tmp_path / name), FAST, session=name)
    return ServerThread(play_app(SoloMode(ctx, "hold")), port, host="127.0.0.2",
                        token=token), ctx


def test_two_play_servers_and_a_viewer_keep_their_pages(tmp_path, browser):
    """One browser (one cookie jar) opens a play server, a second play server and a viewer on
    127.0.0.2: each page survives a WebSocket drop and a reload without ``?k``, and the token
    leaves the address bar."""
    from harness.commands.web import build_view_app

    a, ca = _solo_lab(tmp_path, "a", "token-of-a")
    b, cb = _solo_lab(tmp_path, "b", "token-of-b")
    app, _ = build_view_app(DEMO_DATA)
    v = ServerThread(app, host="127.0.0.2", token="token-of-v")
    context = browser.new_context(viewport={"width": 1100, "height": 820})
    try:
        pa, pb, pv = (context.new_page() for _ in range(3))
        for p, srv in ((pa, a), (pb, b), (pv, v)):
            p.set_default_timeout(30_000)
            assert p.goto(srv.url).status == 200
            assert "k=" not in p.url and p.url == srv.base  # replaceState: no token shown
        pa.wait_for_selector("body[data-screen=home]")
        pb.wait_for_selector("body[data-screen=home]")
        pv.wait_for_selector("body[data-view=games]")
        for p in (pa, pb):
            assert p.get_attribute("body", "data-connects") == "1"
            p.evaluate("() => ws.close()")  # the WebSocket drops
            p.wait_for_selector("body[data-connects='2']")
            assert p.get_attribute("body", "data-conn") == "ok"
        for p, srv, ready in ((pa, a, "body[data-screen=home]"),
                              (pb, b, "body[data-screen=home]"),
                              (pv, v, "body[data-view=games]")):
            assert p.goto(srv.base).status == 200  # a reload without ?k: the cookie is its own
            p.wait_for_selector(ready)
        pa.check("#agree-record")
        pa.click("#start")
        pa.wait_for_selector("body[data-phase=play]")  # and it still plays
    finally:
        context.close()
        for s in (a, b, v):
            s.stop()
        ca.recorder.close()
        cb.recorder.close()


def test_a_restarted_server_says_the_new_address_is_needed(tmp_path, pages):
    srv, ctx = _solo_lab(tmp_path, "first", "old-token")
    page = pages.new()
    try:
        page.goto(srv.url)
        page.wait_for_selector("body[data-screen=home]")
    finally:
        srv.stop()
    again, ctx2 = _solo_lab(tmp_path, "second", "new-token", port=srv.port)
    try:
        page.wait_for_selector("body[data-conn=restart]", timeout=20_000)
        assert "new address" in page.text_content("#restart")
        assert page.locator("#conn").is_hidden()  # not "Reconnecting..." for ever
        n = len(page.evaluate("() => performance.getEntriesByType('resource')"
                              ".filter(e => e.name.endsWith('/api/status'))"))
        page.wait_for_timeout(2500)
        m = len(page.evaluate("() => performance.getEntriesByType('resource')"
                              ".filter(e => e.name.endsWith('/api/status'))"))
        assert m == n  # it stopped knocking (no lockout of a lab computer by its own page)
    finally:
        again.stop()
        ctx.recorder.close()
        ctx2.recorder.close()
