"""A local OpenAI-compatible fake LLM server for tests, benchmarks and cassette recording.

Serves ``POST /v1/chat/completions`` and ``GET /v1/models`` on 127.0.0.1 with a small raw
asyncio HTTP/1.1 implementation (keep-alive), so that faults can be injected at every level:
429 with Retry-After, 5xx, timeouts, dropped connections, malformed or unusual bodies (empty
``choices``, list content, tool calls, cut-off and reasoning-only answers), a reply trickled one
byte at a time, a 400 "context length exceeded" and a 401 that echoes part of the key.

Answers come from a FIFO script of :class:`Reply` / :class:`Fault` items when one is queued,
else from a policy picked by the model name (:mod:`harness.testing.fake_policies`).

Usage from sync code::

    with FakeServer(latency_s=0.0) as srv:
        srv.base_url            # "http://127.0.0.1:<port>/v1"
        srv.enqueue(Fault("rate_limit", retry_after=0.1), Reply("1.5"))

Command line: ``python -m harness.testing.fake_server --port 18765``.
"""

from __future__ import annotations

import asyncio
import collections
import json
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from harness.testing.fake_policies import (
    POLICIES,
    V_MAX,
    VIOLATIONS,
    GameView,
    Reply,
    assertive_policy,
    cautious_policy,
    constant_policy,
    estimate_tokens,
    parse_game,
    policy_for_model,
)

__all__ = [
    "DEFAULT_PORT", "POLICIES", "V_MAX", "VIOLATIONS", "Fault", "FakeServer", "GameView", "Reply",
    "ServerStats", "assertive_policy", "cautious_policy", "constant_policy", "parse_game",
    "policy_for_model",
]

#: Fixed port of the registry's mock models.
DEFAULT_PORT = 18765

FaultKind = Literal["rate_limit", "server_error", "status", "timeout", "drop", "malformed",
                    "empty_choices", "trickle", "context_length", "echo_key", "body"]

#: OpenAI's wording of a context-length rejection (HTTP 400, code context_length_exceeded).
CONTEXT_LENGTH_MESSAGE = ("This model's maximum context length is 8192 tokens. However, your "
                          "messages resulted in 9001 tokens. Please reduce the length of the messages.")


@dataclass(frozen=True)
class Fault:
    """A scripted failure or unusual answer.

    kinds: ``rate_limit`` (429 + Retry-After: ``retry_after`` s), ``server_error`` (``status``,
    default 500), ``status`` (any status with an OpenAI-style error body, e.g. 401, 400),
    ``timeout`` (sleep ``delay_s`` then close), ``drop`` (close without answering),
    ``malformed`` (200 with a body that is not JSON), ``empty_choices`` (200 with
    ``"choices": []``), ``trickle`` (a valid 200 answer sent one byte every ``delay_s``),
    ``context_length`` (400 ``context_length_exceeded``), ``echo_key`` (401 whose message
    quotes the first ``echo_chars`` and the last 4 characters of the bearer key, as OpenAI
    does), ``body`` (200 with the JSON document ``body``).
    """

    kind: FaultKind
    status: int | None = None
    retry_after: float | None = None
    delay_s: float = 5.0
    message: str = "injected fault"
    body: Any = None
    echo_chars: int = 10


@dataclass
class ServerStats:
    """Counters of the fake server (chat completions only, unless noted)."""

    requests: int = 0
    in_flight: int = 0
    max_in_flight: int = 0
    models_requests: int = 0
    by_model: collections.Counter = field(default_factory=collections.Counter)
    arrivals: list[float] = field(default_factory=list)  # time.monotonic() of each request
    answered: list[float] = field(default_factory=list)  # time.monotonic() of each 200 answer sent
    waits: list[float] = field(default_factory=list)  # the latency sleep chosen for each answer
    trickles_cut: int = 0  # trickled answers the client hung up on before their last byte
    bodies: list[dict[str, Any]] = field(default_factory=list)
    auth_headers: list[str | None] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# Server

_REASONS = {200: "OK", 400: "Bad Request", 401: "Unauthorized", 403: "Forbidden", 404: "Not Found",
            408: "Request Timeout", 429: "Too Many Requests", 500: "Internal Server Error",
            502: "Bad Gateway", 503: "Service Unavailable"}


class FakeServer:
    """OpenAI-compatible fake server on 127.0.0.1, run in a background thread.

    Args:
        port: TCP port; 0 picks a free one.
        latency_s: seconds from a chat completion request's arrival to its answer (a fault:
            the delay before it).
        policy: overrides the per-model policy for every request.
        require_key: if set, requests without ``Authorization: Bearer <require_key>`` get 401
            (chat completions and ``GET /models``).
        serve_models: answer ``GET /v1/models`` (``False``: 404, as a gateway without it).
        token_counter: ``(model, messages) -> prompt tokens`` reported in ``usage`` (e.g. the
            model's tokenizer through ``litellm.token_counter``); default about four
            characters a token. A scripted reply's own ``prompt_tokens`` wins.
        hang_chat: never answer a chat completion (the connection is held open until the
            client gives up or the server stops) while ``GET /models`` answers: a stalled
            endpoint.
        keep_requests: keep every request's body, arrival time and auth header in
            :attr:`stats` (tests read them); a long-running server (a benchmark's, thousands
            of 6 KB prompts) keeps counts only, so that its heap, and with it its garbage
            collector's pauses, does not grow with every request.
    """

    def __init__(self, port: int = 0, *, latency_s: float = 0.0,
                 policy: Callable[[list[dict[str, Any]]], Reply] | None = None,
                 require_key: str | None = None, host: str = "127.0.0.1",
                 keep_requests: bool = True, serve_models: bool = True,
                 token_counter: Callable[[str, list[dict[str, Any]]], int] | None = None,
                 hang_chat: bool = False) -> None:
        self.serve_models = serve_models
        self.hang_chat = hang_chat
        self.host = host
        self.token_counter = token_counter
        self.keep_requests = keep_requests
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
        if writer.is_closing():  # the client hung up (a Ctrl-C'd run): nothing to send to,
            return  # and no "socket.send() raised exception." per write
        writer.write(("\r\n".join(hdr) + "\r\n\r\n").encode() + body)
        await writer.drain()

    @staticmethod
    def _err(status: int, message: str, etype: str) -> bytes:
        return json.dumps({"error": {"message": message, "type": etype, "code": status}}).encode()

    async def _dispatch(self, method: str, path: str, headers: dict[str, str], body: bytes,
                        writer: asyncio.StreamWriter) -> bool:
        path = path.split("?", 1)[0].rstrip("/")
        if method == "GET" and path.endswith("/models") and self.serve_models:
            self.stats.models_requests += 1
            if self.require_key is not None and \
                    headers.get("authorization") != f"Bearer {self.require_key}":
                await self._send(writer, 401, self._err(401, "Invalid API key provided.",
                                                        "invalid_api_key"))
                return True
            data = {"object": "list", "data": [
                {"id": n, "object": "model", "owned_by": "harness-fake"}
                for n in ("mock-assertive", "mock-cautious", "mock-constant")]}
            await self._send(writer, 200, json.dumps(data).encode())
            return True
        if method != "POST" or not path.endswith("/chat/completions"):
            await self._send(writer, 404, self._err(404, f"no route {method} {path}", "not_found"))
            return True
        arrived = time.monotonic()
        st = self.stats
        st.requests += 1
        st.in_flight += 1
        st.max_in_flight = max(st.max_in_flight, st.in_flight)
        if self.keep_requests:
            st.arrivals.append(time.monotonic())
            st.auth_headers.append(headers.get("authorization"))
        try:
            try:
                req = json.loads(body or b"{}")
            except json.JSONDecodeError:
                await self._send(writer, 400, self._err(400, "invalid JSON body", "invalid_request_error"))
                return True
            if self.keep_requests:
                st.bodies.append(req)
            model = str(req.get("model", ""))
            st.by_model[model] += 1
            with self._lock:
                item = self._script.popleft() if self._script else None
            if self.require_key is not None and headers.get("authorization") != f"Bearer {self.require_key}":
                await self._send(writer, 401, self._err(401, "Invalid API key provided.", "invalid_api_key"))
                return True
            if self.hang_chat:  # a stalled endpoint: hold the connection, never answer
                await asyncio.Event().wait()
            if isinstance(item, Fault):
                if self.latency_s:
                    await asyncio.sleep(self.latency_s)
                return await self._fault(item, req, headers, writer)
            if item is None:
                policy = self.policy or policy_for_model(model)
                item = policy(list(req.get("messages") or []))
            body_out = json.dumps(self._answer(item, req)).encode()
            if self.latency_s:  # the answer latency_s after the request came in, however long
                # the server itself took to make it (its CPU is not the provider's latency)
                wait = max(0.0, self.latency_s - (time.monotonic() - arrived))
                if self.keep_requests:
                    st.waits.append(wait)
                await asyncio.sleep(wait)
            await self._send(writer, 200, body_out)
            if self.keep_requests:
                st.answered.append(time.monotonic())
            return True
        finally:
            st.in_flight -= 1

    async def _fault(self, f: Fault, req: dict[str, Any], headers: dict[str, str],
                     writer: asyncio.StreamWriter) -> bool:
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
        if f.kind == "empty_choices":
            data = self._answer(Reply("1.0"), req)
            data["choices"] = []
            await self._send(writer, 200, json.dumps(data).encode())
            return True
        if f.kind == "body":
            await self._send(writer, 200, json.dumps(f.body).encode())
            return True
        if f.kind == "context_length":
            body = {"error": {"message": CONTEXT_LENGTH_MESSAGE, "type": "invalid_request_error",
                              "param": "messages", "code": "context_length_exceeded"}}
            await self._send(writer, 400, json.dumps(body).encode())
            return True
        if f.kind == "echo_key":
            key = headers.get("authorization", "").removeprefix("Bearer ")
            shown = f"{key[:f.echo_chars]}{'*' * 8}{key[-4:]}"
            body = {"error": {"message": f"Incorrect API key provided: {shown}. You can find your "
                              "API key at https://platform.example/account/api-keys.",
                              "type": "invalid_request_error", "param": None,
                              "code": "invalid_api_key"}}
            await self._send(writer, 401, json.dumps(body).encode())
            return True
        if f.kind == "trickle":
            payload = json.dumps(self._answer(Reply("1.0"), req)).encode()
            writer.write((f"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\n"
                          f"Content-Length: {len(payload)}\r\nConnection: close\r\n\r\n").encode())
            await writer.drain()
            try:
                for i in range(len(payload)):
                    await asyncio.sleep(f.delay_s)
                    writer.write(payload[i:i + 1])
                    await writer.drain()
            except ConnectionError:
                self.stats.trickles_cut += 1
                raise
            return False
        raise ValueError(f"unknown fault kind {f.kind!r}")

    def _answer(self, r: Reply, req: dict[str, Any]) -> dict[str, Any]:
        """The chat.completion JSON document of a scripted or policy answer."""
        self._ids += 1
        prompt_text = "".join(str(m.get("content") or "") for m in req.get("messages") or [])
        if r.prompt_tokens is not None:
            pt = r.prompt_tokens
        elif self.token_counter is not None:
            pt = int(self.token_counter(str(req.get("model", "")), req.get("messages") or []))
        else:
            pt = estimate_tokens(prompt_text)
        ct = r.completion_tokens if r.completion_tokens is not None else (
            estimate_tokens(r.text or "") + (estimate_tokens(r.reasoning) if r.reasoning else 0))
        content: Any = r.text
        if r.parts is not None:
            content = [{"type": "text", "text": p} for p in r.parts]
        msg: dict[str, Any] = {"role": "assistant", "content": content}
        if r.reasoning is not None:
            msg["reasoning_content"] = r.reasoning
        if r.tool_calls:
            msg["tool_calls"] = [
                {"id": f"call_{self._ids}_{i}", "type": "function",
                 "function": {"name": name, "arguments": args}}
                for i, (name, args) in enumerate(r.tool_calls)]
        return {
            "id": f"chatcmpl-fake-{self._ids}",
            "object": "chat.completion",
            "created": int(time.time()),
            "model": req.get("model", "mock"),
            "choices": [{"index": 0, "message": msg, "finish_reason": r.finish_reason}],
            "usage": {"prompt_tokens": pt, "completion_tokens": ct, "total_tokens": pt + ct},
        }


class ServerProcess:
    """``python -m harness.testing.fake_server`` in a process of its own (benchmarks: the
    server must not share the measured client's GIL), ready once constructed; a context
    manager that stops it.

    Args:
        port: the port (0: a free one; :attr:`url` names it).
        latency_s: seconds per answer.
        env, cwd: of the process (default: this process's).
    """

    def __init__(self, port: int = 0, latency_s: float = 0.0, *,
                 env: dict[str, str] | None = None, cwd: str | None = None) -> None:
        import subprocess
        import sys

        self.proc = subprocess.Popen(
            [sys.executable, "-m", "harness.testing.fake_server", "--port", str(port),
             "--latency", str(latency_s)], env=env, cwd=cwd, stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()  # "fake LLM server on <url> (Ctrl-C to stop)"
        if not line.startswith("fake LLM server on "):
            self.stop()
            raise RuntimeError(f"fake server did not start (port {port}): {line.strip()!r}")
        self.url = line.split()[4]

    def stop(self) -> None:
        """Terminate the server and wait for it."""
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except Exception:  # noqa: BLE001 - a server that ignores SIGTERM
            self.proc.kill()
            self.proc.wait(10)
        if self.proc.stdout is not None:
            self.proc.stdout.close()

    def __enter__(self) -> ServerProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def main() -> None:  # pragma: no cover - manual use
    import argparse

    ap = argparse.ArgumentParser(description="OpenAI-compatible fake LLM server (harness)")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT)
    ap.add_argument("--latency", type=float, default=0.0, help="seconds per answer")
    a = ap.parse_args()
    srv = FakeServer(a.port, latency_s=a.latency, keep_requests=False).start()
    print(f"fake LLM server on {srv.base_url} (Ctrl-C to stop)", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        srv.stop()


if __name__ == "__main__":  # pragma: no cover
    main()
