"""One writer per data directory, across processes: a second ``harness play`` on the same
``--data`` is refused before it writes anything, and the lock goes with a kill -9 of the first
(issue 25, item 2). The browser version is in test_web_lab_browser.py."""

from __future__ import annotations

import json

from lab_helpers import FAST, PlayProcess, request

from harness.data import load_dataset


def test_a_second_server_on_the_same_data_is_refused_and_the_lock_survives_kill_9(tmp_path):
    d = tmp_path / "d"
    first = PlayProcess(["--data", str(d), "--port", "0", "--session", "labA", *FAST], tmp_path)
    try:
        assert "0 games so far" in first.output
        second = PlayProcess(["--data", str(d), "--port", "0", "--session", "labB", *FAST],
                             tmp_path)
        assert second.wait() == 2
        assert "another harness process is writing this data directory" in second.output
        assert f"pid {first.proc.pid}" in second.output and "Traceback" not in second.output
        host, port = first.url.split("//")[1].rstrip("/").split(":")
        assert request(host, int(port), "/api/status", {"Host": f"{host}:{port}"})[0] == 200
    finally:
        first.kill()  # SIGKILL: no clean-up runs in the first server
    third = PlayProcess(["--data", str(d), "--port", "0", "--session", "labB", *FAST], tmp_path)
    try:
        assert third.url is not None and "0 games so far" in third.output
    finally:
        third.kill()
    assert len(load_dataset(d)) == 0
    assert json.loads((d / "dataset.json").read_text())["synthetic"] is False


def test_the_qr_code_encodes_the_url():
    """The console's QR code is the URL's: its block characters, decoded two modules a
    character (qrcode's inverted drawing: a full block is two light modules), are the module
    matrix qrcode makes of that text."""
    import qrcode

    from harness.commands.web import _qr

    url = "http://127.0.0.2:8123/?k=abcDEF123"
    drawn = [line for line in _qr(url).splitlines() if line]
    qr = qrcode.QRCode(border=2, error_correction=qrcode.constants.ERROR_CORRECT_M)
    qr.add_data(url)
    qr.make()
    n, border = qr.modules_count, 2
    dark = {"\u2588": (False, False), "\u2584": (True, False), "\u2580": (False, True),
            "\xa0": (True, True)}  # (top module dark, bottom module dark)
    grid = []
    for line in drawn:
        pairs = [dark[ch] for ch in line]
        grid += [[t for t, _ in pairs], [b for _, b in pairs]]
    core = [row[border:border + n] for row in grid[border:border + n]]
    assert core == [[bool(m) for m in row] for row in qr.modules]
    assert not any(grid[0]) and not any(row[0] for row in grid[:n + 2 * border])  # quiet zone


def test_harness_play_on_another_address_prints_the_token_url_and_who_connects(tmp_path):
    from lab_helpers import ws_session

    p = PlayProcess(["--data", str(tmp_path / "d"), "--port", "0", "--host", "127.0.0.2",
                     *FAST], tmp_path)
    try:
        assert p.url.startswith("http://127.0.0.2:") and "/?k=" in p.url
        import time

        deadline = time.monotonic() + 10  # the next line of the console may still be coming
        while time.monotonic() < deadline and "QR code" not in p.output:
            time.sleep(0.05)
        assert "lab mode" in p.output and "QR code" in p.output
        base, token = p.url.split("/?k=")
        here = base.split("//")[1]
        host, port = here.split(":")
        assert request(host, int(port), "/", {"Host": here})[0] == 403
        assert request(host, int(port), f"/?k={token}", {"Host": here})[0] == 200
        got, _, refused = ws_session(f"ws://{here}/ws?k={token}", [{"t": "hello", "token": None}],
                                     f"http://{here}", wait_s=0.5)
        assert not refused and got[0]["t"] == "hello"
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and "left: " not in p.output:
            time.sleep(0.05)
        assert "connected: 127.0." in p.output and "1 page(s) connected" in p.output
        assert "left: " in p.output
    finally:
        p.kill()
