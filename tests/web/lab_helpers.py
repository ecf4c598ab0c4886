"""Servers and clients of the lab tests: ``harness play`` as a real process, raw HTTP requests
with chosen headers, and a raw WebSocket client (loopback only)."""

from __future__ import annotations

import http.client
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
FAST = ["--speed", "4", "--countdown", "0.3", "--feedback", "0.5"]


class PlayProcess:
    """``harness play`` in its own process (stderr collected); :attr:`url` once it serves."""

    def __init__(self, args: list[str], tmp: Path, timeout_s: float = 60.0) -> None:
        env = {**os.environ, "HARNESS_CACHE_DIR": str(tmp / "cache"),
               "HARNESS_DATA_DIR": str(tmp / "userdata"), "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen([sys.executable, "-m", "harness.cli", "play", *args],
                                     cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._ready = threading.Event()
        self.url: str | None = None
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not self._ready.is_set() and self.proc.poll() is None:
            self._ready.wait(0.05)
        if self.url is None and self.proc.poll() is None:
            self.kill()
            raise RuntimeError("harness play did not start: " + "".join(self.lines))

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line)
            m = re.search(r" on (http://\S+) ", line)
            if m and self.url is None:
                self.url = m.group(1)
                self._ready.set()

    def wait(self, timeout_s: float = 60.0) -> int:
        rc = self.proc.wait(timeout_s)
        self._reader.join(timeout_s)  # stderr read to its end
        return rc

    @property
    def output(self) -> str:
        return "".join(self.lines)

    def kill(self) -> None:
        """SIGKILL (a crash): the OS releases the data directory's lock."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(30)


def request(host: str, port: int, path: str = "/", headers: dict[str, str] | None = None):
    """GET with exactly the given headers (``Host`` included): (status, headers, body)."""
    conn = http.client.HTTPConnection(host, port, timeout=10)
    conn.putrequest("GET", path, skip_host=True, skip_accept_encoding=True)
    for k, v in (headers or {}).items():
        conn.putheader(k, v)
    conn.endheaders()
    r = conn.getresponse()
    body = r.read().decode("utf-8", "replace")
    conn.close()
    return r.status, dict(r.getheaders()), body


def ws_session(url: str, messages: list, origin: str | None, *, raw: bool = False,
               wait_s: float = 2.0, headers: dict[str, str] | None = None):
    """Open a WebSocket, send ``messages`` (JSON-encoded unless ``raw``), collect what comes
    back until the server closes or ``wait_s`` passes: (received, close code or None, refused).
    """
    from websockets.exceptions import ConnectionClosed, InvalidStatus
    from websockets.sync.client import connect

    extra = dict(headers or {})
    if origin is not None:
        extra["Origin"] = origin
    got: list = []
    try:
        with connect(url, additional_headers=extra, open_timeout=10,
                     max_size=2**22) as ws:
            end = time.monotonic() + wait_s
            try:
                for m in messages:
                    ws.send(m if raw else json.dumps(m))
                while time.monotonic() < end:
                    try:
                        got.append(json.loads(ws.recv(timeout=max(0.05, end - time.monotonic()))))
                    except TimeoutError:
                        break
            except ConnectionClosed as exc:
                return got, exc.rcvd.code if exc.rcvd else None, False
            return got, None, False
    except InvalidStatus:
        return got, None, True


class Member(threading.Thread):
    """A scripted participant over a raw WebSocket (loopback): says hello, registers as
    ``member``, presses "I am ready" on the instructions and then only listens; every message
    is kept with its arrival time (``time.time()``, the clock of ``ends_at_ms``)."""

    def __init__(self, url: str, member: int, origin: str, *, timeout_s: float = 120.0,
                 headers: dict[str, str] | None = None) -> None:
        super().__init__(daemon=True)
        self.url, self.member, self.origin = url, member, origin
        self.timeout_s, self.headers = timeout_s, dict(headers or {})
        self.got: list[tuple[float, dict]] = []
        self.error: BaseException | None = None

    def run(self) -> None:
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect

        end = time.monotonic() + self.timeout_s
        try:
            with connect(self.url, additional_headers={"Origin": self.origin, **self.headers},
                         open_timeout=10) as ws:
                ws.send(json.dumps({"t": "hello", "token": None}))
                ws.send(json.dumps({"t": "register", "member": self.member, "gender": "F",
                                    "age_group": "<30", "age": "", "consent": True}))
                while time.monotonic() < end:
                    try:
                        m = json.loads(ws.recv(timeout=1.0))
                    except TimeoutError:
                        continue
                    self.got.append((time.time(), m))
                    if m.get("screen") == "instructions":
                        ws.send(json.dumps({"t": "ready"}))
                    if m.get("screen") == "done":
                        return
        except ConnectionClosed:
            return
        except BaseException as exc:  # noqa: BLE001 - reported by the test
            self.error = exc

    def screens(self, name: str) -> list[tuple[float, dict]]:
        return [(t, m) for t, m in self.got if m.get("screen") == name]
