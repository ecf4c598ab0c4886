"""The project's whole vocabulary: small dataclasses and Protocols shared by every stage.

Nothing here imports a stage of the package, so every stage may import it.

Units: positions and distances in metres on each agent's 1-D path coordinate (the pedestrian's
``x``, the vehicle's ``y``; the conflict point is 0), speeds in m/s, times in seconds.
Roles are the strings ``"ped"`` and ``"veh"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

Role = Literal["ped", "veh"]
ROLES: tuple[Role, Role] = ("ped", "veh")

Outcome = Literal["ped_first", "veh_first", "collision", "timeout"]
#: Outcome classes of the outcome model (Supp. Note 6): index 0 = P, 1 = V, 2 = C.
OUTCOME_CLASSES: tuple[str, str, str] = ("ped_first", "veh_first", "collision")

#: Action classes of a decision (Supp. Note 4 / 5.3).
ActionClass = Literal["acc", "con", "dec"]
KeyframeKind = Literal["acc", "dec", "con"]


def other_role(role: Role) -> Role:
    """The opponent's role."""
    return "veh" if role == "ped" else "ped"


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
    """Accounting of one exchange with a provider."""

    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0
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
class DecisionRequest:
    """What an agent is asked at one decision point of the open loop."""

    keyframe_id: str
    decision_index: int  # 0..3 for +0, +0.5, +1.0, +1.5 s
    role: Role
    current_speed: float
    context: PromptContext


@dataclass(frozen=True, slots=True)
class Decision:
    """An agent's answer: a target speed (m/s) or ``None`` to hold the current speed."""

    target_speed: float | None
    raw_answer: str | None = None
    violation: str | None = None
    prompt_hash: str | None = None
    reasoning: str | None = None
    usage: Usage = field(default_factory=Usage)
    source: str | None = None


@runtime_checkable
class Agent(Protocol):
    """An agent turns a decision request into a target speed."""

    name: str

    async def decide(self, request: DecisionRequest) -> Decision:  # pragma: no cover - protocol
        ...


@dataclass(frozen=True, slots=True)
class DecisionRecord:
    """One decision of one agent at one keyframe, as logged by the open loop.

    ``human_class`` is the class (Acc/Con/Dec) of the recorded human's own decision at the same
    point, ``agent_class`` the agent's: the residual (target - current) over the role's v_max,
    |.| < 0.05 is ``con`` (Supp. Note 5.3; DESIGN.md).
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
    cost_usd: float = 0.0
    latency_s: float = 0.0
    retries: int = 0
    source: str | None = None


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
