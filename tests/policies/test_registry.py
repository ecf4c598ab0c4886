"""The policy registry: one naming scheme, clear refusals."""

from __future__ import annotations

import numpy as np
import pytest

from harness.game.episode import GameBatch, pairing, play_sync
from harness.policies import PolicyContext, UnknownPolicy, known_names, resolve


@pytest.mark.parametrize("name", ["hold", "robot-aggressive", "robot-neutral", "robot-yielding",
                                  "ROBOT-Neutral", "proxy:H01-1", "proxy:h32-3"])
def test_reference_names_resolve_and_play(name):
    pol = resolve(name)
    assert pol.output in ("action", "target") and pol.interval >= 1
    b = GameBatch.from_initial([-15.0] * 4, [-30.0] * 4, [1.5] * 4, [3.0] * 4)
    ep = play_sync(b, pairing(pol, resolve("hold"), 4))
    assert (ep.terminal_frame > 0).all()


def test_unknown_names_suggest_close_ones():
    with pytest.raises(UnknownPolicy, match="did you mean robot-neutral"):
        resolve("robot-netural")
    with pytest.raises(UnknownPolicy, match="did you mean proxy:H01-"):
        resolve("proxy:H01-9")
    assert "hold" in known_names()


def test_human_needs_a_recording_and_llm_needs_a_run():
    with pytest.raises(ValueError, match="open loop"):
        resolve("human")
    with pytest.raises(ValueError, match="model registry"):
        resolve("llm:mock-cautious/hsn")
    with pytest.raises(UnknownPolicy, match="llm:<model>/<strategy>"):
        resolve("llm:nostrategy", PolicyContext(llm=object()))


def test_a_proxy_is_a_stochastic_but_seeded_player():
    pol = resolve("proxy:H05-2")
    b = GameBatch.from_initial([-15.0] * 50, [-30.0] * 50, [1.5] * 50, [3.0] * 50)
    a = play_sync(b, pairing(pol, resolve("robot-neutral"), 50, seed=3))
    c = play_sync(b, pairing(pol, resolve("robot-neutral"), 50, seed=3))
    d = play_sync(b, pairing(pol, resolve("robot-neutral"), 50, seed=4))
    assert np.array_equal(a.terminal_frame, c.terminal_frame)
    assert not np.array_equal(a.terminal_frame, d.terminal_frame)
