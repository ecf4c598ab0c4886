"""Rate limiting of one model: requests and tokens per minute, and a shared cool-down.

A 429 with Retry-After tells the client that the *model* (the account), not only the one
request, is over its limit: :meth:`RateLimiter.cool_down` then holds every new attempt of the
model until the server's time has passed, so a burst of 429s does not turn into a burst of
retries.
"""

from __future__ import annotations

import asyncio
import collections
import time


class RateLimiter:
    """Sliding window over request starts (``rpm``) and answered tokens (``tpm``).

    Args:
        rpm: requests per ``window_s``; ``None`` for no limit.
        tpm: tokens per ``window_s``; ``None`` for no limit.
        window_s: window length (s).
    """

    def __init__(self, rpm: int | None, tpm: int | None, window_s: float = 60.0) -> None:
        self.rpm, self.tpm, self.window = rpm, tpm, window_s
        self.starts: collections.deque[float] = collections.deque()
        self.tokens: collections.deque[tuple[float, int]] = collections.deque()
        self.token_sum = 0
        self.resume_at = 0.0  # time.monotonic() before which no attempt starts

    def _trim(self, now: float) -> None:
        while self.starts and now - self.starts[0] >= self.window:
            self.starts.popleft()
        while self.tokens and now - self.tokens[0][0] >= self.window:
            self.token_sum -= self.tokens.popleft()[1]

    def wait_s(self, now: float) -> float:
        """Seconds until an attempt may start (0 if now)."""
        self._trim(now)
        waits = [self.resume_at - now]
        if self.rpm is not None and len(self.starts) >= self.rpm:
            waits.append(self.starts[0] + self.window - now)
        if self.tpm is not None and self.token_sum >= self.tpm and self.tokens:
            waits.append(self.tokens[0][0] + self.window - now)
        return max(0.0, max(waits))

    async def acquire(self) -> None:
        """Wait until an attempt may start, and count it."""
        if self.rpm is None and self.tpm is None and self.resume_at == 0.0:
            return
        while True:
            now = time.monotonic()
            w = self.wait_s(now)
            if w <= 0:
                if self.rpm is not None:
                    self.starts.append(now)
                return
            await asyncio.sleep(max(0.001, w))

    def add_tokens(self, n: int) -> None:
        """Count the tokens of an answer."""
        if self.tpm is not None and n > 0:
            self.tokens.append((time.monotonic(), n))
            self.token_sum += n

    def cool_down(self, seconds: float) -> None:
        """Hold new attempts for ``seconds`` from now (a 429's Retry-After)."""
        if seconds > 0:
            self.resume_at = max(self.resume_at, time.monotonic() + seconds)
