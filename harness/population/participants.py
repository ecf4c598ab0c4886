"""Simulated human participants: latent traits and a vectorised behavioural model.

The model (docs/population.md) is simple and explainable. Every participant plays with
discrete + / - / hold inputs at 20 Hz; what it does in a frame follows from four steps.

1. **Perception.** A participant sees both agents as they were ``delay`` frames ago (its own
   speed it feels without delay). It predicts each agent's passage through the conflict area
   at constant speed (entry / centre / exit times) and also judges each agent's *potential*
   time to the conflict point, a blend of the constant-speed time (weight ``w_now``) and the
   time under full acceleration. The opponent's times carry multiplicative log-normal noise
   (``noise``), redrawn every frame.
2. **Decision variable.** ``D = advantage_sensitivity * lead + offset`` (seconds), where
   ``lead`` is the opponent's potential time minus the own one, and ``offset`` is the
   participant's ``assertiveness`` plus ``advantage_gain * A0`` (``A0``: the potential lead
   given by the initial condition, kept in mind all game) plus a per-game mood (s.d.
   ``game_noise``) minus the penalty shift (``+penalty_sensitivity`` for a pedestrian,
   ``-penalty_sensitivity / 2`` for a vehicle: the asymmetric collision penalty), plus
   ``impatience`` x time spent waiting.
   Inside a predicted conflict the constant-speed lead is blended in (weight ``w_conflict``),
   so an opponent who slows down is seen to give way.
3. **Intention** (go / cruise / yield). At frame 0 a participant goes when
   ``advantage_sensitivity * A0 + offset > open_threshold`` and otherwise cruises. Then, at
   decision moments every ``decision_period`` frames: if a conflict is predicted (the two constant-speed windows,
   widened by ``yield_margin_s``, overlap and one agent would enter within ``horizon_s``) it
   goes when ``D > conflict_threshold`` and yields otherwise; with no conflict a player who is
   ahead goes when ``D > go_threshold``, a goer clearly behind (``D < -hyst``) cruises, and a
   yielder whose conflict has gone cruises. A goer whose own time to the conflict point is
   below ``commit_s`` is committed and no longer yields. A participant waiting (not going,
   below 30 % of its top speed, opponent slow too) for longer than ``patience_s`` goes for
   good: this breaks deadlocks.
4. **Key presses.** Desired speed: go -> ``v_max``; cruise -> the current speed; yield -> the
   speed that brings it to the conflict area ``yield_margin_s`` after the opponent will have
   left it (never faster than now). The participant tracks it in bursts: a press lasts about
   ``press_frames`` frames (ending early when the desired speed is reached or flips), then it
   holds for about ``gap_frames`` frames before the next press; a speed error below
   ``deadband`` x ``v_max`` is tolerated.

Everything is vectorised over the ``(2, N)`` player slots of N games (slot 0 the pedestrian,
slot 1 the vehicle): one Python loop over frames, numpy over games.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from harness.game import DEFAULT_CONFIG, HOLD, GameConfig
from harness.population.robot import time_to_point_full_acc
from harness.types import Choice

TRAIT_NAMES: tuple[str, ...] = (
    "assertiveness", "advantage_sensitivity", "advantage_gain", "penalty_sensitivity",
    "delay", "noise", "decision_period", "commit_s", "press_frames", "gap_frames",
    "deadband", "yield_margin_s", "open_threshold", "impatience", "patience_s",
)


@dataclass(frozen=True)
class TraitDistribution:
    """Population distribution of the latent traits (fitted: docs/population.md).

    Per-participant traits are ``(mean, sd)`` of a normal distribution, except ``delay``,
    ``decision_period``, ``press_frames``, ``gap_frames`` and ``patience_s``: ``(median,
    log-s.d.)`` of a log-normal one; every trait is clipped to its range after drawing
    (``_RANGES``). The scalar fields are population constants.

    Attributes:
        assertiveness: go/yield threshold shift, s of perceived lead.
        advantage_sensitivity: weight of the perceived lead (dimensionless).
        advantage_gain: weight of the initial-condition advantage A0, kept in D all game.
        penalty_sensitivity: pedestrians' extra caution from the -150 penalty, s.
        delay: reaction delay, frames (log-normal median, log-s.d.).
        noise: log-s.d. of the perceived opponent time to the conflict point.
        decision_period: frames between re-evaluations of the intention (log-normal).
        commit_s: own time to the conflict point below which a going player keeps going, s.
        press_frames: typical key-press length, frames (log-normal).
        gap_frames: typical hold between presses, frames (log-normal).
        deadband: tolerated speed error, fraction of v_max.
        yield_margin_s: safety margin of a yielding player behind the opponent, s.
        open_threshold: D0 above which a player accelerates at the start.
        impatience: growth of D while slow and not going, s per s.
        patience_s: time slow and not going after which the player goes for good (log-normal
            median, log-s.d.), s: breaks deadlocks.
        w_now: population weight of the current-speed time in the perceived times.
        hyst: with no conflict predicted, a going player cruises when D < -hyst, s.
        decision_noise: s.d. of a per-decision noise added to D, s.
        game_noise: s.d. of a per-game, per-player bias added to D, s.
        conflict_threshold: when a conflict is predicted, a player goes if D exceeds it, else
            yields, s.
        go_threshold: with no conflict predicted, a player who is ahead goes when D exceeds it.
        w_conflict: weight of the current-speed lead in a predicted conflict.
        horizon_s: a conflict is considered only when an agent would enter the conflict area
            within this time, s.
    """

    assertiveness: tuple[float, float] = (0.3, 1.0)
    advantage_sensitivity: tuple[float, float] = (0.7, 0.3)
    advantage_gain: tuple[float, float] = (0.3, 0.2)
    penalty_sensitivity: tuple[float, float] = (0.4, 0.3)
    delay: tuple[float, float] = (6.0, 0.3)
    noise: tuple[float, float] = (0.2, 0.08)
    decision_period: tuple[float, float] = (6.0, 0.3)
    commit_s: tuple[float, float] = (0.6, 0.3)
    press_frames: tuple[float, float] = (20.0, 0.5)
    gap_frames: tuple[float, float] = (3.0, 0.4)
    deadband: tuple[float, float] = (0.03, 0.01)
    yield_margin_s: tuple[float, float] = (0.6, 0.3)
    open_threshold: tuple[float, float] = (-3.0, 0.8)
    impatience: tuple[float, float] = (0.3, 0.2)
    patience_s: tuple[float, float] = (0.8, 0.5)
    w_now: float = 0.15
    hyst: float = 1.5
    decision_noise: float = 0.3
    game_noise: float = 1.0
    conflict_threshold: float = 0.9
    horizon_s: float = 3.0
    w_conflict: float = 0.8
    go_threshold: float = -0.3

    def replace(self, **kw) -> TraitDistribution:
        """A copy with some fields changed."""
        d = asdict(self)
        d.update(kw)
        return TraitDistribution(**d)


DEFAULT_TRAITS = TraitDistribution()

_LOGNORMAL = {"delay", "decision_period", "press_frames", "gap_frames", "patience_s"}
_RANGES: dict[str, tuple[float, float]] = {
    "assertiveness": (-3.0, 3.0), "advantage_sensitivity": (0.2, 2.5),
    "advantage_gain": (0.0, 2.0), "penalty_sensitivity": (-0.5, 2.0), "delay": (2, 14),
    "noise": (0.02, 0.5), "decision_period": (3, 25), "commit_s": (0.4, 2.5),
    "press_frames": (2, 40), "gap_frames": (1, 20), "deadband": (0.02, 0.2),
    "yield_margin_s": (0.0, 2.0), "open_threshold": (-4.0, 3.0), "impatience": (0.0, 3.0),
    "patience_s": (0.3, 6.0),
}


@dataclass(frozen=True)
class Traits:
    """Latent traits of P participants, each an (P,) array (see :class:`TraitDistribution`)."""

    assertiveness: np.ndarray
    advantage_sensitivity: np.ndarray
    advantage_gain: np.ndarray
    penalty_sensitivity: np.ndarray
    delay: np.ndarray
    noise: np.ndarray
    decision_period: np.ndarray
    commit_s: np.ndarray
    press_frames: np.ndarray
    gap_frames: np.ndarray
    deadband: np.ndarray
    yield_margin_s: np.ndarray
    open_threshold: np.ndarray
    impatience: np.ndarray
    patience_s: np.ndarray

    def __len__(self) -> int:
        return int(self.assertiveness.shape[0])

    def take(self, idx) -> Traits:
        """Traits of the participants ``idx`` (any index array shape)."""
        return Traits(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    def as_dict(self) -> dict[str, np.ndarray]:
        """Trait name -> (P,) array."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def draw_traits(rng: np.random.Generator, n: int,
                dist: TraitDistribution = DEFAULT_TRAITS) -> Traits:
    """Draw the traits of ``n`` participants from the population distribution."""
    out = {}
    for name in TRAIT_NAMES:
        m, s = getattr(dist, name)
        z = rng.standard_normal(n)
        v = m * np.exp(s * z) if name in _LOGNORMAL else m + s * z
        lo, hi = _RANGES[name]
        v = np.clip(v, lo, hi)
        if name in ("delay", "decision_period"):
            v = np.round(v).astype(np.int64)
        out[name] = v
    return Traits(**out)


class HumanProxyPlayers:
    """Simulated participants in the (2, N) player slots of N games, stepped frame by frame.

    Args:
        traits_ped, traits_veh: traits of the player in each game's pedestrian / vehicle slot
            ((N,) arrays; a slot held by the robot may carry any traits, its actions are
            overridden by the caller).
        ped_x0, veh_y0, ped_v0, veh_v0: (N,) initial states.
        rng: the generator for per-game and per-frame noise.
        dist: the population distribution (for ``w_now``, ``hyst``, ``decision_noise``).
    """

    def __init__(self, traits_ped: Traits, traits_veh: Traits, ped_x0, veh_y0, ped_v0, veh_v0,
                 rng: np.random.Generator, dist: TraitDistribution = DEFAULT_TRAITS,
                 config: GameConfig = DEFAULT_CONFIG):
        self.config = config
        self.dist = dist
        self.rng = rng
        n = len(traits_ped)
        self.n = n
        tr = {name: np.stack([getattr(traits_ped, name), getattr(traits_veh, name)]).astype(float)
              for name in TRAIT_NAMES}
        self.tr = tr
        pp, vp = config.ped, config.veh
        col = lambda a, b: np.array([a, b], float)[:, None]  # noqa: E731
        self.v_max = col(pp.v_max, vp.v_max)
        self.v_min = col(pp.v_min, vp.v_min)
        self.a_acc = col(pp.a_acc, vp.a_acc)
        self.a_dec = col(pp.a_dec, vp.a_dec)
        # clearing the conflict area along the own path (half hitbox sums)
        self.clear = col(config.collision_x, config.collision_y)
        pos0 = np.stack([np.asarray(ped_x0, float), np.asarray(veh_y0, float)])
        vel0 = np.stack([np.asarray(ped_v0, float), np.asarray(veh_v0, float)])
        t0 = self._potential_times(pos0, vel0)
        self.a0 = np.clip(t0[::-1] - t0, -5.0, 5.0)
        self.pen_shift = np.stack([tr["penalty_sensitivity"][0],
                                   -0.5 * tr["penalty_sensitivity"][1]])
        # per-game mood: a bias of the whole game (outcome randomness without late flip-flops)
        self.mood = dist.game_noise * rng.standard_normal((2, n))
        self.offset = (tr["assertiveness"] + tr["advantage_gain"] * self.a0 - self.pen_shift
                       + self.mood)
        self.delay = tr["delay"].astype(np.int64)
        self.max_delay = int(self.delay.max()) if n else 0
        self.period = np.maximum(tr["decision_period"].astype(np.int64), 1)
        self.phase = rng.integers(0, 1 << 30, size=(2, n)) % self.period
        self.intent = np.zeros((2, n), dtype=np.int8)  # 1 go, 0 cruise, -1 yield
        self.committed = np.zeros((2, n), dtype=bool)
        self.wait_s = np.zeros((2, n))  # time spent yielding, s
        self.press_left = np.zeros((2, n), dtype=np.int64)
        self.press_dir = np.zeros((2, n), dtype=np.int8)
        self.gap_left = np.zeros((2, n), dtype=np.int64)
        self.v_des = np.zeros((2, n))
        self._hist: list[np.ndarray] = []  # (2, 2, N): [pos/vel][slot][game]
        self._started = False

    # -- perception ------------------------------------------------------------------------

    def _potential_times(self, pos, vel):
        """Initial-advantage view: blend of the current-speed and the full-acceleration time to
        the conflict point, (2, N), s (weight ``w_now`` on the current-speed time)."""
        d = np.maximum(-pos, 0.0)
        t_now = np.minimum(d / np.maximum(vel, 0.05), 20.0)
        t_full = time_to_point_full_acc(d, vel, self.v_max, self.a_acc)
        w = self.dist.w_now
        return w * t_now + (1.0 - w) * t_full

    def _windows(self, pos, vel):
        """Constant-speed prediction of each agent's conflict-area window, (2, N) each, s:
        ``(t_center, t_entry, t_exit, cleared)``; a standing agent gets 20 s."""
        v = np.maximum(vel, 0.05)
        t_c = np.minimum(np.maximum(-pos, 0.0) / v, 20.0)
        t_in = np.minimum(np.maximum(-pos - self.clear, 0.0) / v, 20.0)
        t_out = np.minimum(np.maximum(-pos + self.clear, 0.0) / v, 40.0)
        cleared = pos >= self.clear
        return t_c, t_in, t_out, cleared

    def _perceive(self, pos_now: np.ndarray, vel_now: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Delayed perception: slot r sees both agents as they were ``delay_r`` frames ago.

        Returns:
            ``(own_pos, own_vel, opp_pos, opp_vel)``, (2, N) each.
        """
        self._hist.append(np.stack([pos_now, vel_now]))
        if len(self._hist) > self.max_delay + 1:
            self._hist.pop(0)
        h = np.stack(self._hist)  # (K, 2 [pos, vel], 2 [agent], N)
        k = h.shape[0]
        idx = np.clip(k - 1 - self.delay, 0, k - 1)  # (2, N)
        ar = np.arange(self.n)
        own_pos = np.stack([h[idx[0], 0, 0, ar], h[idx[1], 0, 1, ar]])
        own_vel = np.stack([h[idx[0], 1, 0, ar], h[idx[1], 1, 1, ar]])
        opp_pos = np.stack([h[idx[0], 0, 1, ar], h[idx[1], 0, 0, ar]])
        opp_vel = np.stack([h[idx[0], 1, 1, ar], h[idx[1], 1, 0, ar]])
        return own_pos, own_vel, opp_pos, opp_vel

    def _press(self, v_des: np.ndarray, v_own: np.ndarray) -> np.ndarray:
        """Burst key presses toward the desired speed: (2, N) actions of this frame."""
        n = self.n
        err = v_des - v_own
        band = self.tr["deadband"] * self.v_max
        want = np.where(err > band, 1, np.where(err < -band, -1, 0)).astype(np.int8)
        at_limit = ((want == 1) & (v_own >= self.v_max - 1e-9)) | (
            (want == -1) & (v_own <= self.v_min + 1e-9))
        want = np.where(at_limit, 0, want)
        pressing = self.press_left > 0
        # a press stops early when the desired speed is reached or the direction flips
        stop = pressing & (want != self.press_dir)
        end_gap = np.maximum(np.rint(self.tr["gap_frames"]
                                     * self.rng.uniform(0.5, 1.5, (2, n))), 1).astype(np.int64)
        self.gap_left = np.where(stop, end_gap, self.gap_left)
        self.press_left = np.where(stop, 0, self.press_left)
        pressing &= ~stop
        start = ~pressing & (self.gap_left <= 0) & (want != 0)
        length = np.maximum(np.rint(self.tr["press_frames"]
                                    * self.rng.uniform(0.5, 1.5, (2, n))), 1).astype(np.int64)
        self.press_dir = np.where(start, want, self.press_dir).astype(np.int8)
        self.press_left = np.where(start, length, self.press_left)
        active = self.press_left > 0
        action = np.where(active, self.press_dir, HOLD).astype(np.int8)
        self.press_left = np.where(active, self.press_left - 1, self.press_left)
        finished = active & (self.press_left == 0)
        self.gap_left = np.where(finished, end_gap, np.maximum(self.gap_left - (~active), 0))
        return action

    # -- one frame -------------------------------------------------------------------------

    def act(self, frame: int, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actions of both slots for ``frame`` given the true current ``state`` ((N, 4)).

        Returns:
            ``(ped_action, veh_action)`` int8 arrays of shape (N,).
        """
        n = self.n
        dist = self.dist
        pos_now = np.stack([state[:, 0], state[:, 2]])
        vel_now = np.stack([state[:, 1], state[:, 3]])
        own_pos, own_vel, opp_pos, opp_vel = self._perceive(pos_now, vel_now)
        opp_clear = self.clear[::-1]

        sc, s_in, s_out, s_cleared = self._windows(own_pos, own_vel)
        v_o = np.maximum(opp_vel, 0.05)
        noise = np.exp(self.tr["noise"] * self.rng.standard_normal((2, n)))
        oc = np.minimum(np.maximum(-opp_pos, 0.0) / v_o, 20.0) * noise
        o_in = np.minimum(np.maximum(-opp_pos - opp_clear, 0.0) / v_o, 20.0) * noise
        o_out = np.minimum(np.maximum(-opp_pos + opp_clear, 0.0) / v_o, 40.0) * noise
        o_cleared = opp_pos >= opp_clear
        # perceived lead: the constant-speed lead blended with the full-acceleration one
        pt_s = self._potential_times(own_pos, own_vel)
        pt_o = self._potential_times(opp_pos[::-1], opp_vel[::-1])[::-1] * noise  # agent params
        lead = np.where(s_cleared, 20.0, np.where(o_cleared, -20.0, pt_o - pt_s))
        lead_now = np.where(s_cleared, 20.0, np.where(o_cleared, -20.0, oc - sc))
        eps = dist.decision_noise * self.rng.standard_normal((2, n))
        base = self.offset + self.tr["impatience"] * self.wait_s + eps
        D = self.tr["advantage_sensitivity"] * lead + base
        # in a predicted conflict the lead at the current speeds counts too (an opponent who
        # slows down is seen to give way)
        wc = dist.w_conflict
        D_conf = self.tr["advantage_sensitivity"] * ((1 - wc) * lead + wc * lead_now) + base
        margin = self.tr["yield_margin_s"]
        conflict = ((s_in < o_out + margin) & (o_in < s_out + margin) & ~s_cleared & ~o_cleared
                    & (np.minimum(s_in, o_in) < dist.horizon_s))

        if not self._started:
            self._started = True
            d0 = self.tr["advantage_sensitivity"] * self.a0 + self.offset + eps
            self.intent = np.where(d0 > self.tr["open_threshold"], 1, 0).astype(np.int8)
        else:
            moment = (frame % self.period) == self.phase
            self.committed |= (self.intent == 1) & (sc < self.tr["commit_s"])
            go_c = conflict & (D_conf > dist.conflict_threshold)
            yield_c = conflict & ~go_c & ~self.committed
            # no conflict predicted: the clear leader goes, a clearly behind goer or a yielder
            # whose conflict has disappeared cruises
            go_n = ~conflict & (D > dist.go_threshold) & (lead > 0)
            cruise_n = ~conflict & ~go_n & (((self.intent == 1) & (D < -dist.hyst)
                                             & ~self.committed) | (self.intent == -1))
            new = np.where(go_c | go_n, 1, np.where(yield_c, -1, np.where(cruise_n, 0,
                                                                            self.intent)))
            self.intent = np.where(moment, new, self.intent).astype(np.int8)
        # waiting: not going and slow while the opponent is seen slow too (a deadlock)
        slow = ((self.intent != 1) & (vel_now < 0.3 * self.v_max)
                & (opp_vel < 0.3 * self.v_max[::-1]))
        self.wait_s = np.where(slow, self.wait_s + self.config.dt, self.wait_s)
        fed_up = slow & (self.wait_s > self.tr["patience_s"])
        self.intent = np.where(fed_up, 1, self.intent).astype(np.int8)
        self.committed |= fed_up

        # desired speed (own speed is felt without delay)
        v_own = vel_now
        d_entry = np.maximum(-pos_now - self.clear, 0.0)
        v_yield = d_entry / np.maximum(o_out + margin, 0.05)
        v_yield = np.where(o_cleared, v_own, np.minimum(v_yield, v_own))
        v_des = np.where(self.intent == 1, self.v_max,
                         np.where(self.intent == -1, v_yield, v_own))
        self.v_des = v_des
        action = self._press(v_des, v_own)
        return action[0], action[1]


class ProxyPolicy:
    """One synthetic participant as a :class:`~harness.types.Policy` (per-frame key presses).

    Each slot gets its own copy of the participant (its own perception history, intent and
    key-press state, and its own per-game mood), so one participant can play many games at once.

    Args:
        participant: the participant's id (e.g. ``H01-1``), used in the policy's name.
        traits: the participant's traits (a :class:`Traits` of length 1).
        dist: the population distribution (``w_now``, ``hyst``, noise levels).
        config: game constants.
    """

    output = "action"
    interval = 1
    needs_outcomes = False

    def __init__(self, participant: str, traits: Traits, dist: TraitDistribution = DEFAULT_TRAITS,
                 config: GameConfig = DEFAULT_CONFIG) -> None:
        if len(traits) != 1:
            raise ValueError("ProxyPolicy takes the traits of exactly one participant")
        self.name = f"proxy:{participant}"
        self.participant = participant
        self.traits, self.dist, self.config = traits, dist, config

    def start(self, seats) -> _ProxyPlayer:
        """A copy of the participant per slot, seeded from ``seats.seed``."""
        k = len(seats)
        tr = self.traits.take(np.zeros(k, dtype=np.int64))
        i = seats.initial
        players = HumanProxyPlayers(tr, tr, i[:, 0], i[:, 1], i[:, 2], i[:, 3],
                                    np.random.default_rng(seats.seed), self.dist, self.config)
        return _ProxyPlayer(players, seats.role_is_veh)


class _ProxyPlayer:
    def __init__(self, players: HumanProxyPlayers, role_is_veh: np.ndarray) -> None:
        self.players, self.role_is_veh = players, role_is_veh

    def act(self, obs) -> Choice:
        pa, va = self.players.act(obs.frame, obs.state)
        return Choice(np.where(self.role_is_veh, va, pa))


__all__ = [
    "DEFAULT_TRAITS", "HumanProxyPlayers", "ProxyPolicy", "TRAIT_NAMES", "TraitDistribution",
    "Traits", "draw_traits",
]
