"""Kinematics and clamping (Supp. Note 1.2, Table S2), initial conditions (Table S3)."""

from __future__ import annotations

import numpy as np
import pytest
from game_helpers import Game
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.game import (
    ACC,
    DEC,
    DEFAULT_CONFIG,
    HOLD,
    LEVELS,
    BatchGame,
    factorial_condition,
    factorial_conditions,
    random_conditions,
)

DT = 0.05


def test_accelerate_one_frame_exact():
    g = Game(-15.0, -30.0, 1.5, 3.0)
    g.step(ACC, ACC)
    assert g.ped_v == 1.5 + 1.5 * DT
    assert g.ped_x == -15.0 + (1.5 + 1.5 * DT) * DT  # position uses the new speed
    assert g.veh_v == 3.0 + 3.0 * DT
    assert g.veh_y == -30.0 + (3.0 + 3.0 * DT) * DT
    assert g.frame == 1 and g.outcome is None


def test_decelerate_and_hold_exact():
    g = Game(-15.0, -30.0, 1.5, 3.0)
    g.step(DEC, HOLD)
    assert g.ped_v == pytest.approx(1.5 - 3.0 * DT, abs=0)  # 1.35
    assert g.ped_v == 1.5 - 3.0 * DT
    assert g.veh_v == 3.0
    assert g.veh_y == -30.0 + 3.0 * DT
    g.step(HOLD, DEC)
    assert g.veh_v == 3.0 - 6.0 * DT
    assert g.ped_v == 1.5 - 3.0 * DT


def test_clamp_at_vmax_and_vmin():
    g = Game(-15.0, -30.0, 2.99, 5.95)
    g.step(ACC, ACC)
    assert g.ped_v == 3.0 and g.veh_v == 6.0
    g.step(ACC, ACC)
    assert g.ped_v == 3.0 and g.veh_v == 6.0
    g = Game(-15.0, -30.0, 0.1, 0.2)
    g.step(DEC, DEC)
    assert g.ped_v == 0.0 and g.veh_v == 0.0
    assert g.ped_x == -15.0 and g.veh_y == -30.0  # standing still
    g.step(DEC, DEC)
    assert g.ped_v == 0.0 and g.veh_v == 0.0


def test_twenty_accelerations_reach_expected_speed():
    # 20 frames = 1 s of acceleration: +1.5 m/s pedestrian, +3.0 m/s vehicle, then capped
    g = Game(-15.0, -30.0, 0.0, 0.0)
    for _ in range(20):
        g.step(ACC, ACC)
    assert g.ped_v == pytest.approx(1.5, abs=1e-12)
    assert g.veh_v == pytest.approx(3.0, abs=1e-12)
    for _ in range(40):
        g.step(ACC, ACC)
    assert g.ped_v == 3.0 and g.veh_v == 6.0


actions = st.lists(st.sampled_from([ACC, HOLD, DEC]), min_size=1, max_size=120)


@settings(max_examples=60, deadline=None)
@given(pa=actions, va=actions, pv=st.floats(0, 3), vv=st.floats(0, 6))
def test_speed_stays_in_range(pa, va, pv, vv):
    g = Game(-40.0, -80.0, pv, vv)  # far away: no arrival within 120 frames
    for a, b in zip(pa, va, strict=False):
        g.step(a, b)
        assert DEFAULT_CONFIG.ped.v_min <= g.ped_v <= DEFAULT_CONFIG.ped.v_max
        assert DEFAULT_CONFIG.veh.v_min <= g.veh_v <= DEFAULT_CONFIG.veh.v_max
    xs = [h[0] for h in g.history]
    assert all(b >= a for a, b in zip(xs, xs[1:], strict=False))  # never moves backwards


def test_batch_frozen_after_end():
    g = BatchGame([2.45, -15.0], [-30.0, -30.0], [3.0, 1.5], [3.0, 3.0], record=True)
    g.step(HOLD, HOLD)
    assert g.outcome[0] == 0 and g.terminal_frame[0] == 1
    before = g.state()[0].copy()
    g.step(ACC, ACC)
    assert np.array_equal(g.state()[0], before)
    assert g.ped_change_frames[0] == 0  # finished games are not charged
    assert g.ped_change_frames[1] == 1


# --- initial conditions (Table S3, Supp. Note 1.3) -------------------------------------------


@pytest.mark.parametrize(
    "level,pos,speed",
    [("pedestrian-advantaged", (-14.0, -32.0), (1.8, 2.4)),
     ("balanced", (-15.0, -30.0), (1.5, 3.0)),
     ("vehicle-advantaged", (-16.0, -28.0), (1.2, 3.6))],
)
def test_table_s3_values(level, pos, speed):
    c = factorial_condition(level, level)
    assert (c.ped_x0, c.veh_y0) == pos
    assert (c.ped_v0, c.veh_v0) == speed
    assert c.position_condition == level and c.speed_condition == level


def test_factorial_conditions_are_nine_distinct():
    conds = factorial_conditions()
    assert len(conds) == 9
    assert len({(c.ped_x0, c.veh_y0, c.ped_v0, c.veh_v0) for c in conds}) == 9
    assert {c.position_condition for c in conds} == set(LEVELS)


def test_vehicle_offsets_are_minus_alpha_times_pedestrian():
    # Table S3 itself obeys the alpha = 2 rule
    for lv in LEVELS:
        c = factorial_condition(lv, lv)
        assert c.veh_y0 - (-30.0) == pytest.approx(-2 * (c.ped_x0 - (-15.0)))
        assert c.veh_v0 - 3.0 == pytest.approx(-2 * (c.ped_v0 - 1.5))


def test_unknown_level_raises():
    with pytest.raises(ValueError, match="unknown level"):
        factorial_condition("nonsense", "balanced")


def test_random_conditions_ranges_and_coupling():
    rc = random_conditions(np.random.default_rng(0), 5000)
    p_off, v_off = rc["pos_offset"], rc["speed_offset"]
    assert p_off.min() >= -1.5 and p_off.max() <= 1.5
    assert v_off.min() >= -0.45 and v_off.max() <= 0.45
    assert p_off.min() < -1.4 and p_off.max() > 1.4  # covers the range
    np.testing.assert_allclose(rc["ped_x0"], -15.0 + p_off)
    np.testing.assert_allclose(rc["veh_y0"] - (-30.0), -2.0 * (rc["ped_x0"] - (-15.0)))
    np.testing.assert_allclose(rc["veh_v0"] - 3.0, -2.0 * (rc["ped_v0"] - 1.5))
    assert rc["ped_v0"].min() >= 0 and rc["veh_v0"].max() <= 6.0
    again = random_conditions(np.random.default_rng(0), 5000)
    np.testing.assert_array_equal(again["ped_x0"], rc["ped_x0"])
