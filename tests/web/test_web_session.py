"""A protocol session driven by three scripted WebSocket members (issue 32): one break per
block boundary, of ``--break`` seconds (item 1); one participant number per connection
(item 4)."""

from __future__ import annotations

import numpy as np
import pytest
from lab_helpers import Member

from harness.data import game_table, load_dataset
from harness.web.live import Timing
from harness.web.modes import PlayContext
from harness.web.protocol import ProtocolMode, Trial, human_human_trials
from harness.web.recorder import DataRecorder
from harness.web.server import ServerThread, play_app

BREAK_S = 0.4


def _six_blocks(group: int, per_block: int = 2) -> list[Trial]:
    """The group's real schedule, its first ``per_block`` x 6 trials, in six blocks."""
    real = human_human_trials(group=group, seed=0)[:6 * per_block]
    return [Trial(t.number, k // per_block + 1, t.games) for k, t in enumerate(real)]


def test_a_six_block_session_has_one_break_per_block_boundary(tmp_path):
    trials = _six_blocks(5)
    ctx = PlayContext(DataRecorder(tmp_path / "d"),
                      Timing(speed=60.0, countdown_s=0.0, feedback_s=0.0, break_s=BREAK_S),
                      session="six", seed=0)
    mode = ProtocolMode(ctx, "human-human", 5, consent="c", trials=trials)
    with ServerThread(play_app(mode)) as srv:
        here = f"127.0.0.1:{srv.port}"
        members = [Member(f"ws://{here}/ws", m, f"http://{here}") for m in (1, 2, 3)]
        for m in members:
            m.start()
        for m in members:
            m.join(150)
    assert all(m.error is None and not m.is_alive() for m in members)
    for m in members:
        assert m.screens("done"), "the session did not finish"
        breaks = m.screens("break")
        assert [b["block"] for _, b in breaks] == [1, 2, 3, 4, 5]  # one per boundary
        for t, b in breaks:
            # the break screen says --break seconds, and no game starts before it ends
            assert abs((b["ends_at_ms"] / 1000 - t) - BREAK_S) < 0.25
            nxt = next(tt for tt, x in m.got if tt > t and x.get("t") == "game")
            assert nxt >= b["ends_at_ms"] / 1000 - 0.02
    ds = load_dataset(tmp_path / "d")
    assert len(ds) == 2 * len(trials)
    blocks = sorted({int(b) for b in ds.meta["block"]})
    assert blocks == [1, 2, 3, 4, 5, 6]
    # the final screen: the participant's mean and total unrounded (the page shows two
    # decimals of them, -14.37 not -14.40), from the recorded scores
    tab = game_table(ds)
    for m in members:
        pid = f"H05-{m.member}"
        mine = [tab.ped_score[i] if ds.meta["ped_player"][i] == pid else tab.veh_score[i]
                for i in range(len(ds)) if pid in (ds.meta["ped_player"][i],
                                                    ds.meta["veh_player"][i])]
        done = m.screens("done")[-1][1]
        assert done["games"] == len(mine)
        assert done["mean_score"] == pytest.approx(np.mean(mine), abs=1e-9)
        assert done["total_score"] == pytest.approx(np.sum(mine), abs=1e-9)
        # what is recorded, as the participants are told: no name field in a protocol session
        told = m.screens("instructions")[-1][1]["recording"]
        assert "name you type" not in told and "participant number" in told
    ctx.recorder.close()


def test_one_page_takes_one_participant_number(tmp_path):
    """A page registered as member 1 that registers again as 2 keeps 1: member 2 stays free
    for its own page, participants.csv has one row for that page, and ready counts it."""
    from lab_helpers import ws_session

    ctx = PlayContext(DataRecorder(tmp_path / "d"), Timing(speed=60.0, countdown_s=0.0,
                      feedback_s=0.0, break_s=0.0), session="one", seed=0)
    mode = ProtocolMode(ctx, "human-human", 3, consent="c", trials=_six_blocks(3, 1)[:1])
    with ServerThread(play_app(mode)) as srv:
        here = f"127.0.0.1:{srv.port}"
        reg = [{"t": "hello", "token": None}] + [
            {"t": "register", "member": m, "gender": "F", "age_group": "<30", "consent": True}
            for m in (1, 2)]
        got, _, _ = ws_session(f"ws://{here}/ws", reg, f"http://{here}", wait_s=0.8)
        status = mode.status()
    assert list(status["registered"]) == ["H03-1"]
    rows = (tmp_path / "d" / "participants.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].startswith("H03-1,")
    said = [m.get("text", "") for m in got if m.get("screen") == "wait"]
    assert "already registered as H03-1" in said[-1]
    ctx.recorder.close()
