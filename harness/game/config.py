"""Game constants as one validated configuration object with the paper's defaults.

Every number here is the paper's: Table S1 (layout, hitboxes), Table S2 (kinematics),
Table S4 (rewards) and Supp. Note 1.2 (20 Hz, dt = 0.05 s). A scenario file
(``scenarios/game.yaml``) may override any of them; loading validates it.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from harness.types import Role


class RoleParams(BaseModel):
    """Kinematics and layout of one role (Tables S1, S2, S4)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    v_min: float = Field(0.0, description="minimum speed, m/s (Table S2)")
    v_max: float = Field(description="maximum speed, m/s (Table S2)")
    v0: float = Field(description="average initial speed, m/s (Table S2)")
    a_acc: float = Field(gt=0, description="acceleration magnitude, m/s^2 (Table S2)")
    a_dec: float = Field(gt=0, description="deceleration magnitude, m/s^2 (Table S2)")
    start: float = Field(description="average initial path coordinate, m (Table S1)")
    destination: float = Field(description="destination path coordinate, m (Table S1)")
    hitbox_w: float = Field(gt=0, description="hitbox extent along x, m (Table S1)")
    hitbox_h: float = Field(gt=0, description="hitbox extent along y, m (Table S1)")
    collision_penalty: float = Field(description="score on collision (Table S4)")
    svo_alpha: float = Field(gt=0, description="SVO scaling coefficient alpha (Methods 4.3, eq. 2)")

    @model_validator(mode="after")
    def _check(self) -> RoleParams:
        if not self.v_min <= self.v0 <= self.v_max:
            raise ValueError(f"v0={self.v0} outside [v_min={self.v_min}, v_max={self.v_max}]")
        if self.destination <= 0:
            raise ValueError("destination must lie beyond the conflict point (> 0)")
        return self


def _ped_default() -> RoleParams:
    # Table S1: start (-15, 0), destination (2.5, 0), hitbox 1.0 x 2.0 m.
    # Table S2: speed [0, 3], v0 1.5, a_acc 1.5, a_dec 3.0. Table S4: penalty -150.
    return RoleParams(v_min=0.0, v_max=3.0, v0=1.5, a_acc=1.5, a_dec=3.0, start=-15.0,
                      destination=2.5, hitbox_w=1.0, hitbox_h=2.0, collision_penalty=-150.0,
                      svo_alpha=2.0)


def _veh_default() -> RoleParams:
    # Table S1: start (0, -30), destination (0, 5), hitbox 2.0 x 4.0 m.
    # Table S2: speed [0, 6], v0 3.0, a_acc 3.0, a_dec 6.0. Table S4: penalty -100.
    return RoleParams(v_min=0.0, v_max=6.0, v0=3.0, a_acc=3.0, a_dec=6.0, start=-30.0,
                      destination=5.0, hitbox_w=2.0, hitbox_h=4.0, collision_penalty=-100.0,
                      svo_alpha=1.0)


class GameConfig(BaseModel):
    """All constants of the pedestrian-vehicle game.

    Attributes:
        dt: control and integration step, s (Supp. Note 1.2: 20 Hz).
        ped, veh: per-role parameters.
        r_ini: initial endowment (Table S4, 50).
        r_first: first-passage bonus (Table S4, 50).
        k: speed-change cost rate, points per second of acc/dec frames (Table S4, 50/3).
        c_max: speed-change cost cap (Table S4, 50).
        max_duration_s: safety cap on a game's length; a game reaching it ends as ``timeout``
            (the paper has no such case: people always crossed; see docs/decisions.md).
        svo_v_mean: default v_mean of eq. 2 (mean of alpha*v over a data set) used where no
            outcome-model metadata supplies one; alpha*v0 = 3.0 m/s for both roles.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    dt: float = Field(0.05, gt=0)
    ped: RoleParams = Field(default_factory=_ped_default)
    veh: RoleParams = Field(default_factory=_veh_default)
    r_ini: float = 50.0
    r_first: float = 50.0
    k: float = 50.0 / 3.0
    c_max: float = 50.0
    max_duration_s: float = Field(60.0, gt=0)
    svo_v_mean: float = 3.0

    def role(self, role: Role) -> RoleParams:
        """Parameters of ``role`` ("ped" or "veh")."""
        return self.ped if role == "ped" else self.veh

    @cached_property
    def collision_x(self) -> float:
        """Half-sum of the hitbox widths: |ped_x| below it means x-overlap (1.5 m)."""
        return (self.ped.hitbox_w + self.veh.hitbox_w) / 2.0

    @cached_property
    def collision_y(self) -> float:
        """Half-sum of the hitbox heights: |veh_y| below it means y-overlap (3.0 m)."""
        return (self.ped.hitbox_h + self.veh.hitbox_h) / 2.0

    @cached_property
    def max_frames(self) -> int:
        """Frames after which a game ends as ``timeout``."""
        return int(round(self.max_duration_s / self.dt))

    @cached_property
    def fps(self) -> int:
        """Frames per second (20)."""
        return int(round(1.0 / self.dt))


DEFAULT_CONFIG = GameConfig()


def load_game_config(path: str | Path | None = None) -> GameConfig:
    """Load a game configuration from a YAML file (any subset of fields), validated.

    Args:
        path: YAML file; ``None`` gives the paper's defaults.

    Raises:
        ValueError: naming the file and the offending field.
    """
    if path is None:
        return DEFAULT_CONFIG
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML: {exc}") from exc
    raw = raw.get("game", raw)
    try:
        return GameConfig.model_validate(raw)
    except ValidationError as exc:
        errs = "; ".join(
            f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()
        )
        raise ValueError(f"{path}: invalid game configuration: {errs}") from exc
