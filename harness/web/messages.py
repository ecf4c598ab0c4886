"""Validating what a play page sends (docs/web.md, "Messages").

Every message is one JSON object of at most :data:`MAX_MESSAGE` characters, a text frame, with
a known type ``t`` and fields of the right kinds. Anything else — a binary frame, an oversized
frame, JSON with ``Infinity`` / ``NaN``, integers beyond 2^53, deep nesting, an unknown type —
raises :class:`BadMessage`, whose text is the one-line reason the server logs before closing
the connection (code 1003 for a binary frame, 1009 oversized, 1008 otherwise).
"""

from __future__ import annotations

import json
import math
from typing import Any

#: Longest accepted message (characters); the longest real one (a registration) is ~200.
MAX_MESSAGE = 4096
#: Largest integer accepted anywhere (JavaScript's exact integers).
MAX_INT = 2**53
MAX_DEPTH = 4
#: Message types a page may send, and the fields each may carry (name -> accepted types).
SCHEMA: dict[str, dict[str, tuple[type, ...]]] = {
    "hello": {"token": (str, type(None))},
    "keys": {"acc": (bool,), "dec": (bool,), "seq": (int,)},
    "start": {"name": (str, type(None)), "consent": (bool,)},
    "register": {"member": (int, str), "gender": (str, type(None)),
                 "age_group": (str, type(None)), "age": (str, int, type(None)),
                 "consent": (bool,)},
    "ready": {},
    "ping": {"ts": (int, float, type(None))},
}
#: Close codes (RFC 6455 7.4.1).
CLOSE_POLICY, CLOSE_UNSUPPORTED, CLOSE_TOO_BIG = 1008, 1003, 1009


#: Messages a page may send per second on average, and at once (a token bucket per
#: connection): a page sends one message per key change (a fast player makes ~10 a second).
RATE_PER_S, BURST = 40.0, 80


class TokenBucket:
    """A token bucket: :meth:`take` is False once more than ``burst`` messages came faster
    than ``rate`` per second (the connection is then closed as a flood)."""

    def __init__(self, rate: float = RATE_PER_S, burst: int = BURST, clock=None) -> None:
        import time

        self.rate, self.burst = float(rate), float(burst)
        self.clock = clock or time.monotonic
        self.tokens, self.t = self.burst, self.clock()

    def take(self) -> bool:
        """One message: whether it is within the rate."""
        now = self.clock()
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


class BadMessage(ValueError):
    """A message the server does not accept; ``code`` is the WebSocket close code."""

    def __init__(self, reason: str, code: int = CLOSE_POLICY) -> None:
        super().__init__(reason)
        self.code = code


def _no_constant(name: str):
    raise BadMessage(f"JSON constant {name} is not allowed")


def _depth_ok(text: str) -> bool:
    """Nesting of brackets outside strings at most :data:`MAX_DEPTH` (checked before parsing,
    so deep nesting never reaches the recursive parser)."""
    depth = 0
    in_str = esc = False
    for ch in text:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            if depth > MAX_DEPTH:
                return False
        elif ch in "]}":
            depth -= 1
    return True


def _check_value(key: str, v: Any) -> None:
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) > MAX_INT:
        raise BadMessage(f"field {key!r}: integer out of range")
    if isinstance(v, float) and not math.isfinite(v):  # 1e999 parses to inf
        raise BadMessage(f"field {key!r}: not a finite number")


def parse_message(frame: dict[str, Any]) -> dict[str, Any]:
    """The validated message of one ASGI ``websocket.receive`` event.

    Raises:
        BadMessage: with the reason (and close code).
    """
    text = frame.get("text")
    if text is None:
        if frame.get("bytes") is not None:
            raise BadMessage("binary frame", CLOSE_UNSUPPORTED)
        raise BadMessage("empty frame")
    if len(text) > MAX_MESSAGE:
        raise BadMessage(f"message of {len(text)} characters (limit {MAX_MESSAGE})",
                         CLOSE_TOO_BIG)
    if not _depth_ok(text):
        raise BadMessage(f"JSON nested deeper than {MAX_DEPTH}")
    try:
        msg = json.loads(text, parse_constant=_no_constant)
    except BadMessage:
        raise
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, int digit limit
        raise BadMessage(f"not JSON ({str(exc).splitlines()[0][:80]})") from None
    if not isinstance(msg, dict):
        raise BadMessage(f"a JSON {type(msg).__name__}, not an object")
    kind = msg.get("t")
    if not isinstance(kind, str) or kind not in SCHEMA:
        raise BadMessage(f"unknown message type {str(kind)[:40]!r}")
    fields = SCHEMA[kind]
    for key, v in msg.items():
        if key == "t":
            continue
        if key not in fields:
            raise BadMessage(f"{kind}: unknown field {key[:40]!r}")
        if not isinstance(v, fields[key]) or (isinstance(v, bool) and bool not in fields[key]):
            raise BadMessage(f"{kind}: field {key!r} has the wrong type")
        _check_value(key, v)
    if kind == "keys" and not (0 <= msg.get("seq", 0) <= MAX_INT):
        raise BadMessage("keys: seq out of range")
    return msg


__all__ = ["BURST", "BadMessage", "MAX_MESSAGE", "RATE_PER_S", "SCHEMA", "TokenBucket",
           "parse_message"]
