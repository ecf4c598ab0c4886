"""Security headers on every response of both servers, access per server instance, refused
tokens summarised and locked out, and the viewer's API bounds (issue 32, items 2, 3, 7)."""

from __future__ import annotations

import logging
import time

import pytest
from lab_helpers import request, ws_session

from harness.web.guard import cookie_name
from harness.web.live import Timing
from harness.web.modes import PlayContext, SoloMode
from harness.web.recorder import DataRecorder
from harness.web.server import ServerThread, play_app

FAST = Timing(speed=10.0, countdown_s=0.0, feedback_s=0.1)


def _csp_ok(h: dict[str, str]) -> None:
    h = {k.lower(): v for k, v in h.items()}
    csp = h["content-security-policy"]
    parts = dict((p.strip().split(" ", 1) + [""])[:2] for p in csp.split(";") if p.strip())
    assert parts["script-src"] == "'self'"  # no inline script, no eval
    assert parts["frame-ancestors"] == "'none'" and parts["default-src"] == "'none'"
    assert parts["object-src"] == "'none'" and parts["base-uri"] == "'none'"
    assert h["x-content-type-options"] == "nosniff"
    assert h["x-frame-options"] == "DENY"
    assert h["referrer-policy"] == "no-referrer"


@pytest.fixture
def play_server(tmp_path):
    ctx = PlayContext(DataRecorder(tmp_path / "d"), FAST, session="t")
    with ServerThread(play_app(SoloMode(ctx, "hold")), host="127.0.0.2",
                      token="tok-A") as srv:
        yield srv
    ctx.recorder.close()


def test_every_response_of_the_play_server_carries_the_security_headers(play_server):
    srv = play_server
    here = f"127.0.0.2:{srv.port}"
    for path in ("/?k=tok-A", "/api/status?k=tok-A", "/static/play.js?k=tok-A",
                 "/static/style.css?k=tok-A", "/nothing?k=tok-A", "/", "/?k=wrong"):
        st, h, _ = request("127.0.0.2", srv.port, path, {"Host": here})
        assert st in (200, 403, 404), path
        _csp_ok(h)
    st, h, _ = request("127.0.0.2", srv.port, "/", {"Host": f"evil.example:{srv.port}"})
    assert st == 403
    _csp_ok(h)


def test_the_access_cookie_is_this_servers_own(play_server, tmp_path):
    """Cookies do not tell ports apart: each server's cookie has its own name, so a second
    server (or the viewer) on the same machine leaves the first one's cookie alone."""
    srv = play_server
    here = f"127.0.0.2:{srv.port}"
    name = cookie_name(srv.port)
    assert name != cookie_name(srv.port + 1)
    _, h, _ = request("127.0.0.2", srv.port, "/?k=tok-A", {"Host": here})
    assert h["set-cookie"].startswith(f"{name}=tok-A;")
    # another server's cookie beside it (what a browser sends to every port of the host)
    both = f"harness_key=other; {cookie_name(srv.port + 1)}=tok-B; {name}=tok-A"
    assert request("127.0.0.2", srv.port, "/api/status", {"Host": here, "Cookie": both}
                   )[0] == 200
    got, _, refused = ws_session(f"ws://{here}/ws", [{"t": "hello", "token": None}],
                                 f"http://{here}", wait_s=0.3, headers={"Cookie": both})
    assert not refused and got[0]["t"] == "hello"


def test_refused_tokens_are_summarised_and_locked_out(tmp_path, caplog):
    from harness.web import guard as G

    caplog.set_level(logging.INFO, logger="harness.web")
    ctx = PlayContext(DataRecorder(tmp_path / "d"), FAST, session="t")
    app = play_app(SoloMode(ctx, "hold"))
    with ServerThread(app, host="127.0.0.2", token="right-token") as srv:
        srv.guard.window_s = 3600.0  # one window for the burst
        here = f"127.0.0.2:{srv.port}"
        for k in range(5):
            assert request("127.0.0.2", srv.port, f"/?k=guess{k}", {"Host": here})[0] == 403
        srv.guard.window_s = 0.0  # the window ends: the next refusal writes the summary first
        assert request("127.0.0.2", srv.port, "/?k=guess-x", {"Host": here})[0] == 403
        refused = [r.getMessage() for r in caplog.records if "refused" in r.getMessage()]
        assert len(refused) == 3, refused  # the first, the summary of 4 more, the next one
        assert "refused 4 more request(s) from 127.0.0.1" in refused[1]
        # repeated failures: the address is locked out, the right token included
        for k in range(G.LOCKOUT_AFTER):
            request("127.0.0.2", srv.port, f"/?k=again{k}", {"Host": here})
        st, _, body = request("127.0.0.2", srv.port, "/?k=right-token", {"Host": here})
        assert st == 403 and "locked out" in body
        locks = [r.getMessage() for r in caplog.records if r.getMessage().startswith("locked")]
        assert len(locks) == 1 and "127.0.0.1" in locks[0]
    ctx.recorder.close()


def test_a_frame_over_the_limit_is_closed_with_one_line(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="harness.web")
    ctx = PlayContext(DataRecorder(tmp_path / "d"), FAST, session="t")
    with ServerThread(play_app(SoloMode(ctx, "hold"))) as srv:
        here = f"127.0.0.1:{srv.port}"
        big = '{"t": "ping", "ts": 1, "pad": "' + "x" * 40_000 + '"}'
        _, code, _ = ws_session(f"ws://{here}/ws", ['{"t": "hello", "token": null}', big],
                                f"http://{here}", raw=True, wait_s=3)
        assert code == 1009
        time.sleep(0.3)
    lines = [r.getMessage() for r in caplog.records if "closing" in r.getMessage()]
    assert len(lines) == 1 and "limit" in lines[0] and "\n" not in lines[0]
    ctx.recorder.close()


def test_the_viewer_carries_the_headers_and_bounds_its_api(small_run, small_view_app):
    root, run = small_run
    with ServerThread(small_view_app, host="127.0.0.2", token="view-tok") as srv:
        here = f"127.0.0.2:{srv.port}"
        get = lambda p: request("127.0.0.2", srv.port, p + ("&" if "?" in p else "?")  # noqa: E731
                                + "k=view-tok", {"Host": here})
        for path in ("/", "/api/info", "/api/leaderboard", "/api/keyframes", "/api/games",
                     "/static/view.js", "/report", "/api/game?game_id=nope"):
            st, h, _ = get(path)
            assert st in (200, 404), path
            _csp_ok(h)
        for bad in ("/api/keyframes?offset=-5", "/api/keyframes?offset=x",
                    "/api/keyframes?limit=0", "/api/games?offset=-1", "/api/games?limit=-3"):
            st, _, body = get(bad)
            assert st == 400 and ("offset" in body or "limit" in body), bad
        import json

        st, _, body = get("/api/keyframes?limit=100000")
        assert st == 200 and len(json.loads(body)["rows"]) <= 1000
        st, _, body = get("/api/info")
        assert str(run) not in body and str(root) not in body and "/tmp" not in body
        assert json.loads(body)["run"]["name"] == run.name


def test_a_flood_closes_its_connection_and_the_others_keep_their_frames(tmp_path, caplog):
    """One page sends 3,000 pings at once: that connection is closed with one line; a page
    in a game meanwhile keeps receiving frames to the end of its game."""
    import json
    import threading

    from websockets.sync.client import connect

    caplog.set_level(logging.INFO, logger="harness.web")
    ctx = PlayContext(DataRecorder(tmp_path / "d"), Timing(speed=1.0, countdown_s=0.0,
                      feedback_s=0.0), session="t")
    with ServerThread(play_app(SoloMode(ctx, "hold", "veh"))) as srv:
        here = f"127.0.0.1:{srv.port}"
        hdr = {"Origin": f"http://{here}"}
        frames: list[int] = []
        with connect(f"ws://{here}/ws", additional_headers=hdr) as player:
            player.send('{"t": "hello", "token": null}')
            player.send('{"t": "start", "name": "p", "consent": true}')
            while json.loads(player.recv(timeout=10)).get("t") != "frame":
                pass
            closed: list[int | None] = []

            def flood() -> None:
                from websockets.exceptions import ConnectionClosed

                with connect(f"ws://{here}/ws", additional_headers=hdr,
                             close_timeout=0.5) as ws:
                    ws.send('{"t": "hello", "token": null}')
                    try:
                        for k in range(3000):
                            ws.send(json.dumps({"t": "ping", "ts": k}))
                        while True:
                            ws.recv(timeout=10)
                    except ConnectionClosed as exc:
                        closed.append(exc.rcvd.code if exc.rcvd else None)
                    except TimeoutError:
                        closed.append("still open")

            t = threading.Thread(target=flood, daemon=True)
            t.start()
            for _ in range(60):  # three simulated seconds of the game at the real clock
                m = json.loads(player.recv(timeout=10))
                if m.get("t") == "frame":
                    frames.append(m["f"])
            t.join(20)
    # closed by the server: its close frame (1008), or a reset if the page was still sending
    assert closed in ([1008], [None])
    lines = [r.getMessage() for r in caplog.records if "closing" in r.getMessage()]
    assert len(lines) == 1 and "messages" in lines[0]
    assert len(frames) >= 50 and frames == sorted(frames)
    ctx.recorder.close()
