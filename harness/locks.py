"""One writer per output directory: the lock every command that writes a directory takes.

An exclusive, non-blocking ``flock`` on ``DIR/.lock``. The operating system releases it when
the process ends, however it ends (kill -9 included), so a stale lock never blocks a rerun;
a second process that finds it held is refused at once with :class:`DirectoryLocked`, before
it writes anything. Locks are advisory and per machine: directories on a network file system
shared by several machines rely on the file system's ``flock`` semantics (NFSv4 honours them).

Imports no stage of the package: run directories, tournaments, matches, RL and distillation
outputs, the web server's data directory and the reference cache all use this one module.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path
from typing import IO

LOCK_NAME = ".lock"


class DirectoryLocked(RuntimeError):
    """Another process holds the directory's lock (the message names the directory, what
    holds it when known, and what to do)."""

    def __init__(self, path: Path, holder: str = "", what: str = "directory") -> None:
        self.path = path
        self.holder = holder
        held = f" (held by {holder})" if holder else ""
        super().__init__(f"{path}: another harness process is writing this {what}{held}; "
                         f"wait for it to finish, or choose another directory")


class DirLock:
    """An exclusive lock on a directory, held until :meth:`release` (or process exit).

    Args:
        path: the directory (created if missing).
        what: what the directory is, for the refusal's message ("run directory", "tournament
            directory", "data directory").
        blocking: wait for the lock instead of refusing (short critical sections shared by
            cooperating processes, such as the reference cache).

    Raises:
        DirectoryLocked: non-blocking and another process holds it.
    """

    def __init__(self, path: str | os.PathLike[str], what: str = "directory", *,
                 blocking: bool = False) -> None:
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self._fh: IO[str] | None = open(self.path / LOCK_NAME, "a+")  # noqa: SIM115
        flags = fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB)
        try:
            fcntl.flock(self._fh.fileno(), flags)
        except OSError:
            self._fh.seek(0)
            holder = self._fh.read(200).strip()
            self._fh.close()
            self._fh = None
            raise DirectoryLocked(self.path, holder, what) from None
        # Who holds it, for the next process's message (informational: the flock decides).
        self._fh.seek(0)
        self._fh.truncate()
        self._fh.write(f"pid {os.getpid()} on {os.uname().nodename}")
        self._fh.flush()

    @property
    def held(self) -> bool:
        return self._fh is not None

    def release(self) -> None:
        """Release the lock (idempotent)."""
        if self._fh is not None:
            with contextlib.suppress(OSError):
                self._fh.seek(0)
                self._fh.truncate()
                fcntl.flock(self._fh.fileno(), fcntl.LOCK_UN)
            self._fh.close()
            self._fh = None

    def __enter__(self) -> DirLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def __del__(self) -> None:  # a lock dropped without release() is released by the OS too
        with contextlib.suppress(Exception):  # at interpreter shutdown
            self.release()


@contextlib.contextmanager
def locked_dir(path: str | os.PathLike[str], what: str = "directory", *,
               blocking: bool = False) -> Iterator[Path]:
    """``with locked_dir(out, "tournament directory"):`` — :class:`DirLock` as a context."""
    lock = DirLock(path, what, blocking=blocking)
    try:
        yield lock.path
    finally:
        lock.release()
