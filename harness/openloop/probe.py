"""Which of a run's calls its cassette will answer, by request key (issue 31).

A call is replayed only when the cassette holds the exact request key the run will ask
(:func:`harness.providers.cache.request_key`: litellm model, endpoint, parameters, template
hash and the rendered messages). The prompts after a keyframe's first decision depend on the
answers before them (and on the outcome model's outputs along the way), so the keys cannot be
listed without playing: :func:`probe_replay` plays the keyframes still to do offline, with the
run's own :class:`~harness.providers.client.ProviderClient` reading the run's cassettes (the
code that decides replay in the run decides it here), and nothing else answers. A keyframe's
decisions up to its first miss are replayed; from the miss on, every decision the keyframe can
still reach is a live call (:func:`reachable_decisions`: the opponent replays its recording,
so where the recorded game ends by the opponent's passage or a timeout, the simulated one ends
there at the latest, whatever the agent does).

Nothing is written and no provider is called.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Probe:
    """What the cassette answers for one condition's keyframes still to do.

    Attributes:
        replayed: decisions the cassette answers (their exact key is recorded).
        live: decisions left to call live (every decision a keyframe can still reach from
            its first miss on; an upper bound of the calls the run makes).
        asked: the request keys the probe asked that the cassette held.
        first_miss: keyframe id -> decision index of its first miss (absent: none).
    """

    replayed: int = 0
    live: int = 0
    asked: set[str] = field(default_factory=set)
    first_miss: dict[str, int] = field(default_factory=dict)


def reachable_decisions(plan: Any, keyframe: dict[str, Any]) -> list[int]:
    """The decision indices a keyframe's simulated game can reach, whatever the agent does.

    The opponent replays its recorded actions, so its trajectory is the recording's: where the
    recorded game ended by the opponent's first passage or a timeout at frame T (neither
    depends on the agent), the simulated game has ended by T, and a decision at frame
    ``keyframe + step >= T`` is never asked. Otherwise (the agent's role passed first, a
    collision) every decision of the cadence is reachable.
    """
    from harness.game.scoring import PED_FIRST, TIMEOUT, VEH_FIRST

    cad = plan.cadence
    steps = [s for s in range(cad.horizon) if cad.decides_at(s)]
    g = plan.dataset.index_of(keyframe["game_id"])
    data = plan.data
    other_first = PED_FIRST if keyframe["role"] == "vehicle" else VEH_FIRST
    if int(data.outcome[g]) not in (other_first, TIMEOUT):
        return list(range(len(steps)))
    end = int(data.terminal[g])
    return [i for i, s in enumerate(steps) if int(keyframe["frame"]) + s < end]


def reachable_counts(plan: Any, keyframes: list[dict[str, Any]]) -> dict[str, int]:
    """keyframe id -> how many decisions it can reach (:func:`reachable_decisions`, for many
    keyframes at once)."""
    import numpy as np

    from harness.game.scoring import PED_FIRST, TIMEOUT, VEH_FIRST

    if not keyframes:
        return {}
    cad = plan.cadence
    steps = np.array([s for s in range(cad.horizon) if cad.decides_at(s)])
    g = np.array([plan.dataset.index_of(k["game_id"]) for k in keyframes])
    frame = np.array([int(k["frame"]) for k in keyframes])
    veh = np.array([k["role"] == "vehicle" for k in keyframes])
    outcome = plan.data.outcome[g].astype(int)
    other_first = np.where(veh, PED_FIRST, VEH_FIRST)
    bounded = (outcome == other_first) | (outcome == TIMEOUT)
    end = plan.data.terminal[g].astype(int)
    n = ((frame[:, None] + steps[None, :]) < end[:, None]).sum(axis=1)
    n = np.where(bounded, n, len(steps))
    return {k["keyframe_id"]: int(c) for k, c in zip(keyframes, n, strict=True)}


class _ReadOnly:
    """The plan's cassettes, read only (the probe never records, never closes them)."""

    def __init__(self, store: Any) -> None:
        self.store = store
        self.asked: set[str] = set()

    def get(self, model: str, key: str) -> dict[str, Any] | None:
        rec = self.store.get(model, key)
        if rec is not None:
            self.asked.add(key)
        return rec

    def existed(self, model: str) -> bool:
        return self.store.existed(model)

    async def claim(self, model: str, key: str) -> None:
        return None

    def unclaim(self, model: str, key: str) -> None:
        pass

    def close(self) -> None:
        pass


def probe_replay(plan: Any, condition: Any, todo: list[dict[str, Any]]) -> Probe:
    """Play ``todo`` (keyframes of ``condition``, a
    :class:`~harness.openloop.work.LLMCondition`) offline against the plan's cassettes: the
    decisions they answer by exact key and the live calls left (:class:`Probe`)."""
    from harness.openloop.accounting import LLMSetup
    from harness.openloop.rollout import keyframe_batch, play_keyframes
    from harness.openloop.session import make_predictor
    from harness.providers.client import ProviderClient

    out = Probe()
    if not todo:
        return out
    store = _ReadOnly(plan.cassettes)
    client = ProviderClient(plan.registry, cassette_dir=plan.cassette_dir, record_mode="none",
                            offline=True, use_cache=False, cassettes=store)
    setup = LLMSetup.for_data(plan.templates, client, plan.data,
                              strict_protocol=plan.config.strict_protocol)
    policy = setup.llm_policy(condition.model, condition.strategy)
    batch = keyframe_batch(todo, plan.dataset.index_of)
    _, decisions = asyncio.run(play_keyframes(plan.data, batch, policy,
                                              make_predictor(plan.outcome_model),
                                              agent=condition.agent))
    client.close()
    for d in decisions:
        if d.source != "cassette":
            prev = out.first_miss.get(d.keyframe_id)
            if prev is None or d.decision_index < prev:
                out.first_miss[d.keyframe_id] = d.decision_index
    for d in decisions:
        miss = out.first_miss.get(d.keyframe_id)
        if d.source == "cassette" and (miss is None or d.decision_index < miss):
            out.replayed += 1
    for k in todo:
        miss = out.first_miss.get(k["keyframe_id"])
        if miss is not None:
            out.live += sum(1 for i in reachable_decisions(plan, k) if i >= miss)
    out.asked = store.asked
    return out
