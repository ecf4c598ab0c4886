"""The web servers: ``harness play`` (pages, one WebSocket per page) and ``harness view``
(read-only JSON for the viewer page), Starlette on uvicorn, on 127.0.0.1 by default; another
``--host`` serves a lab, with an access token (:mod:`harness.web.guard`, docs/web.md).

Messages of the play socket (JSON objects, ``t`` = type):

* page -> server: ``hello {token}`` first (``null`` for a new page); then ``keys {acc, dec,
  seq}`` on every key change, ``start {name}`` (free play), ``register {member, gender,
  age_group, age, consent}``, ``ready`` (protocol sessions), ``ping {ts}``.
* server -> page: ``hello {token, mode}``, then ``screen {screen, ...}`` (what to show),
  ``game {phase, role, initial, layout, ...}`` (a game's countdown / play / feedback) and
  ``frame {f, s, chg, ack}`` after every simulated frame (``s`` = ped_x, ped_v, veh_y, veh_v;
  ``ack`` = the ``seq`` of the key state that frame applied), ``pong {ts}``.

A page over the rate of :class:`~harness.web.messages.TokenBucket`, or sending a bad message,
is closed with one log line; every response carries the security headers of
:mod:`harness.web.guard`.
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

from harness.web.guard import DEFAULT_HOST, TOKEN_PARAM, Guard, is_loopback
from harness.web.messages import (
    BURST,
    CLOSE_POLICY,
    CLOSE_TOO_BIG,
    MAX_MESSAGE,
    RATE_PER_S,
    BadMessage,
    TokenBucket,
    parse_message,
)
from harness.web.modes import Mode
from harness.web.people import Hub

STATIC = Path(__file__).resolve().parent / "static"
HOST = DEFAULT_HOST  # loopback by default; --host serves a lab (token, docs/web.md)
log = logging.getLogger("harness.web")
#: Largest WebSocket frame the protocol layer reads (bytes); a longer one is closed (1009)
#: and logged; below it, messages over :data:`MAX_MESSAGE` characters are refused too.
MAX_FRAME = MAX_MESSAGE * 4
#: Largest page of /api/keyframes and /api/games.
MAX_LIMIT = 1000


def _no_cache(resp):
    resp.headers["Cache-Control"] = "no-store"
    return resp


def play_app(mode: Mode, hub: Hub | None = None, on_event=None) -> Starlette:
    """The ``harness play`` application for one mode.

    Args:
        mode: the play mode.
        hub: the people (default: a new :class:`Hub`).
        on_event: called with one line whenever a page connects or leaves (the console's
            "who is connected"); default: logged.
    """
    hub = hub if hub is not None else Hub()
    tell = on_event or (lambda line: log.info("%s", line))

    async def index(request: Request):
        return _no_cache(FileResponse(STATIC / "play.html"))

    async def status(request: Request):
        return JSONResponse(mode.status())

    async def play_socket(ws: WebSocket) -> None:
        await ws.accept()
        peer = "%s:%s" % (ws.client or ("?", 0))
        try:
            first = await asyncio.wait_for(ws.receive(), 30)
            if first["type"] == "websocket.disconnect":
                _log_disconnect(first, peer, "new page")
                return
            hello = parse_message(first)
            if hello["t"] != "hello":
                raise BadMessage(f"expected hello first, got {hello['t']!r}")
        except (TimeoutError, BadMessage) as exc:
            code = getattr(exc, "code", CLOSE_POLICY)
            log.warning("closing %s: %s", peer, str(exc) or "no hello within 30 s")
            with contextlib.suppress(Exception):
                await ws.close(code)
            return
        except (WebSocketDisconnect, RuntimeError):
            return
        person, created = hub.get_or_create(hello.get("token"))
        await ws.send_text(json.dumps({"t": "hello", "token": person.token, "mode": mode.kind}))
        queue = person.attach()
        mode.on_connect(person, created)
        tell(f"connected: {peer} ({person.label}) - {hub.n_connected} page(s) connected")
        out = asyncio.get_running_loop().create_task(_writer(ws, queue, peer))
        try:
            await _receive_loop(ws, person, mode, peer)
        finally:
            person.detach(queue)
            out.cancel()
            hub.release(person, mode.holds)
            tell(f"left: {peer} ({person.label}) - {hub.n_connected} page(s) connected")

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


async def _writer(ws: WebSocket, queue: asyncio.Queue[str], peer: str) -> None:
    """Send the person's queued messages; the first failure is logged once and ends it."""
    while True:
        text = await queue.get()
        try:
            await ws.send_text(text)
        except Exception as exc:  # noqa: BLE001 - the connection is gone; the reader ends it
            log.info("sending to %s failed (%s); the connection is closed",
                     peer, type(exc).__name__)
            return


def _log_disconnect(frame: dict[str, Any], peer: str, label: str) -> None:
    """One line when the protocol layer closed the connection for a frame over
    :data:`MAX_FRAME` bytes (code 1009); an ordinary close says nothing here."""
    if frame.get("code") == CLOSE_TOO_BIG:
        log.warning("closing %s (%s): %s", peer, label,
                    frame.get("reason") or f"a frame over the limit of {MAX_FRAME} bytes")


async def _receive_loop(ws: WebSocket, person, mode: Mode, peer: str) -> None:
    """Read and dispatch messages until the page leaves, sends a bad message or floods.

    Each message is followed by a turn of the event loop, so a burst a page sent (already
    buffered, read without waiting) cannot hold up the games' clocks and the other pages'
    frames; a page over the token bucket's rate (:class:`TokenBucket`) is closed."""
    bucket = TokenBucket()
    while True:
        try:
            frame = await ws.receive()
        except (WebSocketDisconnect, RuntimeError):
            return
        if frame["type"] == "websocket.disconnect":
            _log_disconnect(frame, peer, person.label)
            return
        try:
            if not bucket.take():
                raise BadMessage(f"more than {BURST} messages at once (a page sends at most "
                                 f"{RATE_PER_S:.0f} a second): a flood")
            msg = parse_message(frame)
        except BadMessage as exc:
            log.warning("closing %s (%s): %s", peer, person.label, exc)
            with contextlib.suppress(Exception):
                await ws.close(exc.code)
            return
        kind = msg["t"]
        if kind == "keys":
            person.keys(msg.get("acc", False), msg.get("dec", False), msg.get("seq", 0))
        elif kind == "ping":
            person.send({"t": "pong", "ts": msg.get("ts")})
        elif kind != "hello":
            mode.on_message(person, msg)
        await asyncio.sleep(0)  # the games' clocks and the other pages go first


def _err(status: int, msg: str) -> JSONResponse:
    return JSONResponse({"error": msg}, status_code=status)


class BadQuery(ValueError):
    """A query parameter out of its range (answered 400 with the message)."""


def _int(request: Request, key: str, default: int, low: int = 0, high: int | None = None) -> int:
    """An integer query parameter: ``default`` when missing, capped at ``high``.

    Raises:
        BadQuery: not an integer, or below ``low``.
    """
    raw = request.query_params.get(key)
    if raw is None or raw == "":
        return default
    try:
        v = int(raw)
    except ValueError:
        raise BadQuery(f"{key}={raw[:20]!r}: expected a whole number") from None
    if v < low:
        raise BadQuery(f"{key}={v}: expected {low} or more")
    return v if high is None else min(v, high)


def _page(request: Request) -> tuple[int, int]:
    """``offset`` (>= 0) and ``limit`` (1 .. :data:`MAX_LIMIT`) of a list request."""
    return _int(request, "offset", 0), _int(request, "limit", 200, 1, MAX_LIMIT)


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
        return JSONResponse(_info(run, games))

    async def leaderboard(request: Request):
        if run is None:
            return _err(404, "no run directory")
        try:
            return JSONResponse(await asyncio.to_thread(run.leaderboard))
        except KeyError as exc:
            return _err(404, str(exc.args[0]))

    async def keyframes(request: Request):
        if run is None:
            return _err(404, "no run directory")
        q = request.query_params
        try:
            offset, limit = _page(request)
        except BadQuery as exc:
            return _err(400, str(exc))
        return JSONResponse(run.keyframes(
            agent=q.get("agent", ""), model=q.get("model", ""), strategy=q.get("strategy", ""),
            kind=q.get("kind", ""), role=q.get("role", ""), violation=q.get("violation", ""),
            offset=offset, limit=limit))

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
        try:
            offset, limit = _page(request)
        except BadQuery as exc:
            return _err(400, str(exc))
        return JSONResponse(games.games(offset, limit))

    async def game(request: Request):
        if games is None:
            return _err(404, "no games directory")
        try:
            return JSONResponse(await asyncio.to_thread(
                games.game, request.query_params.get("game_id", "")))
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


def _info(run, games) -> dict[str, Any]:
    """``/api/info``: what the viewer shows of the run and the games (no absolute path)."""
    d: dict[str, Any] = {"run": None, "games": None}
    if run is not None:
        d["run"] = {"name": run.path.name, "info": _no_paths(run.info), "facets": run.facets(),
                    "data_matches": run.data_matches, "data_name": run.data.dataset.name,
                    "synthetic": bool(run.data.dataset.synthetic)}
    if games is not None:
        d["games"] = {"name": games.name, "total": len(games),
                      "synthetic": bool(games.synthetic), "note": games.synthetic_note}
    return d


def _no_paths(info: Any) -> Any:
    """The run's info without absolute paths (a path becomes its last part): the viewer
    shows what was run, not where the files are on this machine."""
    if isinstance(info, dict):
        return {k: _no_paths(v) for k, v in info.items()}
    if isinstance(info, list):
        return [_no_paths(v) for v in info]
    if isinstance(info, str) and (info.startswith("/") or info[1:3] in (":\\", ":/")):
        return Path(info).name
    return info


def bind(port: int = 0, host: str = HOST) -> socket.socket:
    """A listening socket on ``host`` (port 0 = a free one), TCP_NODELAY set.

    Raises:
        OSError: the address cannot be bound (the message names it).
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise OSError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
    sock.listen(64)
    sock.set_inheritable(True)
    return sock


def _config(app):
    import uvicorn

    from harness.web.transport import ClosingWebSocketProtocol

    return uvicorn.Config(app, log_level="warning", lifespan="on", ws=ClosingWebSocketProtocol,
                          ws_ping_interval=20.0, ws_ping_timeout=20.0,
                          ws_max_size=MAX_FRAME)


def one_torch_thread() -> None:
    """torch at one thread in the servers: a policy's forward pass per 50-ms frame is tiny,
    and intra-op threads only contend with the event loop on a loaded machine (issue 25:
    an ``rl:base`` frame 11.6 ms CPU with two threads, 1.2 ms with one)."""
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a dependency
        return
    torch.set_num_threads(1)


class _Once(logging.Filter):
    """Let asyncio's "socket.send() raised exception." through once per server."""

    def __init__(self) -> None:
        super().__init__()
        self.seen = False

    def filter(self, record: logging.LogRecord) -> bool:
        if "socket.send() raised exception" not in record.getMessage():
            return True
        if self.seen:
            return False
        self.seen = True
        return True


def guarded(app, host: str, port: int, token: str | None = None,
            allow_hosts: tuple[str, ...] = ()) -> Guard:
    """``app`` behind the Host / Origin / token checks (:mod:`harness.web.guard`)."""
    return Guard(app, served_names(host, allow_hosts), port, token)


def served_names(host: str, allow_hosts: tuple[str, ...] = ()) -> set[str]:
    """The Host names the server answers to: the bound address (and ``localhost`` on
    loopback); for a wildcard address, also this machine's name and addresses."""
    names = {host, *allow_hosts}
    if is_loopback(host):
        names |= {"localhost"} if host != "::1" else {"localhost", "::1"}
    if host in ("0.0.0.0", "::"):
        names |= {"127.0.0.1", "localhost", socket.gethostname(), socket.getfqdn()}
        names.add(primary_address())
    return {n for n in names if n}


def primary_address() -> str:
    """This machine's address on its default route (no packet is sent), or 127.0.0.1."""
    with contextlib.suppress(OSError), socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.connect(("192.0.2.1", 9))  # TEST-NET-1: routing only
        return s.getsockname()[0]
    return "127.0.0.1"


def public_url(host: str, port: int, token: str | None) -> str:
    """The address people open (with ``?k=TOKEN`` in lab mode)."""
    shown = primary_address() if host in ("0.0.0.0", "::") else host
    shown = f"[{shown}]" if ":" in shown else shown
    return f"http://{shown}:{port}/" + (f"?{TOKEN_PARAM}={token}" if token else "")


def serve(app, port: int = 0, on_ready=None, *, host: str = HOST, token: str | None = None,
          allow_hosts: tuple[str, ...] = ()) -> None:
    """Serve ``app`` on ``host`` in this thread until interrupted (torch at one thread)."""
    import uvicorn

    one_torch_thread()
    logging.getLogger("asyncio").addFilter(_Once())
    sock = bind(port, host)
    real = sock.getsockname()[1]
    server = uvicorn.Server(_config(guarded(app, host, real, token, allow_hosts)))
    if on_ready is not None:
        on_ready(public_url(host, real, token))
    server.run(sockets=[sock])


class ServerThread:
    """A server running in a background thread (tests, benchmarks); :meth:`stop` ends it.

    Args:
        app: the application (served behind :class:`~harness.web.guard.Guard`).
        port: 0 = a free one.
        host: the address (default 127.0.0.1).
        token: lab mode's access token (``None``: none).

    Attributes:
        url: ``http://HOST:PORT/`` (with ``?k=TOKEN`` when there is a token).
    """

    def __init__(self, app, port: int = 0, timeout_s: float = 20.0, *, host: str = HOST,
                 token: str | None = None) -> None:
        import uvicorn

        self._sock = bind(port, host)
        self.port = self._sock.getsockname()[1]
        self.host = host
        self.url = public_url(host, self.port, token)
        self.base = f"http://{host}:{self.port}/"
        self.guard = guarded(app, host, self.port, token)
        self._server = uvicorn.Server(_config(self.guard))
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


__all__ = ["HOST", "STATIC", "ServerThread", "bind", "guarded", "one_torch_thread", "play_app",
           "public_url", "serve", "served_names", "view_app"]
