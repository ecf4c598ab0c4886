"""One game played live: the 20 Hz clock on top of :class:`~harness.game.episode.Episode`.

Each person is seated as an :class:`~harness.game.episode.ExternalPolicy`; before every step
its value is set to the person's current key state (accelerate, decelerate, or hold when
nothing — or both — is pressed). The opponent is any policy of the registry. After each step
the new state is sent to the people in the game; the page draws what it is sent and nothing
else, so what a person saw is exactly what the physics computed and what is recorded.

Timing (docs/web.md): a countdown (Methods 4.1: 5 s, showing the role and the initial speed),
then one frame every ``dt / speed`` seconds of wall time (``speed`` = 1 in experiments; tests
and demos may run the clock faster: the recorded game is the same frame by frame), then the
outcome and score for 3.5 s (Methods 4.1). The clock keeps deadlines (no drift); when a step
runs late (a slow opponent) it does not burst to catch up: the game then runs slower than real
time rather than skipping what people see.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from harness.game import ACC, DEC, DEFAULT_CONFIG, HOLD, GameConfig
from harness.game.episode import Assignment, Episode, ExternalPolicy, GameBatch
from harness.game.scoring import OUTCOME_NAMES, RUNNING, speed_change_cost
from harness.types import Policy
from harness.web.recorder import GameRecord

#: Methods 4.1: a 5-s countdown before each trial, feedback shown for 3.5 s after it.
COUNTDOWN_S = 5.0
FEEDBACK_S = 3.5


@dataclass(frozen=True)
class Timing:
    """Wall-clock settings of live games.

    Attributes:
        speed: simulation frames per wall-clock frame period (1 = real time, 20 Hz).
        countdown_s: countdown before each game, s.
        feedback_s: how long the outcome and score stay on screen, s.
        break_s: breaks between blocks of a protocol session, s (Methods 4.1: 1 min).
    """

    speed: float = 1.0
    countdown_s: float = COUNTDOWN_S
    feedback_s: float = FEEDBACK_S
    break_s: float = 60.0


class Controller(Protocol):
    """A person as a game sees them: a key state, the id of the last key event, a mailbox."""

    pid: str
    seq: int

    def action(self) -> int:
        """ACC, DEC or HOLD from the current key state."""
        ...

    def send(self, msg: dict[str, Any]) -> None:
        """Queue a message to the person's page (dropped while disconnected)."""
        ...

    def show(self, screen: dict[str, Any]) -> None:
        """Set (and send) the screen the person's page shows, kept for a reload."""
        ...


def key_action(acc: bool, dec: bool) -> int:
    """The input of one frame: accelerate, decelerate, or hold (nothing or both pressed)."""
    if acc and not dec:
        return ACC
    if dec and not acc:
        return DEC
    return HOLD


@dataclass
class GameSpec:
    """What to play.

    Attributes:
        game_id: unique id (data-set key).
        initial: ``ped_x0, veh_y0, ped_v0, veh_v0``.
        people: role -> the person playing it (one or two roles).
        opponent: the policy of the role no person plays (``None`` when two people play).
        opponent_label: what the data set records as that player (``robot-neutral``, ...).
        orientation: ``horizontal`` / ``vertical`` (drawing only).
        meta: games.csv columns to record.
        title: a line shown above the game (e.g. "Trial 12 of 108").
        record: write the game to the data set (practice games are not).
    """

    game_id: str
    initial: tuple[float, float, float, float]
    people: dict[str, Controller]
    opponent: Policy | None = None
    opponent_label: str = ""
    orientation: str = "horizontal"
    meta: dict[str, str] = field(default_factory=dict)
    title: str = ""
    record: bool = True


@dataclass
class GameOutcome:
    """The end of a live game."""

    record: GameRecord
    outcome: str
    ped_score: float
    veh_score: float
    frames: int
    wall_s: float


def _layout(config: GameConfig) -> dict[str, Any]:
    p, v = config.ped, config.veh
    return {"ped": {"v_max": p.v_max, "dest": p.destination, "w": p.hitbox_w, "h": p.hitbox_h},
            "veh": {"v_max": v.v_max, "dest": v.destination, "w": v.hitbox_w, "h": v.hitbox_h},
            "conflict": [config.collision_x, config.collision_y], "dt": config.dt,
            "r_ini": config.r_ini, "r_first": config.r_first, "k": config.k,
            "c_max": config.c_max}


def feedback(role: str, outcome: str, ped_score: float, veh_score: float, change_frames: int,
             config: GameConfig = DEFAULT_CONFIG) -> dict[str, Any]:
    """The score screen of Methods 4.1: remaining points + priority reward, or the penalty."""
    score = ped_score if role == "ped" else veh_score
    first = (outcome == "ped_first" and role == "ped") or (outcome == "veh_first" and role == "veh")
    remaining = float(config.r_ini - speed_change_cost(change_frames, config))
    text = {"collision": "Collision", "timeout": "Time is up"}.get(
        outcome, "You crossed first" if first else "The other player crossed first")
    return {"outcome": outcome, "headline": text, "score": round(float(score), 2),
            "remaining": round(remaining, 2),
            "bonus": float(config.r_first) if first else 0.0,
            "collision": outcome == "collision"}


async def play_live(spec: GameSpec, timing: Timing, config: GameConfig = DEFAULT_CONFIG,
                    seed: int = 0) -> GameOutcome:
    """Play one game in real time; return its record (the caller writes it)."""
    x0, y0, pv0, vv0 = (float(v) for v in spec.initial)
    batch = GameBatch.from_initial([x0], [y0], [pv0], [vv0], game_id=[spec.game_id])
    seats: list[tuple[ExternalPolicy, Controller]] = []
    assignments = []
    for role, person in spec.people.items():
        ext = ExternalPolicy(name=person.pid)
        assignments.append(Assignment(ext, np.array([0]), np.array([role == "veh"])))
        seats.append((ext, person))
    missing = [r for r in ("ped", "veh") if r not in spec.people]
    if missing:
        if spec.opponent is None:
            raise ValueError(f"game {spec.game_id}: nobody plays the {missing[0]}")
        assignments.append(Assignment(spec.opponent, np.array([0]),
                                      np.array([missing[0] == "veh"]), seed))
    ep = Episode(batch, assignments, config=config, record=True)
    exts = [ep.players[i] for i in range(len(seats))]
    loop = asyncio.get_running_loop()
    start_info = {"t": "game", "game_id": spec.game_id, "initial": [x0, y0, pv0, vv0],
                  "orientation": spec.orientation, "layout": _layout(config),
                  "title": spec.title, "countdown_s": timing.countdown_s, "speed": timing.speed}
    for role, person in spec.people.items():
        person.show({**start_info, "role": role, "phase": "countdown",
                     "ends_at_ms": _epoch_ms() + 1000 * timing.countdown_s})
    await asyncio.sleep(timing.countdown_s)
    for role, person in spec.people.items():
        person.show({**start_info, "role": role, "phase": "play"})
    period = config.dt / timing.speed
    t0 = time.monotonic()
    deadline = loop.time()
    away = 0  # frames in which a person's page was disconnected (their keys: released)
    while True:
        acks = []
        gone = False
        for ext, (_e, person) in zip(exts, seats, strict=True):
            ext.values[:] = person.action()
            acks.append(person.seq)
            gone = gone or not getattr(person, "is_connected", True)
        away += gone
        if await ep.step():
            break
        g = ep.game
        s = g.state()[0]
        frame = {"t": "frame", "f": int(ep.step_no), "s": [round(float(v), 6) for v in s],
                 "chg": [int(g.ped_change_frames[0]), int(g.veh_change_frames[0])]}
        for (_e, person), ack in zip(seats, acks, strict=True):
            person.send({**frame, "ack": ack})
        if g.done:
            continue  # the next step records the terminal frame's input and ends play
        deadline += period
        delay = deadline - loop.time()
        if delay > 0:
            await asyncio.sleep(delay)
        else:
            deadline = loop.time()  # late: no burst of frames to catch up
    wall = time.monotonic() - t0
    res = ep.result()
    code = int(res.outcome[0])
    outcome = OUTCOME_NAMES[code] if code != RUNNING else "timeout"
    ps, vs = float(res.ped_score[0]), float(res.veh_score[0])
    meta = dict(spec.meta)
    meta.update({"outcome": outcome, "ped_score": f"{ps:.6f}", "veh_score": f"{vs:.6f}",
                 "orientation": spec.orientation, "abandoned": "1" if away else "0",
                 "disconnected_frames": str(away)})
    rec = GameRecord(spec.game_id, (x0, y0, pv0, vv0), res.ped_actions[0].astype(np.int8),
                     res.veh_actions[0].astype(np.int8), res.states[0], meta)
    chg = {"ped": int(res.ped_change_frames[0]), "veh": int(res.veh_change_frames[0])}
    for role, person in spec.people.items():
        person.show({**start_info, "role": role, "phase": "feedback",
                     "final": [round(float(v), 6) for v in res.states[0, -1]],
                     "feedback": feedback(role, outcome, ps, vs, chg[role], config),
                     "scores": {"ped": round(ps, 6), "veh": round(vs, 6)}})
    return GameOutcome(rec, outcome, ps, vs, int(res.steps), wall)


def _epoch_ms() -> float:
    return time.time() * 1000.0


__all__ = ["COUNTDOWN_S", "Controller", "FEEDBACK_S", "GameOutcome", "GameSpec", "Timing",
           "feedback", "key_action", "play_live"]
