"""Scoring (eq. S1-S2, Table S4), collision (Table S1), termination, categories (Results 2.3),
and the agreement of Game with BatchGame / simulate_actions."""

from __future__ import annotations

import numpy as np
import pytest
from game_helpers import Game
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.data import dataset_from_actions
from harness.game import (
    ACC,
    COLLISION,
    DEC,
    DEFAULT_CONFIG,
    HOLD,
    PED_FIRST,
    RUNNING,
    TIMEOUT,
    VEH_FIRST,
    BatchGame,
    GameConfig,
    category_codes,
    category_names,
    role_scores,
    simulate_actions,
    speed_change_cost,
)

# --- scoring -----------------------------------------------------------------------------------


def test_speed_change_cost_linear_and_capped():
    assert speed_change_cost(0) == 0.0
    assert speed_change_cost(20) == pytest.approx(50 / 3)  # 1 s
    assert speed_change_cost(30) == pytest.approx(25.0)
    assert speed_change_cost(60) == pytest.approx(50.0)  # 3 s reaches the cap
    assert speed_change_cost(61) == 50.0
    assert speed_change_cost(1000) == 50.0
    np.testing.assert_allclose(speed_change_cost(np.array([0, 6, 600])), [0, 5, 50])


def test_role_scores_table_s4():
    p, v = role_scores(np.array([PED_FIRST, VEH_FIRST, COLLISION, TIMEOUT]),
                       np.array([12, 12, 12, 12]), np.array([0, 0, 0, 0]))
    np.testing.assert_allclose(p, [100 - 10, 50 - 10, -150, 50 - 10])
    np.testing.assert_allclose(v, [50, 100, -100, 50])
    p, v = role_scores(PED_FIRST, 500, 500)
    assert (float(p), float(v)) == (50.0, 0.0)  # cap at 50: endowment exhausted, bonus kept


def test_every_acc_frame_counts_even_at_speed_limit():
    g = Game(-15.0, -30.0, 3.0, 6.0)  # both at v_max
    for _ in range(10):
        g.step(ACC, ACC)
    assert g.ped_v == 3.0 and g.veh_v == 6.0
    assert g.ped_change_frames == 10 and g.veh_change_frames == 10
    g = Game(-15.0, -30.0, 0.0, 0.0)  # standing: decelerating still costs
    for _ in range(7):
        g.step(DEC, HOLD)
    assert g.ped_change_frames == 7 and g.veh_change_frames == 0


def test_scores_of_a_finished_game():
    g = Game(2.0, -30.0, 3.0, 3.0)
    g.step(ACC, DEC)  # ped at 2.15
    g.step(HOLD, DEC)  # 2.3
    g.step(HOLD, HOLD)  # 2.45
    assert g.step(HOLD, HOLD) == "ped_first"  # 2.6
    ped, veh = g.scores()
    assert ped == pytest.approx(100 - 50 / 3 * 0.05)
    assert veh == pytest.approx(50 - 2 * 50 / 3 * 0.05)


def test_terminal_frame_action_not_counted():
    # the ped arrives at frame 2; the action written on frame 2 (terminal) is never applied
    base = np.array([[HOLD, HOLD, HOLD]])
    for last in (HOLD, ACC, DEC):
        pa = base.copy()
        pa[0, 2] = last
        ds = dataset_from_actions([2.25], [-30.0], [3.0], [3.0], pa, np.zeros_like(pa))
        assert ds.n_frames.tolist() == [3]
        sim = ds.simulate()
        assert sim.outcome[0] == PED_FIRST
        assert sim.ped_change_frames[0] == 0
        assert float(sim.ped_score[0]) == 100.0


# --- collision = hitbox overlap (Table S1) -----------------------------------------------------


def _rects_overlap(x: float, y: float) -> bool:
    """Independent check: ped box W x H = 1.0 x 2.0 centred (x, 0), vehicle 2.0 x 4.0 at (0, y)."""
    ped = (x - 0.5, x + 0.5, -1.0, 1.0)
    veh = (-1.0, 1.0, y - 2.0, y + 2.0)
    ox = max(ped[0], veh[0]) < min(ped[1], veh[1])
    oy = max(ped[2], veh[2]) < min(ped[3], veh[3])
    return ox and oy


dyadic_x = st.integers(-4 * 128, 2 * 128).map(lambda k: k / 128)  # up to 2 m: before arrival
dyadic_y = st.integers(-8 * 128, 4 * 128).map(lambda k: k / 128)


@settings(max_examples=300, deadline=None)
@given(x=dyadic_x, y=dyadic_y)
def test_collision_equals_hitbox_overlap(x, y):
    g = Game(x, y, 0.0, 0.0)  # standing: the step leaves the positions where they are
    out = g.step(HOLD, HOLD)
    assert (out == "collision") == _rects_overlap(x, y)
    b = BatchGame([x], [y], [0.0], [0.0])
    b.step(HOLD, HOLD)
    assert (b.outcome[0] == COLLISION) == _rects_overlap(x, y)


def test_collision_edges_are_exclusive():
    for x, y, hit in [(1.5, 0.0, False), (1.4999, 0.0, True), (0.0, 3.0, False),
                      (0.0, -2.999, True), (-1.5, -3.0, False)]:
        g = Game(x, y, 0.0, 0.0)
        assert (g.step(HOLD, HOLD) == "collision") is hit, (x, y)


def test_collision_is_checked_on_every_frame():
    # the two hitboxes overlap on the frame the vehicle passes through the ped's lane
    g = Game(-0.5, -8.0, 0.0, 6.0)
    while g.outcome is None:
        g.step(HOLD, HOLD)
    assert g.outcome == "collision"
    assert g.veh_y > -3.0 and g.veh_y < 3.0


# --- termination -------------------------------------------------------------------------------


def test_pedestrian_and_vehicle_arrival():
    g = Game(2.45, -30.0, 3.0, 3.0)
    assert g.step(HOLD, HOLD) == "ped_first" and g.frame == 1
    g = Game(-15.0, 4.8, 1.5, 6.0)
    assert g.step(HOLD, HOLD) == "veh_first"
    with pytest.raises(RuntimeError):
        g.step(HOLD, HOLD)


@pytest.mark.parametrize(
    "ped_x0,veh_y0,expected",
    [
        (2.4, 4.9, "veh_first"),  # ped needs 0.1/3 s, veh 0.1/6 s inside the frame
        (2.45, 4.75, "ped_first"),  # ped 0.05/3, veh 0.25/6
        (2.375, 4.75, "ped_first"),  # exact tie 0.125/3 == 0.25/6: the pedestrian
    ],
)
def test_same_frame_arrival_tie_rule(ped_x0, veh_y0, expected):
    g = Game(ped_x0, veh_y0, 3.0, 6.0)
    assert g.step(HOLD, HOLD) == expected
    assert g.ped_x >= 2.5 and g.veh_y >= 5.0
    b = BatchGame([ped_x0], [veh_y0], [3.0], [6.0])
    b.step(HOLD, HOLD)
    assert b.outcome[0] == (PED_FIRST if expected == "ped_first" else VEH_FIRST)


def test_timeout_cap():
    cfg = GameConfig(max_duration_s=1.0)  # 20 frames
    g = Game(-15.0, -30.0, 0.0, 0.0, cfg)
    for _ in range(19):
        assert g.step(HOLD, HOLD) is None
    assert g.step(HOLD, HOLD) == "timeout" and g.frame == 20
    assert g.scores() == (50.0, 50.0)
    sim = simulate_actions([-15.0], [-30.0], [0.0], [0.0], np.zeros((1, 30), int),
                           np.zeros((1, 30), int), cfg)
    assert sim.outcome[0] == TIMEOUT and sim.terminal_frame[0] == 20
    assert DEFAULT_CONFIG.max_frames == 1200


def test_running_when_actions_run_out():
    sim = simulate_actions([-15.0], [-30.0], [1.5], [3.0], np.zeros((1, 5), int),
                           np.zeros((1, 5), int))
    assert sim.outcome[0] == RUNNING and sim.terminal_frame[0] == -1


# --- Game and BatchGame agree exactly ----------------------------------------------------------


game_strategy = st.tuples(
    st.floats(-8.0, 0.0), st.floats(-16.0, 0.0), st.floats(0.0, 3.0), st.floats(0.0, 6.0),
    st.lists(st.sampled_from([ACC, HOLD, DEC]), min_size=120, max_size=120),
    st.lists(st.sampled_from([ACC, HOLD, DEC]), min_size=120, max_size=120),
)


@settings(max_examples=40, deadline=None)
@given(games=st.lists(game_strategy, min_size=1, max_size=6))
def test_game_and_batch_agree_exactly(games):
    px, vy, pv, vv, pa, va = (np.array(c) for c in zip(*games, strict=True))
    res = simulate_actions(px, vy, pv, vv, pa, va)
    for i, (x0, y0, p0, v0, a_p, a_v) in enumerate(games):
        g = Game(x0, y0, p0, v0)
        for f in range(len(a_p)):
            if g.done:
                break
            g.step(a_p[f], a_v[f])
        hist = np.array(g.history)
        n = len(hist)
        assert np.array_equal(res.states[i, :n], hist)  # exact, not approximate
        assert np.array_equal(res.states[i, n:], np.repeat(hist[-1:], 121 - n, axis=0))
        if g.done:
            assert res.outcome[i] == ["ped_first", "veh_first", "collision", "timeout"].index(
                g.outcome)
            assert res.terminal_frame[i] == g.frame
            assert (float(res.ped_score[i]), float(res.veh_score[i])) == g.scores()
        else:
            assert res.outcome[i] == RUNNING and res.terminal_frame[i] == -1
        assert res.ped_change_frames[i] == g.ped_change_frames
        assert res.veh_change_frames[i] == g.veh_change_frames


# --- categories (Results 2.3) ------------------------------------------------------------------


def test_categories_hand_examples():
    #               outcome     ped     veh    -> category
    cases = [
        (VEH_FIRST, 50.0, 100.0, "C1"),  # total 150, vehicle first
        (PED_FIRST, 100.0, 50.0, "C2"),  # total 150, pedestrian first
        (VEH_FIRST, 40.0, 80.0, "C1"),  # 120: top band [116.67, 150]
        (PED_FIRST, 80.0, 30.0, "C4"),  # 110: middle band
        (VEH_FIRST, 30.0, 60.0, "C3"),  # 90
        (PED_FIRST, 60.0, 20.0, "C6"),  # 80: bottom band
        (VEH_FIRST, 0.0, 50.0, "C5"),  # 50: the minimum
        (COLLISION, -150.0, -100.0, "C7"),
    ]
    out = np.array([c[0] for c in cases])
    codes = category_codes(out, [c[1] for c in cases], [c[2] for c in cases])
    assert category_names(codes).tolist() == [c[3] for c in cases]
    assert category_codes(TIMEOUT, 50.0, 50.0) == -1
    assert category_names(np.array([-1])).tolist() == ["none"]


def test_category_band_edges_do_not_depend_on_role_split():
    # 40 change frames cost 33.33 in total: the edge 116.67 belongs to the lower band
    # (docs/decisions.md: (116.7, 150] -> C1/C2) whatever the split between the players
    for n_total, first, expect in [(39, VEH_FIRST, 0), (40, VEH_FIRST, 2), (40, PED_FIRST, 3),
                                   (41, VEH_FIRST, 2), (79, PED_FIRST, 3), (80, PED_FIRST, 5),
                                   (81, VEH_FIRST, 4)]:
        codes = set()
        for n_ped in range(0, min(n_total, 60) + 1):
            if n_total - n_ped > 60:
                continue
            p, v = role_scores(first, n_ped, n_total - n_ped)
            codes.add(int(category_codes(first, p, v)))
        assert codes == {expect}, (n_total, first, codes)
