"""The web servers: ``harness play`` (pages, one WebSocket per page) and ``harness view``
(read-only JSON for the viewer page), Starlette on uvicorn, on 127.0.0.1 only.

Messages of the play socket (JSON objects, ``t`` = type):

* page -> server: ``hello {token}`` first (``null`` for a new page); then ``keys {acc, dec,
  seq}`` on every key change, ``start {name}`` (free play), ``register {member, gender,
  age_group, age, consent}``, ``ready`` (protocol sessions), ``ping {ts}``.
* server -> page: ``hello {token, mode}``, then ``screen {screen, ...}`` (what to show),
  ``game {phase, role, initial, layout, ...}`` (a game's countdown / play / feedback) and
  ``frame {f, s, chg, ack}`` after every simulated frame (``s`` = ped_x, ped_v, veh_y, veh_v;
  ``ack`` = the ``seq`` of the key state that frame applied), ``pong {ts}``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import socket
import threading
from pathlib import Path
from typing import Any

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, HTMLResponse, JSONResponse
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from harness.web.modes import Mode
from harness.web.people import Hub

STATIC = Path(__file__).resolve().parent / "static"
HOST = "127.0.0.1"  # never another interface: the server has no authentication
log = logging.getLogger("harness.web")


def _no_cache(resp):
    resp.headers["Cache-Control"] = "no-store"
    return resp


def play_app(mode: Mode) -> Starlette:
    """The ``harness play`` application for one mode."""
    hub = Hub()

    async def index(request: Request):
        return _no_cache(FileResponse(STATIC / "play.html"))

    async def status(request: Request):
        return JSONResponse(mode.status())

    async def writer(ws: WebSocket, queue: asyncio.Queue[str]) -> None:
        while True:
            text = await queue.get()
            await ws.send_text(text)

    async def play_socket(ws: WebSocket) -> None:
        await ws.accept()
        try:
            hello = json.loads(await asyncio.wait_for(ws.receive_text(), 30))
        except (TimeoutError, json.JSONDecodeError, WebSocketDisconnect, KeyError):
            with contextlib.suppress(Exception):
                await ws.close()
            return
        token = hello.get("token") if isinstance(hello, dict) else None
        person, created = hub.get_or_create(token if isinstance(token, str) else None)
        await ws.send_text(json.dumps({"t": "hello", "token": person.token, "mode": mode.kind}))
        queue = person.attach()
        mode.on_connect(person, created)
        out = asyncio.get_running_loop().create_task(writer(ws, queue))
        try:
            while True:
                raw = await ws.receive_text()
                try:
                    msg = json.loads(raw)
                except json.JSONDecodeError:
                    continue
                if not isinstance(msg, dict):
                    continue
                kind = msg.get("t")
                if kind == "keys":
                    try:
                        person.keys(bool(msg.get("acc")), bool(msg.get("dec")),
                                    int(msg.get("seq", 0)))
                    except (TypeError, ValueError):
                        continue
                elif kind == "ping":
                    person.send({"t": "pong", "ts": msg.get("ts")})
                else:
                    mode.on_message(person, msg)
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            person.detach(queue)
            out.cancel()

    @contextlib.asynccontextmanager
    async def lifespan(app):
        await mode.start()
        try:
            yield
        finally:
            await mode.stop()

    return Starlette(routes=[
        Route("/", index), Route("/api/status", status), WebSocketRoute("/ws", play_socket),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ], lifespan=lifespan)


def _err(status: int, msg: str) -> JSONResponse:
    return JSONResponse({"error": msg}, status_code=status)


def _int(request: Request, key: str, default: int) -> int:
    """An integer query parameter (``default`` when missing or not a number)."""
    try:
        return int(request.query_params.get(key, default))
    except ValueError:
        return default


def view_app(run=None, games=None, report_html: str | None = None) -> Starlette:
    """The read-only ``harness view`` application.

    Args:
        run: a :class:`harness.web.viewdata.RunView` (or ``None``: games only).
        games: a :class:`harness.web.viewdata.GamesView` (or ``None``).
        report_html: the static HTML report with links into this viewer.
    """

    async def index(request: Request):
        return _no_cache(FileResponse(STATIC / "view.html"))

    async def info(request: Request):
        d: dict[str, Any] = {"run": None, "games": None}
        if run is not None:
            d["run"] = {"path": str(run.path), "info": run.info, "facets": run.facets(),
                        "data_matches": run.data_matches,
                        "data_name": run.data.dataset.name,
                        "synthetic": bool(run.data.dataset.synthetic)}
        if games is not None:
            d["games"] = {"name": games.name, "total": len(games),
                          "synthetic": bool(games.synthetic)}
        return JSONResponse(d)

    async def leaderboard(request: Request):
        if run is None:
            return _err(404, "no run directory")
        return JSONResponse(await asyncio.to_thread(run.leaderboard))

    async def keyframes(request: Request):
        if run is None:
            return _err(404, "no run directory")
        q = request.query_params
        return JSONResponse(run.keyframes(
            agent=q.get("agent", ""), model=q.get("model", ""), strategy=q.get("strategy", ""),
            kind=q.get("kind", ""), role=q.get("role", ""), violation=q.get("violation", ""),
            offset=_int(request, "offset", 0), limit=_int(request, "limit", 200)))

    async def keyframe(request: Request):
        if run is None:
            return _err(404, "no run directory")
        q = request.query_params
        try:
            d = await asyncio.to_thread(run.keyframe, q.get("agent", ""),
                                        q.get("keyframe_id", ""))
        except KeyError as exc:
            return _err(404, str(exc.args[0]))
        return JSONResponse(d)

    async def game_list(request: Request):
        if games is None:
            return _err(404, "no games directory")
        return JSONResponse(games.games(_int(request, "offset", 0), _int(request, "limit", 200)))

    async def game(request: Request):
        if games is None:
            return _err(404, "no games directory")
        try:
            return JSONResponse(games.game(request.query_params.get("game_id", "")))
        except KeyError as exc:
            return _err(404, str(exc.args[0]))

    async def report(request: Request):
        if report_html is None:
            return _err(404, "no report")
        return HTMLResponse(report_html)

    return Starlette(routes=[
        Route("/", index), Route("/api/info", info), Route("/api/leaderboard", leaderboard),
        Route("/api/keyframes", keyframes), Route("/api/keyframe", keyframe),
        Route("/api/games", game_list), Route("/api/game", game), Route("/report", report),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ])


def bind(port: int = 0) -> socket.socket:
    """A listening socket on 127.0.0.1 (port 0 = a free one), TCP_NODELAY set.

    Raises:
        OSError: the port is taken (the message names it).
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    try:
        sock.bind((HOST, port))
    except OSError as exc:
        sock.close()
        raise OSError(f"cannot listen on {HOST}:{port}: {exc.strerror}") from None
    sock.listen(64)
    sock.set_inheritable(True)
    return sock


def _config(app):
    import uvicorn

    return uvicorn.Config(app, log_level="warning", lifespan="on", ws="websockets-sansio",
                          ws_ping_interval=20.0, ws_ping_timeout=20.0)


def serve(app, port: int = 0, on_ready=None) -> None:
    """Serve ``app`` on 127.0.0.1 in this thread until interrupted."""
    import uvicorn

    sock = bind(port)
    server = uvicorn.Server(_config(app))
    if on_ready is not None:
        on_ready(f"http://{HOST}:{sock.getsockname()[1]}/")
    server.run(sockets=[sock])


class ServerThread:
    """A server running in a background thread (tests, benchmarks); :meth:`stop` ends it.

    Attributes:
        url: ``http://127.0.0.1:PORT/``.
    """

    def __init__(self, app, port: int = 0, timeout_s: float = 20.0) -> None:
        import uvicorn

        self._sock = bind(port)
        self.port = self._sock.getsockname()[1]
        self.url = f"http://{HOST}:{self.port}/"
        self._server = uvicorn.Server(_config(app))
        self._thread = threading.Thread(target=self._server.run,
                                         kwargs={"sockets": [self._sock]}, daemon=True)
        self._thread.start()
        deadline = threading.Event()
        for _ in range(int(timeout_s / 0.02)):
            if self._server.started:
                break
            deadline.wait(0.02)
        else:
            self.stop()
            raise RuntimeError(f"server on {self.url} did not start in {timeout_s} s")

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop the server and wait for its thread."""
        self._server.should_exit = True
        self._thread.join(timeout_s)
        self._sock.close()

    def __enter__(self) -> ServerThread:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


__all__ = ["HOST", "STATIC", "ServerThread", "bind", "play_app", "serve", "view_app"]
