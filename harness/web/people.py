"""People connected to the play server: one :class:`Person` per browser tab, kept across reloads.

A page keeps its token in ``sessionStorage`` and sends it when it (re)connects; the server
then re-attaches the same :class:`Person`, re-sends the screen it was on (and the last frame
of a game in progress), and the session goes on. While a person is disconnected their keys
count as released (hold), and messages to them are dropped, not queued.
"""

from __future__ import annotations

import asyncio
import json
import secrets
from typing import Any

from harness.web.live import key_action

#: Frames queued to a slow page before older ones are dropped.
QUEUE_LIMIT = 64
#: Seconds a disconnected person the mode does not hold is kept for a reload.
GRACE_S = 60.0


class Person:
    """A participant or player at one page.

    Attributes:
        token: secret id of the page's session (``sessionStorage``).
        pid: participant id (``H01-2``), or a label in free play.
        info: registration (gender, age group, ...), protocol modes only.
        acc, dec: key state; seq: id of the last key event the page sent.
        screen: the last screen message (re-sent after a reload).
    """

    def __init__(self, token: str, pid: str = "") -> None:
        self.token, self.pid = token, pid
        self.info: dict[str, Any] = {}
        self.acc = self.dec = False
        self.seq = 0
        self.screen: dict[str, Any] = {"t": "screen", "screen": "connecting"}
        self.last_frame: dict[str, Any] | None = None
        self._queue: asyncio.Queue[str] | None = None
        self.connected = asyncio.Event()

    # -- input ------------------------------------------------------------------------------

    def action(self) -> int:
        """ACC / DEC / HOLD of the current key state."""
        return key_action(self.acc, self.dec)

    def keys(self, acc: bool, dec: bool, seq: int) -> None:
        """A key state from the page."""
        self.acc, self.dec, self.seq = bool(acc), bool(dec), int(seq)

    # -- output -----------------------------------------------------------------------------

    def send(self, msg: dict[str, Any]) -> None:
        """Queue a message (dropped while disconnected; old frames dropped when the page is
        slow)."""
        if msg.get("t") == "frame":
            self.last_frame = msg
        q = self._queue
        if q is None:
            return
        if q.qsize() >= QUEUE_LIMIT:
            try:
                q.get_nowait()
            except asyncio.QueueEmpty:
                pass
        q.put_nowait(json.dumps(msg, separators=(",", ":")))

    def show(self, screen: dict[str, Any]) -> None:
        """Set the screen (kept for reloads) and send it."""
        msg = dict(screen)
        msg.setdefault("t", "screen")
        self.screen = msg
        if msg.get("t") == "game" and msg.get("phase") == "countdown":
            self.last_frame = None
        self.send(msg)

    # -- connection -------------------------------------------------------------------------

    def attach(self) -> asyncio.Queue[str]:
        """A new page connection: a fresh outgoing queue holding the current screen."""
        self._queue = asyncio.Queue()
        self.acc = self.dec = False
        self.connected.set()
        self._queue.put_nowait(json.dumps(self.screen, separators=(",", ":")))
        if self.screen.get("t") == "game" and self.last_frame is not None:
            self._queue.put_nowait(json.dumps(self.last_frame, separators=(",", ":")))
        return self._queue

    def detach(self, queue: asyncio.Queue[str]) -> None:
        """The connection that owned ``queue`` closed (a newer one may have replaced it)."""
        if self._queue is queue:
            self._queue = None
            self.acc = self.dec = False
            self.connected.clear()

    @property
    def is_connected(self) -> bool:
        """Whether a page is attached."""
        return self._queue is not None

    @property
    def label(self) -> str:
        """How the console names this person: the participant id or name, else a new page."""
        return self.pid or f"new page {self.token[:4]}"


class Hub:
    """Every person the server knows, by token.

    A person who leaves is forgotten ``grace_s`` after the page closed unless their page came
    back or the mode still holds them (a registered participant, a game in progress), so
    thousands of short connections leave nothing behind.
    """

    def __init__(self, grace_s: float = GRACE_S) -> None:
        self.people: dict[str, Person] = {}
        self.grace_s = float(grace_s)

    @property
    def n_connected(self) -> int:
        """Pages attached now."""
        return sum(p.is_connected for p in self.people.values())

    def release(self, person: Person, holds) -> None:
        """A page closed: forget its person after the grace period unless ``holds(person)``
        (re-checked then) or the page came back."""
        def drop() -> None:
            if person.is_connected or self.people.get(person.token) is not person:
                return
            if holds(person):
                loop.call_later(self.grace_s, drop)
                return
            del self.people[person.token]

        loop = asyncio.get_running_loop()
        if self.grace_s <= 0:
            drop()
        else:
            loop.call_later(self.grace_s, drop)

    def get_or_create(self, token: str | None) -> tuple[Person, bool]:
        """The person of ``token`` (``created`` False), or a new one with a new token."""
        if token and token in self.people:
            return self.people[token], False
        tok = secrets.token_urlsafe(16)
        p = Person(tok)
        self.people[tok] = p
        return p, True


__all__ = ["GRACE_S", "Hub", "Person", "QUEUE_LIMIT"]
