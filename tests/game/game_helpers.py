"""A plain-Python single-game oracle of the game rules (Supp. Note 1.2), for the tests only.

It re-states the rules of :mod:`harness.game.sim` in scalar floats, written independently of
the numpy implementation, so that the property tests can compare the two frame by frame.
"""

from __future__ import annotations

from harness.game import DEFAULT_CONFIG, GameConfig
from harness.game.scoring import OUTCOME_NAMES, role_scores
from harness.game.sim import ACC, DEC, EDGE_TOL, HOLD


def _advance(p: float, v: float, action: int, lo: float, hi: float, a_acc: float, a_dec: float,
             dt: float) -> tuple[float, float]:
    if action == ACC:
        v = min(v + a_acc * dt, hi)
    elif action == DEC:
        v = max(v - a_dec * dt, lo)
    return p + v * dt, v


class Game:
    """One game stepped frame by frame.

    Attributes:
        frame: index of the current frame (0 = initial state).
        ped_x, ped_v, veh_y, veh_v: current state (m, m/s).
        outcome: ``None`` while running, else a name of ``OUTCOME_NAMES``.
        history: per frame ``(ped_x, ped_v, veh_y, veh_v)``; ``actions`` per applied frame.
    """

    def __init__(self, ped_x0: float, veh_y0: float, ped_v0: float, veh_v0: float,
                 config: GameConfig = DEFAULT_CONFIG) -> None:
        self.config = config
        self.frame = 0
        self.ped_x, self.veh_y = float(ped_x0), float(veh_y0)
        self.ped_v, self.veh_v = float(ped_v0), float(veh_v0)
        self.outcome: str | None = None
        self.ped_change_frames = 0
        self.veh_change_frames = 0
        self.history: list[tuple[float, float, float, float]] = [
            (self.ped_x, self.ped_v, self.veh_y, self.veh_v)
        ]
        self.actions: list[tuple[int, int]] = []

    @property
    def done(self) -> bool:
        """Whether the game has ended."""
        return self.outcome is not None

    @property
    def t(self) -> float:
        """Game time of the current frame, s."""
        return self.frame * self.config.dt

    def step(self, ped_action: int, veh_action: int) -> str | None:
        """Apply one frame of actions; return the outcome if the game ended, else ``None``."""
        if self.outcome is not None:
            raise RuntimeError("step() on a finished game")
        c, ped, veh = self.config, self.config.ped, self.config.veh
        self.ped_change_frames += ped_action != HOLD
        self.veh_change_frames += veh_action != HOLD
        px, py = self.ped_x, self.veh_y
        self.ped_x, self.ped_v = _advance(px, self.ped_v, ped_action, ped.v_min, ped.v_max,
                                          ped.a_acc, ped.a_dec, c.dt)
        self.veh_y, self.veh_v = _advance(py, self.veh_v, veh_action, veh.v_min, veh.v_max,
                                          veh.a_acc, veh.a_dec, c.dt)
        self.frame += 1
        self.actions.append((ped_action, veh_action))
        self.history.append((self.ped_x, self.ped_v, self.veh_y, self.veh_v))
        if (abs(self.ped_x) < c.collision_x - EDGE_TOL
                and abs(self.veh_y) < c.collision_y - EDGE_TOL):
            self.outcome = "collision"
        else:
            ped_in = self.ped_x >= ped.destination - EDGE_TOL
            veh_in = self.veh_y >= veh.destination - EDGE_TOL
            if ped_in and veh_in:
                tp = (ped.destination - px) / self.ped_v
                tv = (veh.destination - py) / self.veh_v
                self.outcome = "ped_first" if tp <= tv + EDGE_TOL else "veh_first"
            elif ped_in:
                self.outcome = "ped_first"
            elif veh_in:
                self.outcome = "veh_first"
            elif self.frame >= c.max_frames:
                self.outcome = "timeout"
        return self.outcome

    def scores(self) -> tuple[float, float]:
        """(ped_score, veh_score) of the finished game (eq. S1)."""
        if self.outcome is None:
            raise RuntimeError("scores() on a running game")
        code = OUTCOME_NAMES.index(self.outcome)
        p, v = role_scores(code, self.ped_change_frames, self.veh_change_frames, self.config)
        return float(p), float(v)
