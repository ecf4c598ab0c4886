"""The heap is exempt from the cyclic collector while a run plays, and given back after
(harness/openloop/execute.py: frozen_heap)."""

from __future__ import annotations

import gc

import pytest

from harness.openloop.runtime import frozen_heap


def test_frozen_while_playing_then_given_back():
    live = [[i] for i in range(1000)]  # objects built before play
    assert gc.get_freeze_count() == 0
    with frozen_heap():
        assert gc.get_freeze_count() >= len(live)
    assert gc.get_freeze_count() == 0  # a process running many runs gets its memory back


def test_given_back_after_an_error():
    with pytest.raises(RuntimeError), frozen_heap():
        raise RuntimeError("a chunk failed")
    assert gc.get_freeze_count() == 0


def test_a_heap_frozen_by_the_caller_is_left_alone():
    gc.freeze()
    try:
        before = gc.get_freeze_count()
        with frozen_heap():
            pass
        # not unfrozen by the run (">=": another thread of the test process may freeze more)
        assert before > 0 and gc.get_freeze_count() >= before
    finally:
        gc.unfreeze()
