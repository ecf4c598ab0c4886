"""One writer per output directory: the lock every command that writes a directory takes.

An exclusive, non-blocking ``flock`` on ``DIR/.lock``. The operating system releases it when
the process ends, however it ends (kill -9 included), so a stale lock never blocks a rerun;
a second process that finds it held is refused at once with :class:`DirectoryLocked`, before
it writes anything. Locks are advisory and per machine: directories on a network file system
shared by several machines rely on the file system's ``flock`` semantics (NFSv4 honours them).

A thread that already holds a directory's lock may take it again (nested: a command holds
its output directory while the library entry it calls takes the same lock); the lock is
released when the outermost holder releases it. Another thread of the same process waits or
is refused like another process (each holder opens the lock file itself, and ``flock`` locks
belong to the open file).

Imports no stage of the package: run directories, tournaments, matches, RL and distillation
outputs, the web server's data directory and the reference cache all use this one module.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import inspect
import os
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

LOCK_NAME = ".lock"
F = TypeVar("F", bound=Callable[..., Any])
#: ``(lock file, thread) -> [open lock file, holders]``: the locks this process holds.
_HELD: dict[tuple[str, int], list[Any]] = {}
_HELD_GUARD = threading.Lock()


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
        self._key: tuple[str, int] | None = None
        key = (os.path.realpath(self.path / LOCK_NAME), threading.get_ident())
        with _HELD_GUARD:
            if key in _HELD:  # this thread holds it already: nested
                _HELD[key][1] += 1
                self._key = key
                return
        fh = open(self.path / LOCK_NAME, "a+")  # noqa: SIM115
        flags = fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB)
        try:
            fcntl.flock(fh.fileno(), flags)
        except OSError:
            fh.seek(0)
            holder = fh.read(200).strip()
            fh.close()
            raise DirectoryLocked(self.path, holder, what) from None
        # Who holds it, for the next process's message (informational: the flock decides).
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} on {os.uname().nodename}")
        fh.flush()
        with _HELD_GUARD:
            _HELD[key] = [fh, 1]
        self._key = key

    @property
    def held(self) -> bool:
        return self._key is not None

    def release(self) -> None:
        """Release the lock (idempotent; a nested holder only drops its share)."""
        key, self._key = getattr(self, "_key", None), None
        if key is None:
            return
        with _HELD_GUARD:
            entry = _HELD.get(key)
            if entry is None:
                return
            entry[1] -= 1
            if entry[1] > 0:
                return
            del _HELD[key]
        fh = entry[0]
        with contextlib.suppress(OSError):
            fh.seek(0)
            fh.truncate()
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
        fh.close()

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


def holds_lock(arg: str, what: str) -> Callable[[F], F]:
    """Decorate a library entry point so that it holds the lock of the directory passed as
    its argument ``arg`` for the whole call (a function or a coroutine function; no lock
    when that argument is ``None``)::

        @holds_lock("out", "tournament directory")
        async def run_tournament(config, policies, out, ...): ...

    Raises:
        DirectoryLocked: another process holds the directory (before the function runs).
    """

    def decorate(fn: F) -> F:
        sig = inspect.signature(fn)

        def target(args: tuple, kwargs: dict) -> Any:
            bound = sig.bind_partial(*args, **kwargs)
            return bound.arguments.get(arg, sig.parameters[arg].default)

        if inspect.iscoroutinefunction(fn):
            @functools.wraps(fn)
            async def run_async(*args: Any, **kwargs: Any) -> Any:
                path = target(args, kwargs)
                if path is None:
                    return await fn(*args, **kwargs)
                with locked_dir(path, what):
                    return await fn(*args, **kwargs)

            return run_async  # type: ignore[return-value]

        @functools.wraps(fn)
        def run(*args: Any, **kwargs: Any) -> Any:
            path = target(args, kwargs)
            if path is None:
                return fn(*args, **kwargs)
            with locked_dir(path, what):
                return fn(*args, **kwargs)

        return run  # type: ignore[return-value]

    return decorate
