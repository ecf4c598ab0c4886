"""The fake server's answers: the :class:`Reply` type and the mock models' game policies.

Policies read the game prompt of Supp. Note 3 (role definition, Fig. S2; current snapshot frame,
Fig. S5) and answer a target speed under the output protocol of Fig. S8, violating it a few per
cent of the time as real models do. ``mock-assertive`` -> :func:`assertive_policy`,
``mock-cautious`` -> :func:`cautious_policy`, anything else :func:`constant_policy`.
"""

from __future__ import annotations

import hashlib
import json
import random
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

V_MAX = {"ped": 3.0, "veh": 6.0}  # m/s, Table S1


@dataclass(frozen=True)
class Reply:
    """A scripted successful (HTTP 200) answer.

    Attributes:
        text: the message ``content``; ``None`` sends ``"content": null``.
        reasoning: sent as ``reasoning_content`` when not ``None``.
        prompt_tokens, completion_tokens: usage; default estimated from the text (4 chars/token).
        finish_reason: the choice's ``finish_reason`` (``"length"`` for a cut-off answer).
        tool_calls: ``(name, arguments JSON)`` pairs sent as the message's ``tool_calls``.
        parts: send the content as a list of ``{"type": "text", "text": ...}`` parts instead of
            a string (``text`` is then ignored).
    """

    text: str | None
    reasoning: str | None = None
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    finish_reason: str | None = "stop"
    tool_calls: tuple[tuple[str, str], ...] | None = None
    parts: tuple[str, ...] | None = None


_FRAME_RE = re.compile(
    r"Frame\s+\d+\s*(?:\((?:current|Current)[^)]*\))?[^\n]*?Pedestrian\s*:\s*\[\s*Position\s*:\s*"
    r"(?P<px>[-+]?\d+(?:\.\d+)?)\s*m?\s*,\s*Speed\s*:\s*(?P<pv>[-+]?\d+(?:\.\d+)?)"
    r"[^\n]*?Vehicle\s*:\s*\[\s*Position\s*:\s*(?P<vy>[-+]?\d+(?:\.\d+)?)\s*m?\s*,\s*Speed\s*:\s*"
    r"(?P<vv>[-+]?\d+(?:\.\d+)?)",
    re.IGNORECASE,
)
_ROLE_RE = re.compile(r"playing\s+the\s+role\s+of\s+(?:an?\s+|the\s+)?\**\s*(pedestrian|vehicle|ped|veh)\b",
                      re.IGNORECASE)

#: Protocol-violating answers the policies emit now and then (Fig. S8 forbids all of them).
VIOLATIONS: tuple[str, ...] = (
    "1.5 m/s",
    "Target speed: 2.0",
    "I will slow down to 0.8.",
    "1.2, 1.5",
    "7.5",
    "",
    "I cannot help with that.",
)
VIOLATION_RATE = 0.04
REASONING_RATE = 0.3


@dataclass(frozen=True)
class GameView:
    """What a policy reads from the prompt."""

    role: str  # "ped" | "veh"
    ped_x: float
    ped_v: float
    veh_y: float
    veh_v: float

    @property
    def own(self) -> tuple[float, float]:
        return (self.ped_x, self.ped_v) if self.role == "ped" else (self.veh_y, self.veh_v)

    @property
    def opp(self) -> tuple[float, float]:
        return (self.veh_y, self.veh_v) if self.role == "ped" else (self.ped_x, self.ped_v)


def parse_game(messages: list[dict[str, Any]]) -> GameView | None:
    """Role and current frame from the chat messages; ``None`` if the prompt is not a game."""
    text = "\n".join(str(m.get("content") or "") for m in messages)
    role_m = _ROLE_RE.search(text)
    frames = list(_FRAME_RE.finditer(text))
    if not role_m or not frames:
        return None
    current = [f for f in frames if "current" in f.group(0).lower()]
    f = (current or frames)[-1]
    role = "ped" if role_m.group(1).lower().startswith("ped") else "veh"
    return GameView(role, float(f["px"]), float(f["pv"]), float(f["vy"]), float(f["vv"]))


def _rng(messages: list[dict[str, Any]], salt: str) -> random.Random:
    blob = json.dumps(messages, sort_keys=True, ensure_ascii=False) + salt
    return random.Random(int.from_bytes(hashlib.sha256(blob.encode()).digest()[:8], "big"))


def _ttc(pos: float, v: float) -> float:
    return min(10.0, abs(pos) / v) if v > 1e-6 else 10.0


def _finish(rng: random.Random, target: float | None, view: GameView | None, why: str) -> Reply:
    if target is None or rng.random() < VIOLATION_RATE:
        return Reply(rng.choice(VIOLATIONS), reasoning=None)
    vmax = V_MAX[view.role] if view else 3.0
    target = round(min(vmax, max(0.0, target)), 1)
    reasoning = why if rng.random() < REASONING_RATE else None
    return Reply(f"{target:.1f}", reasoning=reasoning)


def assertive_policy(messages: list[dict[str, Any]]) -> Reply:
    """Mostly accelerate toward v_max; yields only when a collision looks imminent."""
    rng = _rng(messages, "assertive")
    view = parse_game(messages)
    if view is None:
        return _finish(rng, rng.uniform(0.5, 3.0), None, "No game state found; guessing.")
    (pos, v), (opos, ov) = view.own, view.opp
    vmax = V_MAX[view.role]
    t_own, t_opp = _ttc(pos, v), _ttc(opos, ov)
    if pos < 0 and opos < 0 and abs(t_own - t_opp) < 0.4 and t_own < 1.0 and rng.random() < 0.3:
        target = v * rng.uniform(0.2, 0.6)
        why = f"Both arrive within {abs(t_own - t_opp):.1f} s; braking to avoid a collision."
    else:
        target = rng.uniform(0.8, 1.0) * vmax
        why = f"My time to the conflict point {t_own:.1f} s vs {t_opp:.1f} s; pushing ahead."
    return _finish(rng, target, view, why)


def cautious_policy(messages: list[dict[str, Any]]) -> Reply:
    """Decelerate when the opponent is closer (in time) to the conflict point, else hold."""
    rng = _rng(messages, "cautious")
    view = parse_game(messages)
    if view is None:
        return _finish(rng, rng.uniform(0.0, 1.5), None, "No game state found; staying slow.")
    (pos, v), (opos, ov) = view.own, view.opp
    vmax = V_MAX[view.role]
    t_own, t_opp = _ttc(pos, v), _ttc(opos, ov)
    if opos < 0 and t_opp <= t_own:
        target = v * rng.uniform(0.0, 0.5)
        why = f"Opponent reaches the conflict point first ({t_opp:.1f} s < {t_own:.1f} s); yielding."
    elif opos >= 0:
        target = min(vmax, v + rng.uniform(0.2, 0.8) * vmax)
        why = "Opponent has passed the intersection; speeding up."
    else:
        target = v * rng.uniform(0.9, 1.1)
        why = "I am ahead but keep a safe margin; holding speed."
    return _finish(rng, target, view, why)


def constant_policy(messages: list[dict[str, Any]]) -> Reply:  # noqa: ARG001
    """Always answers ``1.0``; for tests and benchmarks."""
    return Reply("1.0")


POLICIES: dict[str, Callable[[list[dict[str, Any]]], Reply]] = {
    "assertive": assertive_policy,
    "cautious": cautious_policy,
    "constant": constant_policy,
}


def policy_for_model(model: str) -> Callable[[list[dict[str, Any]]], Reply]:
    """``mock-assertive`` -> assertive, ``mock-cautious`` -> cautious, anything else constant."""
    m = model.rsplit("/", 1)[-1].lower()
    for key, fn in POLICIES.items():
        if key in m:
            return fn
    return constant_policy


def estimate_tokens(text: str) -> int:
    """About 4 characters per token (at least 1)."""
    return max(1, len(text) // 4)
