"""Who may talk to a ``harness play`` / ``harness view`` server: the ``Host`` and ``Origin``
checks and the lab-mode access token, as one ASGI middleware (docs/web.md, "Lab mode").

* **Host** is checked on every HTTP request and WebSocket handshake, on loopback too: only the
  names the server was started for (``127.0.0.1:PORT``, ``localhost:PORT`` on loopback; the
  ``--host`` address, the machine's name and any ``--allow-host`` names otherwise) are
  served, so a DNS-rebinding page cannot read ``/api/*``.
* **Origin**, when a browser sends it, must be this server's own (``http://HOST:PORT`` with an
  allowed host); a WebSocket handshake without an ``Origin`` is refused too (every browser
  sends one), so no page of another site can start or play a recorded game.
* **Token** (lab mode, any ``--host`` other than 127.0.0.1): the URL the console prints carries
  ``?k=TOKEN``; the first request with it sets a ``SameSite=Strict``, ``HttpOnly`` cookie, and
  every later request and the WebSocket must carry the cookie (or ``k``). Compared in constant
  time.

A refused HTTP request gets 403 with a one-line reason; a refused WebSocket handshake is closed
(code 1008) before it is accepted. Each refusal is logged once per reason and peer.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import secrets
from collections.abc import Iterable
from http.cookies import SimpleCookie
from urllib.parse import parse_qs, urlsplit

log = logging.getLogger("harness.web")

COOKIE = "harness_key"
TOKEN_PARAM = "k"
DEFAULT_HOST = "127.0.0.1"


def is_default_host(host: str) -> bool:
    """Whether ``host`` is the default loopback address (no token needed there)."""
    return host == DEFAULT_HOST


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (``127.0.0.0/8``, ``::1``)."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def new_token() -> str:
    """A fresh access token (128 bits, URL-safe)."""
    return secrets.token_urlsafe(16)


def _headers(scope) -> dict[str, str]:
    out: dict[str, str] = {}
    for k, v in scope.get("headers", ()):
        out.setdefault(k.decode("latin-1").lower(), v.decode("latin-1"))
    return out


class Guard:
    """ASGI middleware: Host, Origin and (lab mode) token checks on every route.

    Args:
        app: the Starlette application.
        hosts: the host names / addresses the server answers to (without the port).
        port: the port it listens on (filled in by :meth:`bind_port` when it was 0).
        token: the access token, or ``None`` (default loopback: no token).
    """

    def __init__(self, app, hosts: Iterable[str] = (DEFAULT_HOST, "localhost"), port: int = 0,
                 token: str | None = None) -> None:
        self.app = app
        self.hosts = {h.lower().strip("[]") for h in hosts}
        self.port = int(port)
        self.token = token
        self._logged: set[tuple[str, str]] = set()

    def bind_port(self, port: int) -> None:
        """The actual port (after binding port 0)."""
        self.port = int(port)

    # -- checks -----------------------------------------------------------------------------

    def _host_ok(self, value: str) -> bool:
        if not value:
            return False
        try:
            parts = urlsplit("//" + value)
            name, port = (parts.hostname or "").lower(), parts.port
        except ValueError:
            return False
        return name in self.hosts and (port or 80) == self.port

    def _origin_ok(self, value: str) -> bool:
        try:
            parts = urlsplit(value)
        except ValueError:
            return False
        if parts.scheme not in ("http", "https") or not parts.netloc:
            return False
        return self._host_ok(parts.netloc)

    def _token_ok(self, scope, headers: dict[str, str]) -> tuple[bool, bool]:
        """(allowed, came in the query string)."""
        if self.token is None:
            return True, False
        q = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        given = (q.get(TOKEN_PARAM) or [""])[0]
        if given and hmac.compare_digest(given.encode(), self.token.encode()):
            return True, True
        cookie = SimpleCookie()
        try:
            cookie.load(headers.get("cookie", ""))
        except Exception:  # noqa: BLE001 - a malformed cookie header is no token
            return False, False
        morsel = cookie.get(COOKIE)
        ok = morsel is not None and hmac.compare_digest(morsel.value.encode(),
                                                        self.token.encode())
        return ok, False

    def check(self, scope) -> tuple[str | None, bool]:
        """(the reason to refuse, or ``None``; whether to set the token cookie)."""
        h = _headers(scope)
        if not self._host_ok(h.get("host", "")):
            return f"Host {h.get('host', '')!r} is not this server", False
        origin = h.get("origin")
        if scope["type"] == "websocket" and not origin:
            return "WebSocket without an Origin", False
        if origin is not None and not self._origin_ok(origin):
            return f"Origin {origin!r} is not this server", False
        ok, via_query = self._token_ok(scope, h)
        if not ok:
            return "missing or wrong access token (open the URL the console printed)", False
        return None, via_query

    def _log(self, scope, reason: str) -> None:
        peer = (scope.get("client") or ("?", 0))[0]
        key = (peer, reason.split(" ", 1)[0])
        if key not in self._logged and len(self._logged) < 1000:
            self._logged.add(key)
            log.warning("refused %s %s from %s: %s", scope["type"], scope.get("path", ""),
                        peer, reason)

    # -- ASGI -------------------------------------------------------------------------------

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        reason, set_cookie = self.check(scope)
        if reason is not None:
            self._log(scope, reason)
            if scope["type"] == "websocket":
                await receive()  # websocket.connect
                await send({"type": "websocket.close", "code": 1008, "reason": "refused"})
                return
            body = f"refused: {reason}\n".encode()
            await send({"type": "http.response.start", "status": 403,
                        "headers": [(b"content-type", b"text/plain; charset=utf-8"),
                                    (b"content-length", str(len(body)).encode())]})
            await send({"type": "http.response.body", "body": body})
            return
        if not set_cookie or scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        cookie = (f"{COOKIE}={self.token}; Path=/; HttpOnly; SameSite=Strict").encode()

        async def send_with_cookie(msg) -> None:
            if msg["type"] == "http.response.start":
                msg = {**msg, "headers": [*msg.get("headers", []), (b"set-cookie", cookie)]}
            await send(msg)

        await self.app(scope, receive, send_with_cookie)


__all__ = ["COOKIE", "DEFAULT_HOST", "Guard", "TOKEN_PARAM", "is_default_host", "is_loopback",
           "new_token"]
