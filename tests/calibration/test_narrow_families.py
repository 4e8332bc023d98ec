"""The narrow families (Doorway, KinkedCorridor): the family contract and their geometry."""

from __future__ import annotations

import numpy as np
import pytest

from nmpc_gap.families import Doorway, KinkedCorridor
from nmpc_gap.mpc.family import family_config, identity_hash


@pytest.mark.parametrize("family", [Doorway(), KinkedCorridor()])
def test_contract(family):
    problem = family.sample(np.random.default_rng(0))
    assert problem.space.dim == 16 and problem.horizon == 8
    assert family.units == "m" and family_config(family, 300)["units"] == "m"
    assert family.configuration() == {"horizon": 8, "infeasible_cost": 100.0}
    assert identity_hash(family) != identity_hash(type(family)(horizon=6))


def test_doorway_geometry_is_the_issues():
    widths, centres = [], []
    for i in range(200):
        x0, p = Doorway().scenario(np.random.default_rng(i))
        assert p["upper"][0] == p["lower"][0] == 0.45 and p["radius"] == 0.5
        widths.append(p["upper"][1] - p["lower"][1] - 1.0)
        centres.append(0.5 * (p["upper"][1] + p["lower"][1]))
        assert x0[0] == 0.0 and abs(x0[1]) <= 0.2 and abs(x0[2]) <= 0.6
        assert p["goal"][0] == 1.2 and abs(p["goal"][1]) <= 0.6
    assert 0.10 <= min(widths) and max(widths) <= 0.20
    assert max(np.abs(centres)) <= 0.25
    with pytest.raises(ValueError, match="door_width"):
        Doorway(door_width=(0.2, 0.1))


def test_kinked_corridor_start_inside_and_straight_run_feasible():
    for i in range(20):
        problem = KinkedCorridor().sample(np.random.default_rng(i))
        z = np.tile([0.3, 0.0], 8)[None, :]  # slowly straight ahead
        x0 = problem.x
        if abs(x0[2]) < 0.05:
            assert problem.margin(z)[0] >= 0.0
        still = np.zeros((1, 16))
        assert problem.margin(still)[0] >= 0.0  # standing still at the start is inside
