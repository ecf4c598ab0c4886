"""Every reward term of eqs. S7-S17 on hand-computed states (Table S9's coefficients).

The expected numbers are worked out in the comments from the equations, independently of
harness.rl.rewards and harness.norms.svo.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from harness.closedloop.env import Transition
from harness.game import COLLISION, PED_FIRST, RUNNING
from harness.rl.rewards import BASE, HSN, NormReward, coefficients, expected_utility

INIT = np.array([-15.0, -30.0, 1.5, 3.0])  # balanced Table S3 start
# t = 2 s. Pedestrian at -10 m (5 m travelled, mean 2.5 m/s) moving 2.0 m/s, accelerates:
# v' = 2.0 + 1.5 * 0.05 = 2.075, x' = -10 + 2.075 * 0.05 = -9.89625 -> progress 0.10375 m.
# Vehicle at -20 m (10 m travelled, mean 5 m/s) holding 3.0 m/s: y' = -19.85.
STATE = np.array([-10.0, 2.0, -20.0, 3.0])
NEXT = np.array([-9.89625, 2.075, -19.85, 3.0])
P0 = np.array([0.5, 0.3, 0.2])  # (P_ped, P_veh, P_col) of s_t
P1 = np.array([0.6, 0.3, 0.1])  # of s_{t+1}


def _tr(veh=False, action=1, prev=0, state=STATE, nxt=NEXT, terminal=False, outcome=RUNNING,
        ego=None, opp=None, cum=7.0):
    return Transition(veh, action, prev, INIT, state, nxt, 2.0, 2.05, P0, P1, cum, cum + 0.05,
                      terminal, outcome, ego, opp)


def test_table_s9_coefficients():
    assert (BASE.beta, BASE.alpha_p, BASE.alpha_a, BASE.alpha_s, BASE.alpha_u, BASE.alpha_c) \
        == (0.020, 0.035, 0.003, 0.002, 0.010, 0.015)
    assert (BASE.alpha_w, BASE.alpha_e, BASE.alpha_svo) == (0.0, 0.0, 0.0)
    assert (HSN.beta, HSN.alpha_p, HSN.alpha_a, HSN.alpha_s, HSN.alpha_u, HSN.alpha_c,
            HSN.alpha_w, HSN.alpha_e, HSN.alpha_svo, HSN.entropy_threshold) \
        == (0.020, 0.025, 0.003, 0.003, 0.008, 0.030, 0.010, 0.010, 0.020, 5.27)
    assert coefficients("hsn", 5.99).entropy_threshold == 5.99
    with pytest.raises(ValueError, match="unknown reward"):
        coefficients("greedy")


def test_expected_utility_eq_s10_s11():
    # pedestrian: 100*0.5 + 50*0.3 - 150*0.2 = 50 + 15 - 30 = 35
    assert expected_utility(0.5, 0.3, 0.2, False) == pytest.approx(35.0)
    # vehicle: 100*0.3 + 50*0.5 - 100*0.2 = 30 + 25 - 20 = 35
    assert expected_utility(0.5, 0.3, 0.2, True) == pytest.approx(35.0)
    # pedestrian at P1: 60 + 15 - 15 = 60; vehicle at P1: 30 + 30 - 10 = 50
    assert expected_utility(0.6, 0.3, 0.1, False) == pytest.approx(60.0)
    assert expected_utility(0.6, 0.3, 0.1, True) == pytest.approx(50.0)


def test_base_terms_eq_s12():
    t = NormReward("base", v_mean=3.0).terms(_tr())
    assert t["progress"] == pytest.approx(0.035 * 0.10375)  # α_p Δp
    assert t["action_cost"] == pytest.approx(-0.003)  # acc != con
    assert t["switch_cost"] == pytest.approx(-0.002)  # acc != previous con
    assert t["utility_increment"] == pytest.approx(0.010 * (60.0 - 35.0) / 100.0)
    assert t["collision_probability"] == pytest.approx(-0.015 * 0.2)  # P_col of s_t
    assert t["terminal"] == 0.0
    assert set(t) == {"progress", "action_cost", "switch_cost", "utility_increment",
                      "collision_probability", "terminal"}
    total = 0.035 * 0.10375 - 0.003 - 0.002 + 0.0025 - 0.003
    assert NormReward("base")(_tr()) == pytest.approx(total)


def test_con_repeated_costs_nothing_and_backward_motion_is_no_progress():
    t = NormReward("base").terms(_tr(action=0, prev=0, nxt=STATE))
    assert t["action_cost"] == 0.0 and t["switch_cost"] == 0.0 and t["progress"] == 0.0
    t = NormReward("base").terms(_tr(action=2, prev=1))  # dec after acc: both costs
    assert t["action_cost"] == pytest.approx(-0.003) and t["switch_cost"] == pytest.approx(-0.002)
    back = STATE.copy()
    back[0] = -9.5  # the next position behind the current one: max(0, .) = 0
    assert NormReward("base").terms(_tr(state=back))["progress"] == 0.0


def test_vehicle_uses_its_own_path_and_utility():
    t = NormReward("base").terms(_tr(veh=True, action=0, prev=0))
    assert t["progress"] == pytest.approx(0.035 * 0.15)  # -20 -> -19.85
    # vehicle U: 35 at P0, 50 at P1
    assert t["utility_increment"] == pytest.approx(0.010 * 15.0 / 100.0)


def _svo_deg(log_ro, log_rs):
    return math.degrees(math.atan(math.exp(log_ro - log_rs)))


def test_hsn_terms_eq_s14_s16():
    # SVO (Methods 4.3, eq. 2-3) at t = 2 s, v_mean 3.0:
    # pedestrian: log r_s = 2 * 2.5 + (2 * 2.0 - 3.0) = 6; log r_o = 1 * 5 = 5 -> atan(e^-1)
    # vehicle:    log r_s = 1 * 5 + (1 * 3.0 - 3.0) = 5; log r_o = 2 * 2.5 = 5 -> 45 deg
    s_sum = _svo_deg(5.0, 6.0) + _svo_deg(5.0, 5.0)
    assert s_sum == pytest.approx(45.0 + 20.1975, abs=1e-3)  # atan(0.3679) = 20.1975 deg
    t = NormReward("hsn", coefficients("hsn", 6.0), v_mean=3.0).terms(_tr())
    assert t["progress"] == pytest.approx(0.025 * 0.10375)
    assert t["action_cost"] == pytest.approx(-0.003)
    assert t["switch_cost"] == pytest.approx(-0.003)
    assert t["utility_increment"] == pytest.approx(0.008 * 25.0 / 100.0)
    assert t["collision_probability"] == pytest.approx(-0.030 * 0.2)
    # W = U_ped + U_veh: 35 + 35 = 70 at P0, 60 + 50 = 110 at P1 -> ΔW = 40
    assert t["welfare_increment"] == pytest.approx(0.010 * 40.0 / 100.0)
    # E_t = 7.0 bit·s over E_0 = 6.0 by 1.0
    assert t["entropy_penalty"] == pytest.approx(-0.010 * 1.0)
    assert t["svo_penalty"] == pytest.approx(-0.020 * abs(s_sum - 90.0) / 90.0)
    # below the threshold, no entropy penalty
    assert NormReward("hsn", coefficients("hsn", 6.0)).terms(_tr(cum=5.9))["entropy_penalty"] \
        == 0.0


def test_welfare_is_the_same_from_both_sides():
    a = NormReward("hsn", coefficients("hsn", 6.0)).terms(_tr(veh=False))
    b = NormReward("hsn", coefficients("hsn", 6.0)).terms(_tr(veh=True))
    assert a["welfare_increment"] == pytest.approx(b["welfare_increment"])
    assert a["svo_penalty"] == pytest.approx(b["svo_penalty"])  # S_t is the sum of both


def test_terminal_reward_is_beta_times_the_ego_score_eq_s13_s17():
    for variant in ("base", "hsn"):
        r = NormReward(variant, coefficients(variant, 6.0))
        t = r.terms(_tr(terminal=True, outcome=PED_FIRST, ego=100.0, opp=50.0))
        assert t["terminal"] == pytest.approx(0.020 * 100.0)
        t = r.terms(_tr(terminal=True, outcome=COLLISION, ego=-150.0, opp=-100.0))
        assert t["terminal"] == pytest.approx(0.020 * -150.0)
        # eq. S7: the process reward is still paid on the terminal step
        assert r(_tr(terminal=True, outcome=PED_FIRST, ego=100.0, opp=50.0)) == pytest.approx(
            r(_tr()) + 2.0)


def test_reward_needs_probabilities_and_hsn_needs_e0():
    tr = Transition(False, 0, 0, INIT, STATE, NEXT, 2.0, 2.05, None, None, None, None, False,
                    RUNNING)
    with pytest.raises(ValueError, match="no outcome probabilities"):
        NormReward("base")(tr)
    with pytest.raises(ValueError, match="entropy threshold"):
        NormReward("hsn", BASE)


def test_env_transitions_carry_the_real_states(outcome_model):
    """The transitions the env hands to the reward: consecutive, the game's own states and
    scores, a_{t-1} as played (a_{-1} = con)."""
    from harness.closedloop.env import PedVehEnv
    from harness.openloop.session import make_predictor
    from harness.policies import resolve

    seen = []

    class _Record(NormReward):
        def __call__(self, tr):
            seen.append(tr)
            return super().__call__(tr)

    reward = _Record("hsn", coefficients("hsn", outcome_model.entropy_threshold),
                     v_mean=outcome_model.v_mean)
    env = PedVehEnv(resolve("robot-neutral"), reward=reward,
                    predictor=make_predictor(outcome_model), v_mean=outcome_model.v_mean)
    env.reset(seed=4, options={"role": "veh"})
    actions = [1, 1, 0, 2, 2, 0] * 200
    for i, a in enumerate(actions):
        _, r, term, _, info = env.step(a)
        tr = seen[-1]
        assert tr.role_is_veh and tr.action == a and tr.prev_action == (actions[i - 1] if i
                                                                        else 0)
        assert np.array_equal(tr.next_state, env._match.ep.game.state()[0])
        assert tr.next_t == pytest.approx(0.05 * (i + 1))
        assert r == pytest.approx(sum(reward.terms(tr).values()))
        if i:
            assert np.array_equal(tr.state, seen[-2].next_state)
            assert np.array_equal(tr.probs, seen[-2].next_probs)
        if term:
            assert tr.terminal and tr.ego_score == info["score"]
            break
    assert seen[-1].terminal
