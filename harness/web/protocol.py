"""Protocol sessions: the paper's two experiments run for one group of three participants.

* ``human-human`` (Methods 4.1): the schedule of :func:`harness.population.protocol.build_schedule`
  for the group: 108 trials (3 pairings x 2 roles x 3 positions x 3 speeds x 2 orientations,
  each once, in a random order), in six blocks separated by 1-min breaks. In each trial the
  pair of the pairing level plays one game and the third member plays the rule-based robot of
  the trial's type (6 of each type per pairing x role cell), so two games run at once.
* ``human-ai`` (Methods 4.4, Supp. Note 2.2): every participant plays 72 trials (4 agent
  strategies x 2 roles x 3 positions x 3 speeds, each once, in a random order per participant;
  orientation omitted), in six blocks separated by 1-min breaks, each against their own agent:
  three games run at once. Participants are told the pairing scheme of the human-human
  experiment (Methods 4.4), by the same text.

Trials start together for the whole group; a trial waits for anyone who is disconnected
(a reloaded page reconnects within a second). The schedule depends only on (protocol, group,
seed), and game ids on (protocol, group, trial), so a session restarted on the same data
directory skips the games already recorded and goes on where it stopped.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from harness.game import LEVELS, ORIENTATIONS
from harness.game.conditions import factorial_condition
from harness.policies.registry import resolve
from harness.population.protocol import build_schedule, participant_id
from harness.population.robot import ROBOT_TYPES, robot_player_id
from harness.web.live import GameSpec
from harness.web.modes import (
    PROTOCOL_RECORDING_NOTICE,
    ROLE_NAMES,
    Mode,
    PlayContext,
    game_facts,
)
from harness.web.people import Person

PROTOCOLS = ("human-human", "human-ai")
#: Participant-code letters (Supp. Note 2): H = human-human, C = human-AI (closed loop).
ID_LETTER = {"human-human": "H", "human-ai": "C"}
N_BLOCKS = 6  # Methods 4.1 and 4.4: six blocks separated by 1-min breaks
#: The agent strategies of the human-AI experiment (Methods 4.4), in the paper's order.
AGENT_STRATEGIES: tuple[str, ...] = ("base", "scot", "ra", "hsn")
GENDERS = ("M", "F")
AGE_GROUPS = ("<30", ">=30")

#: What participants are told about pairing (Methods 4.1; in the human-AI experiment the same
#: description was given, Methods 4.4).
PAIRING_TEXT = (
    "You play in a group of three participants. In every trial, two of you play each other, "
    "while the third plays a computer-controlled agent, so two games run at the same time. "
    "Who plays whom changes from trial to trial, and you are not told who your opponent is."
)
DEFAULT_CONSENT = (
    "The experimenter has not configured a consent text for this session (harness play "
    "--consent FILE). Please ask the experimenter before you continue."
)


@dataclass(frozen=True)
class TrialGame:
    """One game of a trial.

    Attributes:
        game_id: stable id (protocol, group, trial, game).
        people: role -> member number (1-3) of the participants who play it.
        opponent: registry name of the policy in the remaining role (``None``: two people).
        opponent_kind: ``human``, ``robot`` or ``agent`` (the ``opponent`` column).
        position, speed: Table S3 levels; orientation: ``horizontal`` / ``vertical``.
        extra: further games.csv columns (``pairing``, ``robot_type``, ``agent_strategy``).
    """

    game_id: str
    people: dict[str, int]
    opponent: str | None
    opponent_kind: str
    position: str
    speed: str
    orientation: str
    extra: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class Trial:
    """A trial: its number (1-based), block (1-based) and the games played at once."""

    number: int
    block: int
    games: tuple[TrialGame, ...]


def _block(trial: int, n_trials: int, n_blocks: int = N_BLOCKS) -> int:
    per = -(-n_trials // n_blocks)
    return (trial - 1) // per + 1


def human_human_trials(group: int, seed: int) -> list[Trial]:
    """The 108 trials of one group (Methods 4.1), from the population stage's schedule."""
    sch = build_schedule(np.random.default_rng([seed, group]), n_groups=1)
    n = len(sch.trial)
    out = []
    for i in range(n):
        t = int(sch.trial[i])
        a, b, solo = int(sch.pair_a[i]), int(sch.pair_b[i]), int(sch.solo[i])
        role0 = int(sch.role[i]) == 0  # level 0: pair_a and the solo member are pedestrians
        pos, spd = LEVELS[int(sch.position[i])], LEVELS[int(sch.speed[i])]
        orient = ORIENTATIONS[int(sch.orientation[i])]
        kind = ROBOT_TYPES[int(sch.robot_type[i])]
        pairing = str(int(sch.pairing[i]) + 1)
        tag = f"H-g{group:02d}-t{t:03d}"
        hh = TrialGame(f"{tag}-hh", {"ped": a, "veh": b} if role0 else {"ped": b, "veh": a},
                       None, "human", pos, spd, orient, {"pairing": pairing})
        hr = TrialGame(f"{tag}-hr", {"ped" if role0 else "veh": solo}, robot_player_id(kind),
                       "robot", pos, spd, orient, {"pairing": pairing, "robot_type": kind})
        out.append(Trial(t, _block(t, n), (hh, hr)))
    return out


def human_ai_trials(group: int, seed: int, agents: dict[str, str]) -> list[Trial]:
    """The 72 trials of one group (Methods 4.4): each member's own random order of the 4 x 2 x
    3 x 3 conditions; trial t holds every member's t-th game.

    Args:
        agents: strategy label -> registry name of its agent (four entries).
    """
    cells = list(itertools.product(list(agents), ("ped", "veh"), LEVELS, LEVELS))
    orders = {m: np.random.default_rng([seed, group, m]).permutation(len(cells))
              for m in (1, 2, 3)}
    out = []
    for t in range(1, len(cells) + 1):
        games = []
        for m in (1, 2, 3):
            strat, role, pos, spd = cells[int(orders[m][t - 1])]
            games.append(TrialGame(f"C-g{group:02d}-t{t:03d}-m{m}", {role: m}, agents[strat],
                                   "agent", pos, spd, "horizontal",
                                   {"agent_strategy": strat}))
        out.append(Trial(t, _block(t, len(cells)), tuple(games)))
    return out


class ProtocolMode(Mode):
    """One group's experimental session (``human-human`` or ``human-ai``).

    Args:
        ctx: shared context (its ``session`` names the session in the data).
        protocol: ``human-human`` or ``human-ai``.
        group: the group number (participant ids ``H07-1`` ... / ``C07-1`` ...).
        agents: ``human-ai`` only: strategy label -> registry name of the agent.
        consent: the consent text participants must accept.
        pairing_text: what participants are told about pairing.
        practice: practice games per participant before the first trial (not recorded).
        trials: override the schedule (tests); default: the protocol's own.
    """

    def __init__(self, ctx: PlayContext, protocol: str, group: int = 1, *,
                 agents: dict[str, str] | None = None, consent: str = DEFAULT_CONSENT,
                 pairing_text: str = PAIRING_TEXT, practice: int = 0,
                 trials: list[Trial] | None = None) -> None:
        super().__init__(ctx)
        if protocol not in PROTOCOLS:
            raise ValueError(f"unknown protocol {protocol!r}; expected one of "
                             f"{', '.join(PROTOCOLS)}")
        if not 1 <= group <= 99:
            raise ValueError(f"group must be 1..99, got {group}")
        self.kind, self.protocol, self.group = protocol, protocol, group
        self.agents = dict(agents or {})
        if protocol == "human-ai":
            if len(self.agents) < 1:
                raise ValueError("the human-ai protocol needs its agents (--agents)")
            for name in self.agents.values():
                resolve(name, ctx.policies)  # fail at start on an unknown name
        self.consent, self.pairing_text, self.practice = consent, pairing_text, practice
        if trials is None:
            trials = (human_human_trials(group, ctx.seed) if protocol == "human-human"
                      else human_ai_trials(group, ctx.seed, self.agents))
        self.trials = trials
        self.n_blocks = max(t.block for t in trials) if trials else 0
        self.members: dict[int, Person] = {}
        self.ready: set[int] = set()
        self._ready_event: asyncio.Event | None = None
        self.runner: asyncio.Task | None = None
        self.current = 0
        self.finished = False
        self._check_session_file()

    # -- identity ---------------------------------------------------------------------------

    def participant_id(self, member: int) -> str:
        """``H07-2`` / ``C07-2`` (Supp. Note 2)."""
        return ID_LETTER[self.protocol] + participant_id(self.group, member)[1:]

    def _check_session_file(self) -> None:
        """The schedule must not change under a session that has games already."""
        f = self.ctx.recorder.journal / f"protocol-{self.protocol}-g{self.group:02d}.json"
        cfg = {"protocol": self.protocol, "group": self.group, "seed": self.ctx.seed,
               "agents": self.agents, "trials": len(self.trials)}
        if f.exists():
            old = json.loads(f.read_text("utf-8"))
            if old != cfg:
                raise ValueError(
                    f"{f}: this data directory already holds group {self.group} of the "
                    f"{self.protocol} protocol with other settings ({old}); use the same "
                    "--seed/--agents to resume it, or another --group or --data")
        else:
            f.write_text(json.dumps(cfg, sort_keys=True), "utf-8")

    # -- screens ----------------------------------------------------------------------------

    def _register_screen(self, error: str = "") -> dict[str, Any]:
        free = [m for m in (1, 2, 3) if m not in self.members
                or not self.members[m].is_connected]
        return {"screen": "register", "protocol": self.protocol, "group": self.group,
                "members": [{"member": m, "id": self.participant_id(m)} for m in free],
                "genders": list(GENDERS), "age_groups": list(AGE_GROUPS),
                "consent": self.consent, "error": error,
                **game_facts(self.ctx.config, PROTOCOL_RECORDING_NOTICE)}

    def _wait_screen(self, text: str) -> dict[str, Any]:
        return {"screen": "wait", "text": text}

    def on_connect(self, person: Person, created: bool) -> None:
        if created:
            person.show(self._register_screen())

    def holds(self, person: Person) -> bool:
        return any(p is person for p in self.members.values())

    def on_message(self, person: Person, msg: dict[str, Any]) -> None:
        kind = msg.get("t")
        if kind == "register":
            self._register(person, msg)
        elif kind == "ready":
            m = person.info.get("member")
            if m is not None and self._ready_event is not None:
                self.ready.add(int(m))
                person.show(self._wait_screen("Waiting for the other participants to be "
                                              "ready..."))
                if self.ready >= {1, 2, 3}:
                    self._ready_event.set()

    def _register(self, person: Person, msg: dict[str, Any]) -> None:
        try:
            member = int(msg.get("member", 0))
        except (TypeError, ValueError):
            member = 0
        gender, age_group = msg.get("gender"), msg.get("age_group")
        age = str(msg.get("age") or "").strip()
        err = ""
        mine = person.info.get("member")
        if mine is not None and mine != member and self.members.get(mine) is person:
            # one participant number per page: a second registration keeps the first
            person.show(self._wait_screen(
                f"You are already registered as {person.pid}. Waiting for the session..."))
            return
        if member not in (1, 2, 3):
            err = "Choose your participant number."
        elif member in self.members and self.members[member] is not person \
                and self.members[member].is_connected:
            err = f"{self.participant_id(member)} is already taken: choose another number."
        elif gender not in GENDERS or age_group not in AGE_GROUPS:
            err = "Answer the gender and age questions."
        elif age and not (age.isdigit() and 18 <= int(age) <= 120):
            err = "Age must be a whole number of years (18 or more), or left empty."
        elif msg.get("consent") is not True:
            err = "Please read the consent text and tick the box to take part."
        if err:
            person.show(self._register_screen(err))
            return
        pid = self.participant_id(member)
        person.pid = pid
        person.info = {"member": member, "gender": gender, "age_group": age_group}
        self.members[member] = person
        self.ctx.recorder.register({
            "participant_id": pid, "protocol": self.protocol, "group": self.group,
            "member": member, "gender": gender, "age_group": age_group, "age": age,
            "cohort": f"{gender}{age_group}",
            "consented_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
        if self.runner is None:
            person.show(self._wait_screen(
                f"You are {pid}. Waiting for the other participants to register "
                f"({len(self.members)} of 3)..."))
            for p in self.members.values():
                if p is not person and p.screen.get("screen") == "wait":
                    p.show(self._wait_screen(f"You are {p.pid}. Waiting for the other "
                                             f"participants to register ({len(self.members)} "
                                             "of 3)..."))
            if len(self.members) == 3:
                self.runner = self.spawn(self.run())
        else:
            person.show(self._wait_screen(f"Welcome back, {pid}. The session continues with "
                                          "the next trial..."))

    def status(self) -> dict[str, Any]:
        rec = self.ctx.recorder
        done = sum(all(rec.has_game(g.game_id) for g in t.games) for t in self.trials)
        return {**super().status(), "protocol": self.protocol, "group": self.group,
                "registered": {self.participant_id(m): p.is_connected
                               for m, p in sorted(self.members.items())},
                "trials_done": done, "trials": len(self.trials), "current_trial": self.current,
                "finished": self.finished}

    # -- the session ------------------------------------------------------------------------

    async def _all_connected(self) -> None:
        while True:
            away = [m for m in (1, 2, 3) if not self.members[m].is_connected]
            if not away:
                return
            ids = ", ".join(self.participant_id(m) for m in away)
            for m, p in self.members.items():
                if m not in away and p.screen.get("text") != f"Waiting for {ids} to reconnect...":
                    p.show(self._wait_screen(f"Waiting for {ids} to reconnect..."))
            # poll: a member may also come back as a new page that registers again
            await asyncio.sleep(0.2)

    def _spec(self, trial: Trial, g: TrialGame) -> GameSpec:
        ctx = self.ctx
        c = factorial_condition(g.position, g.speed)
        people = {role: self.members[m] for role, m in g.people.items()}
        players = {role: self.participant_id(m) for role, m in g.people.items()}
        policy = None
        for role in ("ped", "veh"):
            if role not in players:
                players[role] = g.opponent or ""
                policy = resolve(g.opponent or "", ctx.policies)
        meta = {"position_condition": g.position, "speed_condition": g.speed,
                "ped_player": players["ped"], "veh_player": players["veh"],
                "trial": str(trial.number), "mode": self.protocol, "session": ctx.session,
                "group": f"{self.group:02d}", "block": str(trial.block),
                "opponent": g.opponent_kind,
                "started_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), **g.extra}
        if policy is not None:
            meta["veh_policy" if "veh" not in g.people else "ped_policy"] = g.opponent or ""
        return GameSpec(g.game_id, (c.ped_x0, c.veh_y0, c.ped_v0, c.veh_v0), people, policy,
                        g.opponent or "", g.orientation, meta,
                        title=f"Trial {trial.number} of {len(self.trials)}")

    async def _play_game(self, spec: GameSpec) -> None:
        await self.ctx.play(spec, seed=int(self.ctx.rng.integers(2**31)))
        for p in spec.people.values():
            p.show(self._wait_screen("Waiting for the other games of this trial to end..."))

    async def _practice(self) -> None:
        ctx = self.ctx
        for k in range(self.practice):
            await self._all_connected()
            specs = []
            for m, p in sorted(self.members.items()):
                role = "ped" if (k + m) % 2 == 0 else "veh"
                init, pos, spd = ctx.random_condition()
                specs.append(GameSpec(f"practice-{m}-{k}", init, {role: p},
                                      resolve("robot-neutral", ctx.policies), "robot-neutral",
                                      title=f"Practice game {k + 1} of {self.practice} "
                                            f"(not recorded)", record=False))
            await asyncio.gather(*(self._play_game(s) for s in specs))

    async def run(self) -> None:
        """Instructions, practice, the trials in blocks with breaks, the final screen."""
        ctx, rec = self.ctx, self.ctx.recorder
        self._ready_event = asyncio.Event()
        n_left = sum(not all(rec.has_game(g.game_id) for g in t.games) for t in self.trials)
        for p in self.members.values():
            p.show({"screen": "instructions", "pairing": self.pairing_text,
                    "trials": len(self.trials), "left": n_left, "blocks": self.n_blocks,
                    "break_s": ctx.timing.break_s, "roles": ROLE_NAMES,
                    "id": p.pid, **game_facts(ctx.config, PROTOCOL_RECORDING_NOTICE)})
        await self._ready_event.wait()
        if not any(rec.has_game(g.game_id) for t in self.trials for g in t.games):
            await self._practice()
        last_block: int | None = None  # the block of the last trial played in this run
        for trial in self.trials:
            todo = [g for g in trial.games if not rec.has_game(g.game_id)]
            if not todo:
                continue
            if last_block is not None and trial.block != last_block:
                await self._break(last_block)  # one break per block boundary (Methods 4.1)
            last_block = trial.block
            self.current = trial.number
            await self._all_connected()
            await asyncio.gather(*(self._play_game(self._spec(trial, g)) for g in todo))
        self.finished = True
        for p in self.members.values():
            p.show(self._done_screen(p.pid))

    async def _break(self, block: int) -> None:
        ends = time.time() * 1000 + 1000 * self.ctx.timing.break_s
        for p in self.members.values():
            p.show({"screen": "break", "block": block, "blocks": self.n_blocks,
                    "ends_at_ms": ends})
        await asyncio.sleep(self.ctx.timing.break_s)

    def _done_screen(self, pid: str) -> dict[str, Any]:
        scores = []
        for r in self.ctx.recorder.records:
            if r.meta.get("mode") != self.protocol or r.meta.get("group") != f"{self.group:02d}":
                continue
            for role in ("ped", "veh"):
                if r.meta.get(f"{role}_player") == pid:
                    scores.append(float(r.meta.get(f"{role}_score", "nan")))
        # unrounded: the page formats every score one way, two decimals (-14.37, not -14.40)
        return {"screen": "done", "id": pid, "games": len(scores),
                "mean_score": float(np.mean(scores)) if scores else None,
                "total_score": float(np.sum(scores)) if scores else None}


def parse_agents(spec: str) -> dict[str, str]:
    """``base=student:a,scot=student:b,...`` (or four names in the paper's strategy order)
    into strategy label -> policy name."""
    parts = [p.strip() for p in spec.split(",") if p.strip()]
    if parts and all("=" in p for p in parts):
        out = {k.strip(): v.strip() for k, v in (p.split("=", 1) for p in parts)}
        wrong = sorted(set(out) - set(AGENT_STRATEGIES))
        missing = [k for k in AGENT_STRATEGIES if k not in out]
        if wrong or missing:
            what = (f"unknown label(s) {', '.join(wrong)}" if wrong
                    else f"missing {', '.join(missing)}")
            raise ValueError(f"--agents {spec!r}: {what}; give the four agents "
                             f"{', '.join(k + '=NAME' for k in AGENT_STRATEGIES)}")
        if any(not v for v in out.values()):
            raise ValueError(f"--agents {spec!r}: an agent without a policy name")
        return {k: out[k] for k in AGENT_STRATEGIES}
    if any("=" in p for p in parts):
        raise ValueError(f"--agents {spec!r}: give every agent as label=name, or none")
    if len(parts) != len(AGENT_STRATEGIES):
        raise ValueError(f"--agents {spec!r}: {len(parts)} names given; give four (the "
                         f"{'/'.join(AGENT_STRATEGIES)} agents, in that order) or label=name "
                         "pairs")
    return dict(zip(AGENT_STRATEGIES, parts, strict=True))


__all__ = ["AGENT_STRATEGIES", "DEFAULT_CONSENT", "N_BLOCKS", "PAIRING_TEXT", "PROTOCOLS",
           "ProtocolMode", "Trial", "TrialGame", "human_ai_trials", "human_human_trials",
           "parse_agents"]
