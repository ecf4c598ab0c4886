"""Building a :class:`~harness.types.PromptContext` outside the data stage (Supp. Note 3).

Two sources: a JSON file (``harness templates render ID --context FILE.json``) and a synthetic
sample used by template validation and ``harness templates show``. The data / norms stages build
real contexts from recorded games; this module only covers the file and sample cases.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from harness.game import DEFAULT_CONFIG, ttc
from harness.norms.entropy import PAPER_ENTROPY_THRESHOLD
from harness.norms.features import TTC_CAP
from harness.types import ROLES, PromptContext, Role, SnapshotFrame

_FRAME_FIELDS = {f.name for f in dataclasses.fields(SnapshotFrame)}
_FRAME_REQUIRED = {"t", "ped_x", "ped_v", "veh_y", "veh_v"}
_CONTEXT_FIELDS = {f.name for f in dataclasses.fields(PromptContext)}


def time_to_intersection(distance: float, speed: float) -> float:
    """Estimated time to the intersection, distance / speed capped at ``TTC_CAP`` = 10 s (Fig. S3)."""
    return float(ttc(distance, speed, TTC_CAP))


def _frame_from_dict(data: Mapping[str, Any], index: int, source: str) -> SnapshotFrame:
    where = f"{source}: frames[{index}]"
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected an object, got {type(data).__name__}")
    unknown = set(data) - _FRAME_FIELDS
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}; allowed: {sorted(_FRAME_FIELDS)}")
    missing = _FRAME_REQUIRED - set(data)
    if missing:
        raise ValueError(f"{where}: missing field(s) {sorted(missing)}")
    values: dict[str, Any] = {}
    for key, value in data.items():
        if value is None:
            values[key] = None
            continue
        try:
            values[key] = int(value) if key == "frame" else float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{where}.{key}: expected a number, got {value!r}") from None
    values.setdefault("frame", index)
    values.setdefault("ped_dist", abs(values["ped_x"]))
    values.setdefault("veh_dist", abs(values["veh_y"]))
    values.setdefault("ped_ttc", time_to_intersection(values["ped_dist"], values["ped_v"]))
    values.setdefault("veh_ttc", time_to_intersection(values["veh_dist"], values["veh_v"]))
    return SnapshotFrame(**values)


def context_from_dict(
    data: Mapping[str, Any], *, role: Role | None = None, source: str = "<context>"
) -> PromptContext:
    """Build a PromptContext from a JSON-like mapping (Supp. Note 3).

    Keys are PromptContext's field names; ``frames`` is a list of SnapshotFrame objects
    (``ped_dist`` / ``veh_dist`` default to |position|, ``ped_ttc`` / ``veh_ttc`` to
    distance / speed capped at 10 s, augmented fields to null). ``entropy_threshold`` defaults
    to the paper's 5.27.

    Args:
        data: the mapping.
        role: overrides ``data["role"]`` when given.
        source: file name used in error messages.

    Raises:
        ValueError: naming the file and the offending field.
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"{source}: expected a JSON object at the top level")
    unknown = set(data) - _CONTEXT_FIELDS
    if unknown:
        raise ValueError(f"{source}: unknown field(s) {sorted(unknown)}; allowed: {sorted(_CONTEXT_FIELDS)}")
    the_role = role if role is not None else data.get("role")
    if the_role not in ROLES:
        raise ValueError(f"{source}: role must be one of {ROLES}, got {the_role!r}")
    for key in ("ped_x0", "veh_y0", "ped_v0", "veh_v0", "opening_advantage", "frames"):
        if key not in data:
            raise ValueError(f"{source}: missing field {key!r}")
    frames = data["frames"]
    if not isinstance(frames, list) or not frames:
        raise ValueError(f"{source}: frames must be a non-empty list")
    if not isinstance(data["opening_advantage"], bool):
        raise ValueError(f"{source}: opening_advantage must be true or false")
    numbers = {}
    for key in ("ped_x0", "veh_y0", "ped_v0", "veh_v0", "entropy_threshold"):
        value = data.get(key, PAPER_ENTROPY_THRESHOLD if key == "entropy_threshold" else None)
        try:
            numbers[key] = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{source}: {key} must be a number, got {value!r}") from None
    return PromptContext(
        role=the_role,
        frames=tuple(_frame_from_dict(f, i, source) for i, f in enumerate(frames)),
        opening_advantage=data["opening_advantage"],
        **numbers,
    )


def load_context(path: str | Path, *, role: Role | None = None) -> PromptContext:
    """Read a PromptContext from a JSON file (see :func:`context_from_dict`)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}:{exc.lineno}: invalid JSON: {exc.msg}") from None
    return context_from_dict(data, role=role, source=str(path))


def context_to_dict(context: PromptContext) -> dict[str, Any]:
    """The JSON-ready mapping of a PromptContext (inverse of :func:`context_from_dict`)."""
    out = dataclasses.asdict(context)
    out["frames"] = [dataclasses.asdict(f) for f in context.frames]
    return out


def sample_context(
    role: Role = "ped",
    *,
    n_frames: int = 20,
    opening_advantage: bool = True,
    entropy_threshold: float = PAPER_ENTROPY_THRESHOLD,
    augmented: bool = True,
) -> PromptContext:
    """A synthetic, self-consistent context for validation and previews (20 Hz frames).

    The pedestrian starts at -15 m with 1.5 m/s, the vehicle at -30 m with 3.0 m/s (Tables S1,
    S2 defaults: ``harness.game.DEFAULT_CONFIG``); the vehicle accelerates every fourth frame.
    Augmented fields (SVO in degrees, cumulative entropy in bit·s, SVO sum) are filled when
    ``augmented``.
    """
    cfg = DEFAULT_CONFIG
    dt, ped, veh = cfg.dt, cfg.ped, cfg.veh
    ped_x, veh_y, ped_v, veh_v = ped.start, veh.start, ped.v0, veh.v0
    frames = []
    for i in range(n_frames):
        t = i * dt
        if i:
            veh_v = min(veh_v + veh.a_acc * dt, veh.v_max) if i % 4 == 0 else veh_v
            ped_x += ped_v * dt
            veh_y += veh_v * dt
        svo_ped = 45.0 + 0.5 * i if augmented else None
        svo_veh = 40.0 - 0.75 * i if augmented else None
        frames.append(
            SnapshotFrame(
                frame=i,
                t=t,
                ped_x=ped_x,
                ped_v=ped_v,
                ped_dist=abs(ped_x),
                ped_ttc=time_to_intersection(abs(ped_x), ped_v),
                veh_y=veh_y,
                veh_v=veh_v,
                veh_dist=abs(veh_y),
                veh_ttc=time_to_intersection(abs(veh_y), veh_v),
                svo_ped=svo_ped,
                svo_veh=svo_veh,
                cum_entropy=(1.2 * t + 0.1 * math.sin(t)) if augmented else None,
                svo_sum=(svo_ped + svo_veh) if augmented else None,
            )
        )
    return PromptContext(
        role=role,
        ped_x0=ped.start,
        veh_y0=veh.start,
        ped_v0=ped.v0,
        veh_v0=veh.v0,
        frames=tuple(frames),
        opening_advantage=opening_advantage,
        entropy_threshold=entropy_threshold,
    )
