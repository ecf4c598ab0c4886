"""Who may talk to the play server: Host and Origin on every route and the WebSocket, the lab
token, malformed messages closed with a logged reason, people freed (issue 25, items 1, 4)."""

from __future__ import annotations

import logging
import time

import pytest
from lab_helpers import request, ws_session

from harness.web.live import Timing
from harness.web.messages import BadMessage, parse_message
from harness.web.modes import PlayContext, SoloMode
from harness.web.people import Hub
from harness.web.recorder import DataRecorder
from harness.web.server import ServerThread, play_app

FAST = Timing(speed=10.0, countdown_s=0.0, feedback_s=0.1)


@pytest.fixture
def solo(tmp_path):
    """A solo server on 127.0.0.1 (no token) and its hub (grace 0: the departed are freed)."""
    ctx = PlayContext(DataRecorder(tmp_path / "d"), FAST, session="t")
    hub = Hub(grace_s=0)
    with ServerThread(play_app(SoloMode(ctx, "hold", "ped"), hub)) as srv:
        yield srv, ctx, hub
    ctx.recorder.close()


def test_host_and_origin_are_checked_on_every_route(solo):
    srv, ctx, _ = solo
    here = f"127.0.0.1:{srv.port}"
    for path in ("/", "/api/status", "/static/play.js"):
        assert request("127.0.0.1", srv.port, path, {"Host": here})[0] == 200
        assert request("127.0.0.1", srv.port, path, {"Host": f"localhost:{srv.port}"})[0] == 200
        # DNS rebinding: a page of evil.example resolving to 127.0.0.1
        st, _, body = request("127.0.0.1", srv.port, path, {"Host": f"evil.example:{srv.port}"})
        assert st == 403 and "Host" in body
        assert request("127.0.0.1", srv.port, path, {"Host": "127.0.0.1:1"})[0] == 403
        assert request("127.0.0.1", srv.port, path, {})[0] in (400, 403)  # no Host at all
        st, _, body = request("127.0.0.1", srv.port, path,
                              {"Host": here, "Origin": "http://evil.example"})
        assert st == 403 and "Origin" in body
    ws = f"ws://{here}/ws"
    start = [{"t": "hello", "token": None}, {"t": "start", "name": "x", "consent": True}]
    for origin in ("http://evil.example", f"http://evil.example:{srv.port}", "null", None):
        got, _, refused = ws_session(ws, start, origin, wait_s=0.5)
        assert refused and got == [], origin
    got, code, refused = ws_session(ws, start, f"http://{here}", wait_s=1.5)
    assert not refused and got[0]["t"] == "hello"
    assert any(m.get("t") == "game" for m in got)  # the page's own origin plays
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and len(ctx.recorder.records) < 1:
        time.sleep(0.05)
    assert len(ctx.recorder.records) == 1  # and only the own origin's game is recorded


def test_lab_mode_needs_the_token_on_every_route(tmp_path):
    ctx = PlayContext(DataRecorder(tmp_path / "d"), FAST, session="t")
    with ServerThread(play_app(SoloMode(ctx, "hold")), host="127.0.0.2",
                      token="s3cret-token") as srv:
        here = f"127.0.0.2:{srv.port}"
        assert srv.url == f"http://{here}/?k=s3cret-token"
        for path in ("/", "/api/status", "/static/play.js"):
            st, _, body = request("127.0.0.2", srv.port, path, {"Host": here})
            assert st == 403 and "token" in body
            assert request("127.0.0.2", srv.port, path + "?k=wrong", {"Host": here})[0] == 403
        st, hdrs, _ = request("127.0.0.2", srv.port, "/?k=s3cret-token", {"Host": here})
        jar = f"harness_key_{srv.port}=s3cret-token"  # the cookie of this server (its port)
        assert st == 200 and jar in hdrs["set-cookie"]
        assert "SameSite=Strict" in hdrs["set-cookie"] and "HttpOnly" in hdrs["set-cookie"]
        cookie = {"Host": here, "Cookie": jar}
        assert request("127.0.0.2", srv.port, "/api/status", cookie)[0] == 200
        # 127.0.0.1 is not the lab address the server was started for
        assert request("127.0.0.2", srv.port, "/", {**cookie, "Host": f"127.0.0.1:{srv.port}"}
                       )[0] == 403
        hello = [{"t": "hello", "token": None}]
        ws = f"ws://{here}/ws"
        assert ws_session(ws, hello, f"http://{here}", wait_s=0.3)[2]  # no token: refused
        got, _, refused = ws_session(ws, hello, f"http://{here}", wait_s=0.3,
                                     headers={"Cookie": jar})
        assert not refused and got[0]["t"] == "hello"
    ctx.recorder.close()


BAD = [
    ('{"t": "keys", "acc": true, "dec": false, "seq": Infinity}', "constant Infinity"),
    ('{"t": "keys", "acc": true, "dec": false, "seq": NaN}', "constant NaN"),
    ('{"t": "ping", "ts": 1e999}', "finite"),
    ('{"t": "keys", "acc": true, "dec": false, "seq": ' + "9" * 5000 + "}", "characters"),
    ('{"t": "keys", "acc": true, "dec": false, "seq": ' + "9" * 3000 + "}", "out of range"),
    ('{"t": "keys", "acc": true, "dec": false, "seq": 9007199254740993}', "out of range"),
    ("[" * 2000 + "]" * 2000, "deeper"),
    ('{"t": "keys", "acc": "yes", "dec": false, "seq": 1}', "wrong type"),
    ('{"t": "keys", "acc": true, "dec": false, "seq": -1}', "seq out of range"),
    ('{"t": "launch"}', "unknown message type"),
    ('{"t": "ping", "ts": 1, "x": [1]}', "unknown field"),
    ('"just a string"', "not an object"),
    ("{bad json", "not JSON"),
]


@pytest.mark.parametrize(("text", "reason"), BAD)
def test_bad_messages_are_refused_with_a_reason(text, reason):
    with pytest.raises(BadMessage, match=reason):
        parse_message({"type": "websocket.receive", "text": text})
    with pytest.raises(BadMessage, match="binary") as exc:
        parse_message({"type": "websocket.receive", "bytes": b"\x00\x01"})
    assert exc.value.code == 1003
    ok = parse_message({"type": "websocket.receive",
                        "text": '{"t": "keys", "acc": true, "dec": false, "seq": 3}'})
    assert ok == {"t": "keys", "acc": True, "dec": False, "seq": 3}


def test_a_bad_message_closes_only_its_connection_with_one_logged_line(solo, caplog):
    srv, _, hub = solo
    here = f"127.0.0.1:{srv.port}"
    ws, origin = f"ws://{here}/ws", f"http://{here}"
    caplog.set_level(logging.INFO)
    hello = '{"t": "hello", "token": null}'
    for text, _reason in BAD:
        caplog.clear()
        got, code, _ = ws_session(ws, [hello, text], origin, raw=True, wait_s=5)
        assert got and got[0]["t"] == "hello" and code in (1008, 1009), (text[:40], code)
        closing = [r for r in caplog.records if "closing" in r.getMessage()]
        assert len(closing) == 1 and "\n" not in closing[0].getMessage()
        assert not any(r.exc_info for r in caplog.records)  # no traceback
    _, code, _ = ws_session(ws, [hello, b"\x00\x01binary"], origin, raw=True, wait_s=5)
    assert code == 1003
    _, code, _ = ws_session(ws, ['{"t": "ping", "ts": 1}'], origin, raw=True, wait_s=5)
    assert code == 1008  # the first message must be hello
    # many short connections leave no one behind (grace 0 here; 60 s by default)
    for _ in range(40):
        ws_session(ws, [hello], origin, raw=True, wait_s=0.05)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and hub.people:
        time.sleep(0.05)
    assert hub.people == {}


def test_a_page_that_vanishes_mid_game_is_logged_once(solo, caplog):
    """The TCP connection drops without a close frame while frames are being sent: the
    server's writer stops at the first failure (one line), nothing spams the log."""
    import socket

    from websockets.sync.client import connect

    srv, ctx, _ = solo
    here = f"127.0.0.1:{srv.port}"
    caplog.set_level(logging.INFO)
    with connect(f"ws://{here}/ws", additional_headers={"Origin": f"http://{here}"}) as ws:
        ws.send('{"t": "hello", "token": null}')
        ws.send('{"t": "start", "name": "gone", "consent": true}')
        while json_type(ws.recv(timeout=10)) != "frame":
            pass
        ws.socket.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
        ws.socket.close()  # RST: no close frame
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and len(ctx.recorder.records) < 1:
        time.sleep(0.05)
    assert len(ctx.recorder.records) == 1  # the game went on and was recorded
    assert ctx.recorder.records[0].meta["abandoned"] == "1"
    spam = [r for r in caplog.records if "socket.send() raised" in r.getMessage()]
    failed = [r for r in caplog.records if "sending to" in r.getMessage()]
    assert len(spam) <= 1 and len(failed) <= 1
    assert not any(r.exc_info for r in caplog.records)


def json_type(text):
    import json

    return json.loads(text).get("t")
