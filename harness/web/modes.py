"""Free play: a person against a registered policy (``solo``) or two people paired in a lobby
(``pair``). The experiments of the paper are in :mod:`harness.web.protocol`.

A mode receives the pages' messages and drives their screens (:meth:`Person.show`); the
games themselves are :func:`harness.web.live.play_live`.
"""

from __future__ import annotations

import asyncio
import logging
import re
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from harness.game import DEFAULT_CONFIG, LEVELS, GameConfig
from harness.game.conditions import factorial_condition
from harness.policies.registry import PolicyContext, resolve
from harness.types import ROLE_NAMES
from harness.web.live import GameOutcome, GameSpec, Timing, play_live
from harness.web.people import Person
from harness.web.recorder import DataRecorder

log = logging.getLogger("harness.web")


@dataclass
class PlayContext:
    """What every mode shares.

    Attributes:
        recorder: the data set games are appended to.
        timing: clock and screen durations.
        config: game constants.
        policies: context for resolving opponent names.
        session: a label written into every game (``session`` column) and its ids.
        seed: seeds conditions, roles and orders.
    """

    recorder: DataRecorder
    timing: Timing = field(default_factory=Timing)
    config: GameConfig = DEFAULT_CONFIG
    policies: PolicyContext = field(default_factory=PolicyContext)
    session: str = ""
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.session:
            self.session = time.strftime("%Y%m%dT%H%M%S")
        self.rng = np.random.default_rng(self.seed)
        self._n = 0

    def new_game_id(self, prefix: str) -> str:
        """A game id unused in the data set."""
        while True:
            self._n += 1
            gid = f"{prefix}-{self.session}-{self._n:04d}"
            if not self.recorder.has_game(gid):
                return gid

    async def play(self, spec: GameSpec, seed: int = 0) -> GameOutcome:
        """Play a game live, append it to the data set, keep its score on screen."""
        out = await play_live(spec, self.timing, self.config, seed)
        if spec.record:
            try:
                await asyncio.to_thread(self.recorder.append, out.record)
            except (OSError, ValueError) as exc:  # the game is lost, the session goes on
                log.error("could not record game %s: %s", spec.game_id, exc)
        await asyncio.sleep(self.timing.feedback_s)
        return out

    def random_condition(self) -> tuple[tuple[float, float, float, float], str, str]:
        """A Table S3 condition drawn uniformly: initial state and the two level names."""
        pos = LEVELS[int(self.rng.integers(3))]
        spd = LEVELS[int(self.rng.integers(3))]
        c = factorial_condition(pos, spd)
        return (c.ped_x0, c.veh_y0, c.ped_v0, c.veh_v0), pos, spd


#: Free play (a name field on the page): what is recorded.
RECORDING_NOTICE = ("Your games (every key you press, frame by frame) and the name you type "
                    "are recorded in a research data set.")
#: Protocol sessions (no name: a participant number and the registration answers).
PROTOCOL_RECORDING_NOTICE = ("Your games (every key you press, frame by frame) and your "
                             "registration answers (participant number, gender, age group and "
                             "age if given) are recorded in a research data set.")


def game_facts(config: GameConfig = DEFAULT_CONFIG,
               recording: str = RECORDING_NOTICE) -> dict[str, Any]:
    """What a first-time player is told, from the game's constants: the endowment and the
    first-passage reward (Table S4: 50, 50), the speed-change cost rate and cap (eq. S2,
    Table S4: 50/3 points per second of key holding, at most 50), the collision penalties
    (Table S4: -150 pedestrian, -100 vehicle) and the time limit (the harness's
    ``max_duration_s`` cap, docs/decisions.md); roles are drawn at random."""
    return {"facts": {"r_ini": config.r_ini, "r_first": config.r_first,
                      "cost_per_s": round(config.k, 2), "cost_max": config.c_max,
                      "penalty": {"ped": config.ped.collision_penalty,
                                  "veh": config.veh.collision_penalty},
                      "time_limit_s": config.max_duration_s},
            "recording": recording}


CONSENT_NEEDED = "Please tick the box to agree that your games are recorded."


def consented(person: Person, msg: dict[str, Any]) -> bool:
    """Free play records games too: the page's start must carry ``consent: true`` once."""
    if msg.get("consent") is True:
        person.info["consent"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    return bool(person.info.get("consent"))


def clean_name(raw: Any, fallback: str) -> str:
    """A player label safe for the data set: letters, digits, ``-_.``; at most 32 chars."""
    s = re.sub(r"[^A-Za-z0-9_.-]+", "-", str(raw or "")).strip("-")[:32]
    return s or fallback


class Mode:
    """Base of the play modes: page messages in, screens out."""

    kind = "base"

    def __init__(self, ctx: PlayContext) -> None:
        self.ctx = ctx
        self.tasks: set[asyncio.Task] = set()

    def spawn(self, coro) -> asyncio.Task:
        """Run a coroutine in the background, logging its failure."""
        task = asyncio.get_running_loop().create_task(coro)
        self.tasks.add(task)

        def done(t: asyncio.Task) -> None:
            self.tasks.discard(t)
            if not t.cancelled() and t.exception() is not None:
                log.error("play task failed", exc_info=t.exception())

        task.add_done_callback(done)
        return task

    async def start(self) -> None:
        """Background work when the server starts (protocol sessions)."""

    async def stop(self) -> None:
        """Cancel background work."""
        for t in list(self.tasks):
            t.cancel()
        for t in list(self.tasks):
            try:
                await t
            except (asyncio.CancelledError, Exception):  # noqa: BLE001 - shutting down
                pass

    def on_connect(self, person: Person, created: bool) -> None:
        """A page connected (``created``: a new person)."""

    def on_message(self, person: Person, msg: dict[str, Any]) -> None:
        """A message from a page (keys are handled by the server)."""

    def status(self) -> dict[str, Any]:
        """For ``/api/status``."""
        return {"mode": self.kind, "games_recorded": len(self.ctx.recorder.records)}

    def holds(self, person: Person) -> bool:
        """Whether the mode still needs this person after their page closed (a game in
        progress, a registered participant); others are forgotten (:meth:`Hub.release`)."""
        return False


class SoloMode(Mode):
    """A person against one registered policy, game after game.

    Args:
        ctx: shared context.
        opponent: registry name of the opponent (``robot-neutral``, ``student:...``).
        role: the person's role: ``ped``, ``veh`` or ``random`` (per game).
    """

    kind = "solo"

    def __init__(self, ctx: PlayContext, opponent: str, role: str = "random") -> None:
        super().__init__(ctx)
        resolve(opponent, ctx.policies)  # fail at start on an unknown name
        self.opponent, self.role = opponent, role
        self.playing: set[str] = set()

    def home(self, person: Person, last: dict[str, Any] | None = None,
             error: str = "") -> dict[str, Any]:
        return {"screen": "home", "mode": self.kind, "opponent": self.opponent,
                "role": self.role, "name": person.pid, "last": last, "error": error,
                "consented": bool(person.info.get("consent")),
                "button": "Start a game" if last is None else "Play again",
                **game_facts(self.ctx.config)}

    def holds(self, person: Person) -> bool:
        return person.token in self.playing

    def on_connect(self, person: Person, created: bool) -> None:
        if created:
            person.show(self.home(person))

    def on_message(self, person: Person, msg: dict[str, Any]) -> None:
        if msg.get("t") == "start" and person.token not in self.playing:
            person.pid = clean_name(msg.get("name"), person.pid or f"guest-{person.token[:4]}")
            if not consented(person, msg):
                person.show(self.home(person, person.screen.get("last"), CONSENT_NEEDED))
                return
            self.playing.add(person.token)
            self.spawn(self._play(person))

    async def _play(self, person: Person) -> None:
        try:
            ctx = self.ctx
            role = self.role if self.role in ("ped", "veh") else (
                "ped" if ctx.rng.random() < 0.5 else "veh")
            other = "veh" if role == "ped" else "ped"
            init, pos, spd = ctx.random_condition()
            policy = resolve(self.opponent, ctx.policies)
            players = {role: person.pid, other: self.opponent}
            spec = GameSpec(ctx.new_game_id("solo"), init, {role: person}, policy, self.opponent,
                            meta={"position_condition": pos, "speed_condition": spd,
                                  "ped_player": players["ped"], "veh_player": players["veh"],
                                  "mode": "solo", "session": ctx.session, "opponent": "policy",
                                  f"{other}_policy": self.opponent,
                                  "started_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                  "consented_at": person.info.get("consent", "")},
                            title=f"You are the {ROLE_NAMES[role]}")
            out = await ctx.play(spec, seed=int(ctx.rng.integers(2**31)))
            fb = person.screen.get("feedback", {})
            person.show(self.home(person, {"game_id": spec.game_id, "outcome": out.outcome,
                                           "score": fb.get("score")}))
        finally:
            self.playing.discard(person.token)


class PairMode(Mode):
    """Two people on two pages, paired in a lobby in the order they ask; roles drawn per game."""

    kind = "pair"

    def __init__(self, ctx: PlayContext) -> None:
        super().__init__(ctx)
        self.waiting: list[Person] = []
        self.busy: set[str] = set()

    def lobby(self, person: Person, last: dict[str, Any] | None = None,
              error: str = "") -> dict[str, Any]:
        return {"screen": "home", "mode": self.kind, "name": person.pid, "last": last,
                "error": error, "consented": bool(person.info.get("consent")),
                "button": "Find a partner", **game_facts(self.ctx.config)}

    def holds(self, person: Person) -> bool:
        return person.token in self.busy

    def on_connect(self, person: Person, created: bool) -> None:
        if created:
            person.show(self.lobby(person))

    def on_message(self, person: Person, msg: dict[str, Any]) -> None:
        if msg.get("t") != "start" or person.token in self.busy or person in self.waiting:
            return
        person.pid = clean_name(msg.get("name"), person.pid or f"guest-{person.token[:4]}")
        if not consented(person, msg):
            person.show(self.lobby(person, person.screen.get("last"), CONSENT_NEEDED))
            return
        self.waiting = [p for p in self.waiting if p.is_connected]
        if self.waiting:
            other = self.waiting.pop(0)
            self.spawn(self._play(other, person))
        else:
            self.waiting.append(person)
            person.show({"screen": "wait", "text": "Waiting for another player to join..."})

    def status(self) -> dict[str, Any]:
        return {**super().status(), "waiting": len(self.waiting), "playing": len(self.busy)}

    async def _play(self, a: Person, b: Person) -> None:
        ctx = self.ctx
        self.busy |= {a.token, b.token}
        try:
            ped, veh = (a, b) if ctx.rng.random() < 0.5 else (b, a)
            init, pos, spd = ctx.random_condition()
            spec = GameSpec(ctx.new_game_id("pair"), init, {"ped": ped, "veh": veh},
                            meta={"position_condition": pos, "speed_condition": spd,
                                  "ped_player": ped.pid, "veh_player": veh.pid, "mode": "pair",
                                  "session": ctx.session, "opponent": "human",
                                  "started_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
            spec.title = "Paired with another player"
            out = await ctx.play(spec)
            for p in (a, b):
                fb = p.screen.get("feedback", {})
                p.show(self.lobby(p, {"game_id": spec.game_id, "outcome": out.outcome,
                                      "score": fb.get("score")}))
        finally:
            self.busy -= {a.token, b.token}


__all__ = ["Mode", "PROTOCOL_RECORDING_NOTICE", "PairMode", "PlayContext", "RECORDING_NOTICE", "ROLE_NAMES", "SoloMode",
           "clean_name", "consented", "game_facts"]
