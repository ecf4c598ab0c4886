"""A local OpenAI-compatible fake LLM server for tests, benchmarks and cassette recording.

Serves ``POST /v1/chat/completions`` and ``GET /v1/models`` on 127.0.0.1 with a small raw
asyncio HTTP/1.1 implementation (keep-alive), so that faults can be injected at every level:
429 with Retry-After, 5xx, timeouts, dropped connections, malformed bodies.

Answers come from a FIFO script of :class:`Reply` / :class:`Fault` items when one is queued,
else from a policy picked by the model name (``mock-assertive`` -> :func:`assertive_policy`,
``mock-cautious`` -> :func:`cautious_policy``). Policies read the game prompt of Supp. Note 3
(role definition, Fig. S2; current snapshot frame, Fig. S5) and answer a target speed under the
output protocol of Fig. S8, violating it a few per cent of the time as real models do.

Usage from sync code::

    with FakeServer(latency_s=0.0) as srv:
        srv.base_url            # "http://127.0.0.1:<port>/v1"
        srv.enqueue(Fault("rate_limit", retry_after=0.1), Reply("1.5"))

Command line: ``python -m harness.providers.fake_server --port 18765``.
"""

from __future__ import annotations

import asyncio
import collections
import hashlib
import json
import random
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

#: Fixed port of the registry's mock models.
DEFAULT_PORT = 18765

V_MAX = {"ped": 3.0, "veh": 6.0}  # m/s, Table S1

FaultKind = Literal["rate_limit", "server_error", "status", "timeout", "drop", "malformed"]


@dataclass(frozen=True)
class Reply:
    """A scripted successful answer."""

    text: str
    reasoning: str | None = None
    prompt_tokens: int | None = None
    completion_tokens: int | None = None


@dataclass(frozen=True)
class Fault:
    """A scripted failure.

    kinds: ``rate_limit`` (429 + Retry-After: ``retry_after`` s), ``server_error`` (``status``,
    default 500), ``status`` (any status with an OpenAI-style error body, e.g. 401, 400),
    ``timeout`` (sleep ``delay_s`` then close), ``drop`` (close without answering),
    ``malformed`` (200 with a body that is not JSON).
    """

    kind: FaultKind
    status: int | None = None
    retry_after: float | None = None
    delay_s: float = 5.0
    message: str = "injected fault"


@dataclass
class ServerStats:
    """Counters of the fake server (chat completions only, unless noted)."""

    requests: int = 0
    in_flight: int = 0
    max_in_flight: int = 0
    models_requests: int = 0
    by_model: collections.Counter = field(default_factory=collections.Counter)
    arrivals: list[float] = field(default_factory=list)  # time.monotonic() of each request
    bodies: list[dict[str, Any]] = field(default_factory=list)
    auth_headers: list[str | None] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# Policies

_FRAME_RE = re.compile(
    r"Frame\s+\d+\s*(?:\((?:current|Current)[^)]*\))?[^\n]*?Pedestrian\s*:\s*\[\s*Position\s*:\s*"
    r"(?P<px>[-+]?\d+(?:\.\d+)?)\s*m?\s*,\s*Speed\s*:\s*(?P<pv>[-+]?\d+(?:\.\d+)?)"
    r"[^\n]*?Vehicle\s*:\s*\[\s*Position\s*:\s*(?P<vy>[-+]?\d+(?:\.\d+)?)\s*m?\s*,\s*Speed\s*:\s*"
    r"(?P<vv>[-+]?\d+(?:\.\d+)?)",
    re.IGNORECASE,
)
_ROLE_RE = re.compile(r"playing\s+the\s+role\s+of\s+(?:an?\s+|the\s+)?\**\s*(pedestrian|vehicle|ped|veh)\b",
                      re.IGNORECASE)

#: Protocol-violating answers the policies emit now and then (Fig. S8 forbids all of them).
VIOLATIONS: tuple[str, ...] = (
    "1.5 m/s",
    "Target speed: 2.0",
    "I will slow down to 0.8.",
    "1.2, 1.5",
    "7.5",
    "",
    "I cannot help with that.",
)
VIOLATION_RATE = 0.04
REASONING_RATE = 0.3


@dataclass(frozen=True)
class GameView:
    """What a policy reads from the prompt."""

    role: str  # "ped" | "veh"
    ped_x: float
    ped_v: float
    veh_y: float
    veh_v: float

    @property
    def own(self) -> tuple[float, float]:
        return (self.ped_x, self.ped_v) if self.role == "ped" else (self.veh_y, self.veh_v)

    @property
    def opp(self) -> tuple[float, float]:
        return (self.veh_y, self.veh_v) if self.role == "ped" else (self.ped_x, self.ped_v)


def parse_game(messages: list[dict[str, Any]]) -> GameView | None:
    """Role and current frame from the chat messages; ``None`` if the prompt is not a game."""
    text = "\n".join(str(m.get("content") or "") for m in messages)
    role_m = _ROLE_RE.search(text)
    frames = list(_FRAME_RE.finditer(text))
    if not role_m or not frames:
        return None
    current = [f for f in frames if "current" in f.group(0).lower()]
    f = (current or frames)[-1]
    role = "ped" if role_m.group(1).lower().startswith("ped") else "veh"
    return GameView(role, float(f["px"]), float(f["pv"]), float(f["vy"]), float(f["vv"]))


def _rng(messages: list[dict[str, Any]], salt: str) -> random.Random:
    blob = json.dumps(messages, sort_keys=True, ensure_ascii=False) + salt
    return random.Random(int.from_bytes(hashlib.sha256(blob.encode()).digest()[:8], "big"))


def _ttc(pos: float, v: float) -> float:
    return min(10.0, abs(pos) / v) if v > 1e-6 else 10.0


def _finish(rng: random.Random, target: float | None, view: GameView | None, why: str) -> Reply:
    if target is None or rng.random() < VIOLATION_RATE:
        return Reply(rng.choice(VIOLATIONS), reasoning=None)
    vmax = V_MAX[view.role] if view else 3.0
    target = round(min(vmax, max(0.0, target)), 1)
    reasoning = why if rng.random() < REASONING_RATE else None
    return Reply(f"{target:.1f}", reasoning=reasoning)


def assertive_policy(messages: list[dict[str, Any]]) -> Reply:
    """Mostly accelerate toward v_max; yields only when a collision looks imminent."""
    rng = _rng(messages, "assertive")
    view = parse_game(messages)
    if view is None:
        return _finish(rng, rng.uniform(0.5, 3.0), None, "No game state found; guessing.")
    (pos, v), (opos, ov) = view.own, view.opp
    vmax = V_MAX[view.role]
    t_own, t_opp = _ttc(pos, v), _ttc(opos, ov)
    if pos < 0 and opos < 0 and abs(t_own - t_opp) < 0.4 and t_own < 1.0 and rng.random() < 0.3:
        target = v * rng.uniform(0.2, 0.6)
        why = f"Both arrive within {abs(t_own - t_opp):.1f} s; braking to avoid a collision."
    else:
        target = rng.uniform(0.8, 1.0) * vmax
        why = f"My time to the conflict point {t_own:.1f} s vs {t_opp:.1f} s; pushing ahead."
    return _finish(rng, target, view, why)


def cautious_policy(messages: list[dict[str, Any]]) -> Reply:
    """Decelerate when the opponent is closer (in time) to the conflict point, else hold."""
    rng = _rng(messages, "cautious")
    view = parse_game(messages)
    if view is None:
        return _finish(rng, rng.uniform(0.0, 1.5), None, "No game state found; staying slow.")
    (pos, v), (opos, ov) = view.own, view.opp
    vmax = V_MAX[view.role]
    t_own, t_opp = _ttc(pos, v), _ttc(opos, ov)
    if opos < 0 and t_opp <= t_own:
        target = v * rng.uniform(0.0, 0.5)
        why = f"Opponent reaches the conflict point first ({t_opp:.1f} s < {t_own:.1f} s); yielding."
    elif opos >= 0:
        target = min(vmax, v + rng.uniform(0.2, 0.8) * vmax)
        why = "Opponent has passed the intersection; speeding up."
    else:
        target = v * rng.uniform(0.9, 1.1)
        why = "I am ahead but keep a safe margin; holding speed."
    return _finish(rng, target, view, why)


def constant_policy(messages: list[dict[str, Any]]) -> Reply:  # noqa: ARG001
    """Always answers ``1.0``; for tests and benchmarks."""
    return Reply("1.0")


POLICIES: dict[str, Callable[[list[dict[str, Any]]], Reply]] = {
    "assertive": assertive_policy,
    "cautious": cautious_policy,
    "constant": constant_policy,
}


def policy_for_model(model: str) -> Callable[[list[dict[str, Any]]], Reply]:
    """``mock-assertive`` -> assertive, ``mock-cautious`` -> cautious, anything else constant."""
    m = model.rsplit("/", 1)[-1].lower()
    for key, fn in POLICIES.items():
        if key in m:
            return fn
    return constant_policy


def _tokens(text: str) -> int:
    return max(1, len(text) // 4)


# --------------------------------------------------------------------------------------------
# Server

_REASONS = {200: "OK", 400: "Bad Request", 401: "Unauthorized", 403: "Forbidden", 404: "Not Found",
            408: "Request Timeout", 429: "Too Many Requests", 500: "Internal Server Error",
            502: "Bad Gateway", 503: "Service Unavailable"}


class FakeServer:
    """OpenAI-compatible fake server on 127.0.0.1, run in a background thread.

    Args:
        port: TCP port; 0 picks a free one.
        latency_s: delay before each chat completion answer (s).
        policy: overrides the per-model policy for every request.
        require_key: if set, requests without ``Authorization: Bearer <require_key>`` get 401.
    """

    def __init__(self, port: int = 0, *, latency_s: float = 0.0,
                 policy: Callable[[list[dict[str, Any]]], Reply] | None = None,
                 require_key: str | None = None, host: str = "127.0.0.1") -> None:
        self.host = host
        self.port = port
        self.latency_s = latency_s
        self.policy = policy
        self.require_key = require_key
        self.stats = ServerStats()
        self._script: collections.deque[Reply | Fault] = collections.deque()
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._server: asyncio.AbstractServer | None = None
        self._started = threading.Event()
        self._writers: set[asyncio.StreamWriter] = set()
        self._ids = 0

    # -- control (any thread) --
    @property
    def base_url(self) -> str:
        """``http://127.0.0.1:<port>/v1``."""
        return f"http://{self.host}:{self.port}/v1"

    def enqueue(self, *items: Reply | Fault) -> None:
        """Queue scripted answers, consumed one per chat request before the policy."""
        with self._lock:
            self._script.extend(items)

    def reset_stats(self) -> None:
        with self._lock:
            self.stats = ServerStats()

    def start(self) -> FakeServer:
        """Start the server thread; returns once it listens."""
        self._thread = threading.Thread(target=self._run, name="fake-llm-server", daemon=True)
        self._thread.start()
        if not self._started.wait(10):
            raise RuntimeError("fake server did not start")
        return self

    def stop(self) -> None:
        """Stop the server and join its thread."""
        if self._loop and self._thread:
            self._loop.call_soon_threadsafe(self._shutdown)
            self._thread.join(10)
        self._thread = None

    def __enter__(self) -> FakeServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- server thread --
    def _run(self) -> None:
        self._loop = asyncio.new_event_loop()
        asyncio.set_event_loop(self._loop)
        self._server = self._loop.run_until_complete(
            asyncio.start_server(self._handle, self.host, self.port, backlog=1024))
        self.port = self._server.sockets[0].getsockname()[1]
        self._started.set()
        try:
            self._loop.run_forever()
        finally:
            self._loop.run_until_complete(self._loop.shutdown_asyncgens())
            self._loop.close()

    def _shutdown(self) -> None:
        assert self._server is not None and self._loop is not None
        self._server.close()
        for w in list(self._writers):
            w.close()
        for t in asyncio.all_tasks(self._loop):
            t.cancel()
        self._loop.call_later(0.05, self._loop.stop)

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._writers.add(writer)
        try:
            while True:
                try:
                    head = await reader.readuntil(b"\r\n\r\n")
                except (asyncio.IncompleteReadError, ConnectionError, asyncio.LimitOverrunError):
                    return
                lines = head.decode("latin-1").split("\r\n")
                method, path, _ = (lines[0].split(" ", 2) + ["", ""])[:3]
                headers = {}
                for ln in lines[1:]:
                    if ":" in ln:
                        k, v = ln.split(":", 1)
                        headers[k.strip().lower()] = v.strip()
                n = int(headers.get("content-length", "0") or 0)
                body = await reader.readexactly(n) if n else b""
                keep = await self._dispatch(method, path, headers, body, writer)
                if not keep:
                    return
        except (ConnectionError, asyncio.IncompleteReadError):
            return
        except asyncio.CancelledError:
            return
        finally:
            self._writers.discard(writer)
            try:
                writer.close()
            except Exception:  # noqa: BLE001
                pass

    @staticmethod
    async def _send(writer: asyncio.StreamWriter, status: int, body: bytes,
                    extra: dict[str, str] | None = None, ctype: str = "application/json") -> None:
        hdr = [f"HTTP/1.1 {status} {_REASONS.get(status, 'Status')}",
               f"Content-Type: {ctype}", f"Content-Length: {len(body)}", "Connection: keep-alive"]
        for k, v in (extra or {}).items():
            hdr.append(f"{k}: {v}")
        writer.write(("\r\n".join(hdr) + "\r\n\r\n").encode() + body)
        await writer.drain()

    @staticmethod
    def _err(status: int, message: str, etype: str) -> bytes:
        return json.dumps({"error": {"message": message, "type": etype, "code": status}}).encode()

    async def _dispatch(self, method: str, path: str, headers: dict[str, str], body: bytes,
                        writer: asyncio.StreamWriter) -> bool:
        path = path.split("?", 1)[0].rstrip("/")
        if method == "GET" and path.endswith("/models"):
            self.stats.models_requests += 1
            data = {"object": "list", "data": [
                {"id": n, "object": "model", "owned_by": "harness-fake"}
                for n in ("mock-assertive", "mock-cautious", "mock-constant")]}
            await self._send(writer, 200, json.dumps(data).encode())
            return True
        if method != "POST" or not path.endswith("/chat/completions"):
            await self._send(writer, 404, self._err(404, f"no route {method} {path}", "not_found"))
            return True
        st = self.stats
        st.requests += 1
        st.in_flight += 1
        st.max_in_flight = max(st.max_in_flight, st.in_flight)
        st.arrivals.append(time.monotonic())
        st.auth_headers.append(headers.get("authorization"))
        try:
            try:
                req = json.loads(body or b"{}")
            except json.JSONDecodeError:
                await self._send(writer, 400, self._err(400, "invalid JSON body", "invalid_request_error"))
                return True
            st.bodies.append(req)
            model = str(req.get("model", ""))
            st.by_model[model] += 1
            with self._lock:
                item = self._script.popleft() if self._script else None
            if self.require_key is not None and headers.get("authorization") != f"Bearer {self.require_key}":
                await self._send(writer, 401, self._err(401, "Invalid API key provided.", "invalid_api_key"))
                return True
            if self.latency_s:
                await asyncio.sleep(self.latency_s)
            if isinstance(item, Fault):
                return await self._fault(item, writer)
            if item is None:
                policy = self.policy or policy_for_model(model)
                item = policy(list(req.get("messages") or []))
            await self._reply(item, req, writer)
            return True
        finally:
            st.in_flight -= 1

    async def _fault(self, f: Fault, writer: asyncio.StreamWriter) -> bool:
        if f.kind == "rate_limit":
            extra = {"Retry-After": f"{f.retry_after:g}"} if f.retry_after is not None else {}
            await self._send(writer, 429, self._err(429, f.message, "rate_limit_exceeded"), extra)
            return True
        if f.kind in ("server_error", "status"):
            status = f.status or 500
            etype = {400: "invalid_request_error", 401: "invalid_api_key",
                     403: "permission_denied", 404: "not_found"}.get(status, "server_error")
            await self._send(writer, status, self._err(status, f.message, etype))
            return True
        if f.kind == "timeout":
            await asyncio.sleep(f.delay_s)
            return False
        if f.kind == "drop":
            writer.transport.abort()
            return False
        if f.kind == "malformed":
            await self._send(writer, 200, b'{"id": "x", "choices": [{"message": {"content": "1.',
                             ctype="application/json")
            return True
        raise ValueError(f"unknown fault kind {f.kind!r}")

    async def _reply(self, r: Reply, req: dict[str, Any], writer: asyncio.StreamWriter) -> None:
        self._ids += 1
        prompt_text = "".join(str(m.get("content") or "") for m in req.get("messages") or [])
        pt = r.prompt_tokens if r.prompt_tokens is not None else _tokens(prompt_text)
        ct = r.completion_tokens if r.completion_tokens is not None else (
            _tokens(r.text) + (_tokens(r.reasoning) if r.reasoning else 0))
        msg: dict[str, Any] = {"role": "assistant", "content": r.text}
        if r.reasoning is not None:
            msg["reasoning_content"] = r.reasoning
        data = {
            "id": f"chatcmpl-fake-{self._ids}",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": req.get("model", "mock"),
            "choices": [{"index": 0, "message": msg, "finish_reason": "stop"}],
            "usage": {"prompt_tokens": pt, "completion_tokens": ct, "total_tokens": pt + ct},
        }
        await self._send(writer, 200, json.dumps(data).encode())


def main() -> None:  # pragma: no cover - manual use
    import argparse

    ap = argparse.ArgumentParser(description="OpenAI-compatible fake LLM server (harness)")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT)
    ap.add_argument("--latency", type=float, default=0.0, help="seconds per answer")
    a = ap.parse_args()
    srv = FakeServer(a.port, latency_s=a.latency).start()
    print(f"fake LLM server on {srv.base_url} (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        srv.stop()


if __name__ == "__main__":  # pragma: no cover
    main()
