"""harness/locks.py: one writer per output directory; nested holds in one thread."""

from __future__ import annotations

import asyncio
import threading

import pytest

from harness.locks import DirectoryLocked, DirLock, holds_lock, locked_dir


def test_nested_holds_in_one_thread_release_with_the_outermost(tmp_path):
    outer = DirLock(tmp_path / "d", "tournament directory")
    with locked_dir(tmp_path / "d", "tournament directory"):  # the library entry, nested
        pass
    refused: list[BaseException] = []

    def other():
        try:
            DirLock(tmp_path / "d", "tournament directory")
        except DirectoryLocked as exc:
            refused.append(exc)

    t = threading.Thread(target=other)
    t.start()
    t.join(timeout=30)
    assert len(refused) == 1  # still held: the nested release did not free it
    msg = str(refused[0])
    assert "another harness process is writing this tournament directory" in msg
    assert str(tmp_path / "d") in msg and "(held by pid " in msg
    outer.release()
    outer.release()  # idempotent
    with DirLock(tmp_path / "d"):  # free now
        pass


def test_a_blocking_lock_waits_for_the_holder(tmp_path):
    held = DirLock(tmp_path, "reference cache")
    order: list[str] = []

    def waiter():
        with locked_dir(tmp_path, "reference cache", blocking=True):
            order.append("waiter")

    t = threading.Thread(target=waiter)
    t.start()
    t.join(timeout=0.3)  # it cannot get in while the lock is held
    order.append("holder")
    held.release()
    t.join(timeout=30)
    assert not t.is_alive() and order == ["holder", "waiter"]


def test_holds_lock_covers_the_call_sync_async_and_none(tmp_path):
    seen: list[bool] = []

    def held_elsewhere(path) -> bool:
        out: list[bool] = []
        t = threading.Thread(target=lambda: out.append(_refused(path)))
        t.start()
        t.join(timeout=30)
        return out[0]

    @holds_lock("out", "test directory")
    def write(x, out=None):
        seen.append(out is not None and held_elsewhere(out))
        return x

    @holds_lock("out", "test directory")
    async def awrite(out):
        seen.append(held_elsewhere(out))
        return "done"

    assert write(1, out=tmp_path / "a") == 1
    assert asyncio.run(awrite(tmp_path / "b")) == "done"
    assert write(2) == 2  # no directory: no lock
    assert seen == [True, True, False]
    assert not _refused(tmp_path / "a") and not _refused(tmp_path / "b")  # released


def _refused(path) -> bool:
    try:
        DirLock(path).release()
    except DirectoryLocked:
        return True
    return False


def test_directory_locked_names_what_and_who():
    from pathlib import Path

    e = DirectoryLocked(Path("/x/t"), "pid 7 on host", "RL training directory")
    assert str(e) == ("/x/t: another harness process is writing this RL training directory "
                      "(held by pid 7 on host); wait for it to finish, or choose another "
                      "directory")
    with pytest.raises(DirectoryLocked):
        raise e
