"""The project's whole vocabulary: small dataclasses and Protocols shared by every stage.

Nothing here imports a stage of the package, so every stage may import it.

Units: positions and distances in metres on each agent's 1-D path coordinate (the pedestrian's
``x``, the vehicle's ``y``; the conflict point is 0), speeds in m/s, times in seconds.
Roles are the strings ``"ped"`` and ``"veh"``.
"""

from __future__ import annotations

from collections.abc import Awaitable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np

Role = Literal["ped", "veh"]
ROLES: tuple[Role, Role] = ("ped", "veh")

Outcome = Literal["ped_first", "veh_first", "collision", "timeout"]
#: Outcome classes of the outcome model (Supp. Note 6): index 0 = P, 1 = V, 2 = C.
OUTCOME_CLASSES: tuple[str, str, str] = ("ped_first", "veh_first", "collision")

#: Action classes of a decision (Supp. Note 4 / 5.3).
ActionClass = Literal["acc", "con", "dec"]
KeyframeKind = Literal["acc", "dec", "con"]


#: The roles' names in prose (prompts, screens): Supp. Note 3's "pedestrian" / "vehicle".
ROLE_NAMES: dict[str, str] = {"ped": "pedestrian", "veh": "vehicle"}


def role_name(is_veh: bool) -> Role:
    """The role of a slot from its ``role_is_veh`` flag: ``"veh"`` or ``"ped"``."""
    return "veh" if is_veh else "ped"


def other_role(role: Role) -> Role:
    """The opponent's role."""
    return role_name(role == "ped")


@dataclass(frozen=True, slots=True)
class SnapshotFrame:
    """One frame of the game-history snapshot of Supp. Note 3.2 (Fig. S5).

    ``ped_ttc`` / ``veh_ttc`` are the estimated times to the intersection, distance / speed
    clipped to [0, 10] s. The augmented fields (``svo_*`` in degrees, ``cum_entropy`` in
    bit·s) are ``None`` in a standard snapshot.
    """

    frame: int
    t: float
    ped_x: float
    ped_v: float
    ped_dist: float
    ped_ttc: float
    veh_y: float
    veh_v: float
    veh_dist: float
    veh_ttc: float
    svo_ped: float | None = None
    svo_veh: float | None = None
    cum_entropy: float | None = None
    svo_sum: float | None = None


@dataclass(frozen=True, slots=True)
class PromptContext:
    """Everything a prompt template may read at one decision (Supp. Note 3).

    Attributes:
        role: the role the agent plays.
        ped_x0, veh_y0, ped_v0, veh_v0: the game's initial conditions (m, m/s).
        frames: the snapshot, oldest first, at most 20 frames; the last is the current frame.
        opening_advantage: whether the agent's role has a clear initial advantage (HSN, Fig. S7).
        entropy_threshold: cumulative-entropy threshold rendered into HSN (5.27 in the paper).
    """

    role: Role
    ped_x0: float
    veh_y0: float
    ped_v0: float
    veh_v0: float
    frames: tuple[SnapshotFrame, ...]
    opening_advantage: bool
    entropy_threshold: float


@dataclass(frozen=True, slots=True)
class RenderedPrompt:
    """A prompt ready to send, with the identity of the template that made it."""

    template_id: str
    template_version: str
    template_hash: str  # sha256 of the template and all its partials
    messages: tuple[dict[str, str], ...]  # OpenAI-style chat messages


@dataclass(frozen=True, slots=True)
class ParsedAnswer:
    """A model answer parsed under the output protocol of Fig. S8.

    ``violation`` is ``None`` for a compliant bare number, else a named kind (e.g. ``"units"``,
    ``"prose"``, ``"multiple_numbers"``, ``"out_of_range"``, ``"empty"``, ``"refusal"``).
    ``target_speed`` is the value used by the simulation: extracted (and clamped) where
    unambiguous, else ``None`` meaning "hold the current speed".
    """

    raw: str
    target_speed: float | None
    violation: str | None


@dataclass(frozen=True, slots=True)
class Usage:
    """Accounting of one exchange with a provider.

    ``cost_usd`` is ``None`` when the model's price is unknown (in neither the registry's
    ``prices`` nor litellm's price map): unknown, not free (docs/decisions.md "Unknown prices").
    """

    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float | None = 0.0
    latency_s: float = 0.0
    retries: int = 0
    failed_cost_usd: float = 0.0


@dataclass(frozen=True, slots=True)
class Completion:
    """The answer of a model to one request, from the network, the cache or a cassette."""

    text: str
    reasoning: str | None
    usage: Usage
    source: Literal["live", "cache", "cassette"]
    request_key: str
    finish_reason: str | None = None  # "stop", "length" (cut off), "tool_calls"...; None if unknown
    tool_call: bool = False  # the model answered with a tool / function call


@dataclass(frozen=True, slots=True)
class Decision:
    """One answer of a target-speed policy at one decision point (an LLM's, typically).

    ``target_speed`` is the decision in m/s, or ``None`` to hold the current speed; the rest is
    what the decision log keeps of the exchange.
    """

    target_speed: float | None
    raw_answer: str | None = None
    violation: str | None = None
    prompt_hash: str | None = None
    reasoning: str | None = None
    usage: Usage = field(default_factory=Usage)
    source: str | None = None
    error: str | None = None  # a failed call's message (violation "provider_error"), no secret


# --- Policies: every agent (Methods 4.2, 4.4) -----------------------------------------------

#: What a policy returns at its decision points: per-frame actions (ACC 1 / HOLD 0 / DEC -1) or
#: target speeds (m/s) that the episode loop tracks frame by frame.
PolicyOutput = Literal["action", "target"]


@dataclass(frozen=True)
class Seats:
    """The (game, role) slots a policy plays in one batch of games, one row per slot.

    Attributes:
        game: (k,) index of each slot's game in the batch.
        role_is_veh: (k,) True where the slot is the vehicle.
        initial: (k, 4) the games' initial conditions ``ped_x0, veh_y0, ped_v0, veh_v0``
            (m, m/s).
        start_frame: (k,) frame index play starts from (0 = the game's start; the keyframe in
            the open loop).
        game_id: (k,) the games' ids.
        meta: per-slot extras, each a (k,) array (``keyframe_id`` in the open loop, the
            data-set row ``dataset_row`` where games come from a recording, ...).
        seed: seed for stochastic policies (set once by the caller).
    """

    game: np.ndarray
    role_is_veh: np.ndarray
    initial: np.ndarray
    start_frame: np.ndarray
    game_id: np.ndarray
    meta: Mapping[str, np.ndarray] = field(default_factory=dict)
    seed: int = 0

    def __len__(self) -> int:
        return int(self.game.shape[0])

    @property
    def roles(self) -> list[Role]:
        """Role names per slot."""
        return [role_name(v) for v in self.role_is_veh.tolist()]


class Observation(Protocol):
    """What a player may see at one frame, for each of its k slots (Supp. Notes 3.2, 5.1).

    Attributes:
        frame: (k,) current frame index in each game.
        step: frames since play started (0 at the start frame); the same for every slot.
        running: (k,) whether each game is still running (a finished game's slot may answer
            anything: it is only recorded as the terminal frame's unapplied action).
        state: (k, 4) current ``ped_x, ped_v, veh_y, veh_v`` (m, m/s).
        window: (k, 20, 4) the states of the last 20 frames, oldest first, ending at the
            current one; before frame 19 of a game it is left-padded with the game's first
            available frame.
        n_frames: (k,) how many of the window's frames are real (``min(frame + 1, 20)`` in a
            game played from its start).
        probs: (k, 20, 3) outcome-model probabilities (P, V, C; temperature applied) of the
            window's frames, or ``None`` when the episode has no outcome model.
        cum_entropy: (k, 20) cumulative game entropy (bit·s) of the window's frames, or
            ``None`` likewise.
        current_speed: (k,) the slot's own speed, m/s.
    """

    frame: np.ndarray
    step: int
    running: np.ndarray
    state: np.ndarray
    window: np.ndarray
    n_frames: np.ndarray
    probs: np.ndarray | None
    cum_entropy: np.ndarray | None
    current_speed: np.ndarray


@dataclass(frozen=True)
class Choice:
    """A player's answer for its k slots at one decision point.

    Attributes:
        values: (k,) int action codes (output ``"action"``) or float target speeds in m/s
            (output ``"target"``; NaN = hold the current speed).
        decisions: optional per-slot details for the decision log (``None`` where a slot was
            not asked, e.g. its game has ended).
    """

    values: np.ndarray
    decisions: Sequence[Decision | None] | None = None


@runtime_checkable
class Player(Protocol):
    """A policy playing its slots of one batch of games; it may keep per-game state."""

    def act(self, obs: Observation) -> Choice | Awaitable[Choice]:  # pragma: no cover
        """Answer at a decision point (synchronously, or as an awaitable for remote models)."""
        ...


@runtime_checkable
class Policy(Protocol):
    """An agent: turns what a player sees into actions or target speeds (Methods 4.2, 4.4).

    Attributes:
        name: the registry name (``hold``, ``robot-neutral``, ``llm:<model>/<strategy>``, ...).
        output: ``"action"`` (per-frame accelerate / hold / decelerate) or ``"target"``
            (target speeds tracked by the episode loop).
        interval: frames between decisions (1 = every frame; 10 = every 0.5 s).
        needs_outcomes: whether observations must carry outcome-model probabilities and
            cumulative entropy (the HSN snapshot, Fig. S5).
    """

    name: str
    output: PolicyOutput
    interval: int
    needs_outcomes: bool

    def start(self, seats: Seats) -> Player:  # pragma: no cover - protocol
        """A fresh player for these slots (per-game state starts empty)."""
        ...


@dataclass(frozen=True, slots=True)
class DecisionRecord:
    """One decision of one agent at one keyframe, as logged by the open loop.

    ``human_class`` is the class (Acc/Con/Dec) of the recorded human's own decision at the same
    point, ``agent_class`` the agent's: the residual (target - current) over the role's v_max,
    |.| < 0.05 is ``con`` (Supp. Note 5.3; docs/decisions.md "Agent decision class").
    ``cost_usd`` is ``None`` when the model's price is unknown.
    """

    agent: str
    keyframe_id: str
    decision_index: int
    role: Role
    current_speed: float
    target_speed: float | None
    human_class: ActionClass
    agent_class: ActionClass
    violation: str | None = None
    raw_answer: str | None = None
    prompt_hash: str | None = None
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float | None = 0.0
    latency_s: float = 0.0
    retries: int = 0
    source: str | None = None
    error: str | None = None  # a failed call's message (violation "provider_error")
    chunk: str | None = None  # the run-directory chunk that wrote it (harness.openloop.rundir)


@dataclass(frozen=True, slots=True)
class KeyframeResult:
    """The score of one agent on one keyframe (Methods 4.2).

    ``collision_probability`` is p̄C, the mean over the 40 frames after the keyframe of the
    temperature-scaled p_C; ``first_passage_probability`` is p̄F, the mean of p_P when the agent
    plays the pedestrian and of p_V when it plays the vehicle.

    ``agent`` names the condition: ``"<model>/<strategy>"`` for an LLM, or a reference agent
    (``"human"``, ``"hold"``, ``"robot-aggressive"``, ``"robot-neutral"``, ``"robot-yielding"``).
    """

    agent: str
    model: str | None
    strategy: str | None
    keyframe_id: str
    game_id: str
    frame: int
    role: Role
    kind: KeyframeKind
    collision_probability: float
    first_passage_probability: float
    outcome: str | None = None  # realised outcome if the simulated game ended inside the window
    failed_decisions: int = 0  # decisions lost to provider errors (the agent held its speed)
    chunk: str | None = None  # the run-directory chunk that wrote it (harness.openloop.rundir)
