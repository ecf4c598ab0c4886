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
  ``?k=TOKEN``; the first request with it sets a ``SameSite=Strict``, ``HttpOnly`` cookie named
  after the server's port (:func:`cookie_name`: a browser sends every port's cookies to every
  port of a host, so two servers on one machine must not share a name), and every later
  request and the WebSocket must carry the cookie (or ``k``). Compared in constant time.
* **Refusals** are logged per peer address: the first of a window (:attr:`Guard.window_s`,
  a minute) at once, the rest of the window as one summary line. After
  :data:`LOCKOUT_AFTER` wrong tokens from one address, that address is refused for
  :data:`LOCKOUT_S` seconds, the right token included (one line says so).
* **Headers** of every response, refusals included (:data:`SECURITY_HEADERS`): a
  Content-Security-Policy without inline scripts (``script-src 'self'``, so a value a page
  failed to escape cannot run), ``frame-ancestors 'none'`` / ``X-Frame-Options: DENY`` (no
  foreign page frames ours), ``nosniff`` and ``Referrer-Policy: no-referrer`` (the token never
  leaves in a Referer).

A refused HTTP request gets 403 with a one-line reason; a refused WebSocket handshake is closed
(code 1008) before it is accepted.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import secrets
import time
from collections.abc import Iterable
from http.cookies import SimpleCookie
from urllib.parse import parse_qs, urlsplit

log = logging.getLogger("harness.web")

COOKIE = "harness_key"
TOKEN_PARAM = "k"
DEFAULT_HOST = "127.0.0.1"
#: Wrong tokens from one address before it is locked out, and for how long (s).
LOCKOUT_AFTER, LOCKOUT_S = 20, 300.0
#: The policy of every page: scripts and styles only from the server's own files, no inline
#: script or handler, no plugin, no framing, WebSocket / fetch to the own origin only.
CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
       "connect-src 'self'; base-uri 'none'; form-action 'none'; object-src 'none'; "
       "frame-ancestors 'none'")
#: The run's own report.html keeps its inline <style>; still no script of any kind.
REPORT_CSP = CSP.replace("style-src 'self'", "style-src 'self' 'unsafe-inline'")
SECURITY_HEADERS = ((b"x-content-type-options", b"nosniff"), (b"x-frame-options", b"DENY"),
                    (b"referrer-policy", b"no-referrer"))


def cookie_name(port: int) -> str:
    """The access cookie of the server on ``port`` (cookies are shared by every port of a
    host: one name per server keeps a second server from replacing the first one's)."""
    return f"{COOKIE}_{int(port)}"


def with_security_headers(headers, path: str = "") -> list:
    """``headers`` (ASGI pairs) plus :data:`SECURITY_HEADERS` and the page's CSP (the
    application's own CSP, if it set one, is kept)."""
    out = [(k, v) for k, v in headers if k.lower() not in {h for h, _ in SECURITY_HEADERS}]
    if not any(k.lower() == b"content-security-policy" for k, _ in out):
        csp = REPORT_CSP if path == "/report" else CSP
        out.append((b"content-security-policy", csp.encode()))
    return [*out, *SECURITY_HEADERS]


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
        self.window_s = 60.0
        self._window: dict[str, list] = {}  # peer -> [window start, refusals since the first]
        self._wrong: dict[str, int] = {}  # peer -> wrong tokens so far
        self._locked: dict[str, float] = {}  # peer -> locked out until (time.monotonic())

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

    def _token_ok(self, scope, headers: dict[str, str]) -> tuple[bool, bool, bool]:
        """(allowed, came in the query string, a wrong token was given)."""
        if self.token is None:
            return True, False, False
        q = parse_qs(scope.get("query_string", b"").decode("latin-1"))
        given = (q.get(TOKEN_PARAM) or [""])[0]
        if given and hmac.compare_digest(given.encode(), self.token.encode()):
            return True, True, False
        cookie = SimpleCookie()
        try:
            cookie.load(headers.get("cookie", ""))
        except Exception:  # noqa: BLE001 - a malformed cookie header is no token
            return False, False, bool(given)
        morsel = cookie.get(cookie_name(self.port))
        ok = morsel is not None and hmac.compare_digest(morsel.value.encode(),
                                                        self.token.encode())
        return ok, False, not ok and (bool(given) or morsel is not None)

    def check(self, scope) -> tuple[str | None, bool]:
        """(the reason to refuse, or ``None``; whether to set the token cookie)."""
        h = _headers(scope)
        peer = _peer(scope)
        until = self._locked.get(peer)
        if until is not None and time.monotonic() < until:
            return (f"this address is locked out after {LOCKOUT_AFTER} wrong access tokens "
                    f"(for {until - time.monotonic():.0f} s more)"), False
        if not self._host_ok(h.get("host", "")):
            return f"Host {h.get('host', '')!r} is not this server", False
        origin = h.get("origin")
        if scope["type"] == "websocket" and not origin:
            return "WebSocket without an Origin", False
        if origin is not None and not self._origin_ok(origin):
            return f"Origin {origin!r} is not this server", False
        ok, via_query, wrong = self._token_ok(scope, h)
        if not ok:
            if wrong:
                self._count_wrong(peer)
            return "missing or wrong access token (open the URL the console printed)", False
        return None, via_query

    def _count_wrong(self, peer: str) -> None:
        if len(self._wrong) > 10_000:  # bounded: a sweep of addresses forgets the oldest
            self._wrong.clear()
        self._wrong[peer] = n = self._wrong.get(peer, 0) + 1
        if n >= LOCKOUT_AFTER:
            self._wrong.pop(peer)
            self._locked[peer] = time.monotonic() + LOCKOUT_S
            log.warning("locked out %s for %.0f s after %d wrong access tokens", peer,
                        LOCKOUT_S, n)

    def _log(self, scope, reason: str) -> None:
        """The first refusal of a peer's window at once; the rest as one summary line, written
        when the window ends (at the peer's next refusal or by the loop's timer)."""
        peer, now = _peer(scope), time.monotonic()
        w = self._window.get(peer)
        if w is not None and now - w[0] < self.window_s:
            w[1] += 1
            return
        if w is not None and w[1]:
            self._summary(peer, w)
        if len(self._window) > 10_000:
            self._window.clear()
        self._window[peer] = w = [now, 0]
        log.warning("refused %s %s from %s: %s", scope["type"], scope.get("path", ""), peer,
                    reason)
        try:
            import asyncio

            asyncio.get_running_loop().call_later(self.window_s, self._flush, peer, w)
        except RuntimeError:  # no loop (a direct call): the next refusal writes the summary
            pass

    def _flush(self, peer: str, w: list) -> None:
        if self._window.get(peer) is w and w[1]:
            self._summary(peer, w)
            w[1] = 0

    def _summary(self, peer: str, w: list) -> None:
        log.warning("refused %d more request(s) from %s in the last %.0f s", w[1], peer,
                    self.window_s)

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
                        "headers": with_security_headers(
                            [(b"content-type", b"text/plain; charset=utf-8"),
                             (b"content-length", str(len(body)).encode())])})
            await send({"type": "http.response.body", "body": body})
            return
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra = []
        if set_cookie:
            extra.append((b"set-cookie", (f"{cookie_name(self.port)}={self.token}; Path=/; "
                                          "HttpOnly; SameSite=Strict").encode()))
        path = scope.get("path", "")

        async def send_with_headers(msg) -> None:
            if msg["type"] == "http.response.start":
                msg = {**msg, "headers": with_security_headers(
                    [*msg.get("headers", []), *extra], path)}
            await send(msg)

        await self.app(scope, receive, send_with_headers)


def _peer(scope) -> str:
    return str((scope.get("client") or ("?", 0))[0])


__all__ = ["COOKIE", "CSP", "DEFAULT_HOST", "Guard", "LOCKOUT_AFTER", "LOCKOUT_S", "REPORT_CSP",
           "SECURITY_HEADERS", "TOKEN_PARAM", "cookie_name", "is_default_host", "is_loopback",
           "new_token", "with_security_headers"]
