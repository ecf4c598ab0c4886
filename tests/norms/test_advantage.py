import numpy as np
import pytest

from harness.game import LEVELS, factorial_condition, random_conditions
from harness.norms.advantage import (
    advantage_seconds,
    advantaged_role,
    factorial_advantage,
    opening_advantage,
)

P, B, V = LEVELS  # pedestrian-advantaged, balanced, vehicle-advantaged


def _oa(role, pos, spd, rule="auto"):
    c = factorial_condition(pos, spd)
    return opening_advantage(role, c.ped_x0, c.veh_y0, c.ped_v0, c.veh_v0, rule=rule)


@pytest.mark.parametrize("pos,spd,ped,veh", [
    (P, P, True, False), (P, B, True, False), (B, P, True, False),
    (B, B, False, False),
    (V, V, False, True), (V, B, False, True), (B, V, False, True),
    (P, V, False, False), (V, P, False, False),  # mixed: no clear advantage (factorial rule)
])
def test_factorial_rule(pos, spd, ped, veh):
    assert _oa("ped", pos, spd) is ped
    assert _oa("veh", pos, spd) is veh
    assert _oa("ped", pos, spd, "factorial") is ped
    assert factorial_advantage(pos, spd) == {P: 1, B: 0, V: -1}[pos] + {P: 1, B: 0, V: -1}[spd]


def test_continuous_agrees_on_non_mixed_conditions():
    for pos in LEVELS:
        for spd in LEVELS:
            if {pos, spd} == {P, V}:
                continue
            for role in ("ped", "veh"):
                assert _oa(role, pos, spd, "continuous") is _oa(role, pos, spd, "factorial")
    # mixed conditions: the time difference favours the side advantaged in speed
    assert _oa("veh", P, V, "continuous") and not _oa("ped", P, V, "continuous")


def test_continuous_rule_with_random_offsets():
    c = random_conditions(np.random.default_rng(0), 500)
    a = advantage_seconds(c["ped_x0"], c["veh_y0"], c["ped_v0"], c["veh_v0"])
    tp = np.abs(c["ped_x0"]) / c["ped_v0"]
    tv = np.abs(c["veh_y0"]) / c["veh_v0"]
    np.testing.assert_allclose(a, tv - tp)
    roles = advantaged_role(c["ped_x0"], c["veh_y0"], c["ped_v0"], c["veh_v0"])
    for i in range(50):
        args = (c["ped_x0"][i], c["veh_y0"][i], c["ped_v0"][i], c["veh_v0"][i])
        ped, veh = opening_advantage("ped", *args), opening_advantage("veh", *args)
        assert not (ped and veh)
        assert ped == (a[i] > 0.25) and veh == (a[i] < -0.25)
        assert roles[i] == ("ped" if ped else "veh" if veh else "none")
    # the balanced centre has no advantage for anyone; a pedestrian 1 s ahead has one
    assert not opening_advantage("ped", -15.0, -30.0, 1.5, 3.0, rule="continuous")
    assert opening_advantage("ped", -13.5, -30.0, 1.5, 3.0)


def test_bad_arguments():
    with pytest.raises(ValueError, match="role"):
        opening_advantage("bike", -15, -30, 1.5, 3.0)
    with pytest.raises(ValueError, match="factorial"):
        opening_advantage("ped", -15.2, -30, 1.5, 3.0, rule="factorial")
