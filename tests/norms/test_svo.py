import math

import numpy as np

from harness.norms.metrics import augmented_fields
from harness.norms.svo import svo_angle, svo_angles


def test_identity_sum_is_90_without_speed_deviation():
    x = np.linspace(-5, 5, 21)
    np.testing.assert_allclose(np.degrees(np.arctan(np.exp(x)) + np.arctan(np.exp(-x))), 90)
    # alpha*v == v_mean for both players: the deviation terms vanish, the sum is 90 deg
    svo_ped, svo_veh, svo_sum = svo_angles(ped_x=-12.0, ped_v=1.5, veh_y=-24.0, veh_v=3.0, t=2.0,
                            ped_x0=-15.0, veh_y0=-30.0, ped_v0=1.5, veh_v0=3.0, v_mean=3.0)
    assert svo_sum == np.float64(svo_ped + svo_veh)
    np.testing.assert_allclose(svo_sum, 90.0)


def test_svo_against_eq_2_3():
    # pedestrian: travelled 4 m in 2 s (mean 2 m/s), speed 2.5; vehicle: 5 m in 2 s, speed 1
    ap, av, vm = 2.0, 1.0, 3.0
    rho_self = math.exp(ap * 2.0) * math.exp(ap * 2.5 - vm)
    rho_other = math.exp(av * 2.5)
    theta_ped = math.degrees(math.atan(rho_other / rho_self))
    rho_self_v = math.exp(av * 2.5) * math.exp(av * 1.0 - vm)
    rho_other_v = math.exp(ap * 2.0)
    theta_veh = math.degrees(math.atan(rho_other_v / rho_self_v))
    svo_ped, svo_veh, svo_sum = svo_angles(-11.0, 2.5, -25.0, 1.0, 2.0, -15.0, -30.0, 1.5, 3.0, v_mean=vm)
    np.testing.assert_allclose([svo_ped, svo_veh, svo_sum], [theta_ped, theta_veh, theta_ped + theta_veh])
    assert 0 <= svo_ped <= 90 and 0 <= svo_veh <= 90
    np.testing.assert_allclose(svo_angle(2.0, 2.5, 2.5, ap, av, vm), theta_ped)


def test_svo_t0_uses_initial_speed():
    svo_ped, svo_veh, _ = svo_angles(-15.0, 1.5, -30.0, 3.0, 0.0, -15.0, -30.0, 1.5, 3.0, v_mean=3.0)
    # s/t -> v0: 2*1.5 = 3 and 1*3 = 3, deviations 0 -> both 45 deg
    np.testing.assert_allclose([svo_ped, svo_veh], [45.0, 45.0])


def test_augmented_fields_mid_game_sequence():
    probs = np.array([[1 / 3] * 3, [1, 0, 0], [0.5, 0.5, 0]])
    states = np.array([[-14.0, 1.5, -27.0, 3.0]] * 3)
    f = augmented_fields(probs, states, (-15.0, -30.0, 1.5, 3.0), frame0=20, cum_entropy0=2.0,
                         v_mean=3.0)
    np.testing.assert_allclose(f["t"], [1.0, 1.05, 1.1])
    np.testing.assert_array_equal(f["frame"], [20, 21, 22])
    np.testing.assert_allclose(f["cum_entropy"], 2.0 + 0.05 * np.cumsum([math.log2(3), 0, 1]))
    svo_ped, svo_veh, svo_sum = svo_angles(states[:, 0], states[:, 1], states[:, 2], states[:, 3], f["t"],
                            -15.0, -30.0, 1.5, 3.0, v_mean=3.0)
    np.testing.assert_allclose(f["svo_sum"], svo_sum)
    np.testing.assert_allclose(f["p_col"], [1 / 3, 0, 0])
