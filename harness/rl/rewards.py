"""The rewards of RL-Base and RL-HSN (Supp. Note 7.2, eqs. S7-S17, Table S9).

Per step t (the agent chose a_t in s_t and the game moved to s_{t+1}):

* progress Δp_t = max(0, p_{t+1} - p_t) (m, the ego's path coordinate), action cost
  c_act = 1(a_t != con), switching cost c_sw = 1(a_t != a_{t-1}) (eq. S8; a_{-1} = con);
* the outcome model's (P_ped, P_veh, P_col) of the window ending at t (eq. S9), the ego's
  expected utility U (eq. S10 pedestrian: 100 P_ped + 50 P_veh - 150 P_col; eq. S11 vehicle:
  100 P_veh + 50 P_ped - 100 P_col) and its increment ΔU_t = U_{t+1} - U_t;
* RL-Base (eq. S12): r = α_p Δp - α_a c_act - α_s c_sw + α_u ΔU/100 - α_c P_col,t;
* RL-HSN (eq. S16): r_Base + α_w ΔW/100 - α_e max(0, E_t - E_0) - α_SVO |S_t - 90|/90, with the
  welfare W = U_ego + U_opp (eq. S14; U_opp by the opponent's role), E_t the cumulative game
  entropy (bit·s) and S_t the sum of both SVO angles (degrees) at t (eq. S15);
* at the terminal step both add β R_ego, the ego's actual score (eq. S1; eqs. S7, S13, S17).

Subscripts are read as written: P_col, E and S are those of s_t (the state the action was
chosen in), the increments run from t to t + 1. At a game's terminal frame the probabilities
are the realised outcome, one-hot (the episode loop's rule). See docs/rl.md, docs/decisions.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from harness.closedloop.env import Transition
from harness.game import DEFAULT_CONFIG, GameConfig
from harness.norms.entropy import PAPER_ENTROPY_THRESHOLD
from harness.norms.svo import svo_angles

VARIANTS: tuple[str, str] = ("base", "hsn")


@dataclass(frozen=True)
class RewardCoefficients:
    """Table S9. ``entropy_threshold`` is E_0 (bit·s); ``None`` for RL-Base."""

    beta: float
    alpha_p: float
    alpha_a: float
    alpha_s: float
    alpha_u: float
    alpha_c: float
    alpha_w: float = 0.0
    alpha_e: float = 0.0
    alpha_svo: float = 0.0
    entropy_threshold: float | None = None

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return asdict(self)


#: Table S9, "Base value" column.
BASE = RewardCoefficients(beta=0.020, alpha_p=0.035, alpha_a=0.003, alpha_s=0.002,
                          alpha_u=0.010, alpha_c=0.015)
#: Table S9, "HSN value" column (E_0 = 5.27, the paper's threshold; the harness defaults to
#: the outcome model's recomputed one, :func:`coefficients`).
HSN = RewardCoefficients(beta=0.020, alpha_p=0.025, alpha_a=0.003, alpha_s=0.003,
                         alpha_u=0.008, alpha_c=0.030, alpha_w=0.010, alpha_e=0.010,
                         alpha_svo=0.020, entropy_threshold=PAPER_ENTROPY_THRESHOLD)


def coefficients(variant: str, entropy_threshold: float | None = None) -> RewardCoefficients:
    """Table S9's coefficients of ``variant`` (``base`` or ``hsn``), E_0 replaced if given."""
    if variant == "base":
        return BASE
    if variant == "hsn":
        return HSN if entropy_threshold is None else replace(
            HSN, entropy_threshold=float(entropy_threshold))
    raise ValueError(f"unknown reward {variant!r}; expected one of {', '.join(VARIANTS)}")


def expected_utility(p_ped: float, p_veh: float, p_col: float, role_is_veh: bool) -> float:
    """U of one role from outcome probabilities: eq. S10 (pedestrian), eq. S11 (vehicle)."""
    if role_is_veh:
        return 100.0 * p_veh + 50.0 * p_ped - 100.0 * p_col
    return 100.0 * p_ped + 50.0 * p_veh - 150.0 * p_col


class NormReward:
    """The reward of RL-Base or RL-HSN (a :class:`harness.closedloop.env.Reward`).

    Args:
        variant: ``base`` or ``hsn``.
        coef: the coefficients (default Table S9's for the variant; for HSN E_0 must be set).
        v_mean: v_mean of the SVO (eq. 2; the outcome model's), m/s.
        config: game constants (SVO alphas).
    """

    needs_outcomes = True

    def __init__(self, variant: str, coef: RewardCoefficients | None = None,
                 v_mean: float = DEFAULT_CONFIG.svo_v_mean,
                 config: GameConfig = DEFAULT_CONFIG) -> None:
        self.coef = coefficients(variant) if coef is None else coef
        if variant == "hsn" and self.coef.entropy_threshold is None:
            raise ValueError("the HSN reward needs an entropy threshold E_0")
        self.variant, self.name = variant, f"rl-{variant}"
        self.v_mean, self.config = float(v_mean), config

    def terms(self, tr: Transition) -> dict[str, float]:
        """Each weighted term of the reward (they sum to it), named after the paper."""
        if tr.probs is None or tr.next_probs is None or tr.cum_entropy is None:
            raise ValueError(f"reward {self.name}: the transition has no outcome probabilities")
        c, veh = self.coef, tr.role_is_veh
        pos = 2 if veh else 0
        progress = max(0.0, float(tr.next_state[pos] - tr.state[pos]))
        u0 = expected_utility(*map(float, tr.probs), veh)
        u1 = expected_utility(*map(float, tr.next_probs), veh)
        out = {
            "progress": c.alpha_p * progress,
            "action_cost": -c.alpha_a * float(tr.action != 0),
            "switch_cost": -c.alpha_s * float(tr.action != tr.prev_action),
            "utility_increment": c.alpha_u * (u1 - u0) / 100.0,
            "collision_probability": -c.alpha_c * float(tr.probs[2]),
        }
        if self.variant == "hsn":
            w0 = u0 + expected_utility(*map(float, tr.probs), not veh)
            w1 = u1 + expected_utility(*map(float, tr.next_probs), not veh)
            e = float(tr.cum_entropy)
            s, i = tr.state, tr.initial
            svo_sum = float(svo_angles(s[0], s[1], s[2], s[3], tr.t, i[0], i[1], i[2], i[3],
                                       self.config, self.v_mean)[2])
            out["welfare_increment"] = c.alpha_w * (w1 - w0) / 100.0
            out["entropy_penalty"] = -c.alpha_e * max(0.0, e - float(c.entropy_threshold))
            out["svo_penalty"] = -c.alpha_svo * abs(svo_sum - 90.0) / 90.0
        out["terminal"] = (c.beta * float(tr.ego_score)
                           if tr.terminal and tr.ego_score is not None else 0.0)
        return out

    def __call__(self, tr: Transition) -> float:
        return float(sum(self.terms(tr).values()))


__all__ = ["BASE", "HSN", "NormReward", "RewardCoefficients", "VARIANTS", "coefficients",
           "expected_utility"]
