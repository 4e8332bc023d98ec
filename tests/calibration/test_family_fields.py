"""The shipped families' field checks, identity and configuration (their shared base)."""

from __future__ import annotations

import pytest

from nmpc_gap.families import BicycleCorridor, DoubleIntegratorObstacles


@pytest.mark.parametrize(("cls", "kwargs", "error", "message"), [
    (BicycleCorridor, {"horizon": 0}, ValueError, "horizon must be >= 1, got 0"),
    (BicycleCorridor, {"n_obstacles": 1.5}, TypeError, "n_obstacles must be an integer"),
    (BicycleCorridor, {"half_width": -1.0}, ValueError, "half_width must be finite and > 0"),
    (BicycleCorridor, {"goal_distance": 0.0}, ValueError, "goal_distance must be finite"),
    (DoubleIntegratorObstacles, {"n_obstacles": 0}, ValueError, "n_obstacles must be >= 1"),
    (DoubleIntegratorObstacles, {"infeasible_cost": 0.0}, ValueError,
     "infeasible_cost must be finite and > 0"),
])
def test_fields_are_checked_naming_the_field(cls, kwargs, error, message):
    with pytest.raises(error, match=message):
        cls(**kwargs)


def test_identity_is_every_field_and_configuration_the_step_settings():
    fam = BicycleCorridor(horizon=5, infeasible_cost=50.0)
    assert fam.identity() == {"horizon": 5, "half_width": 1.0, "n_obstacles": 3,
                              "obstacle_speed": 0.3, "goal_distance": 4.0,
                              "infeasible_cost": 50.0}
    assert fam.configuration() == {"horizon": 5, "infeasible_cost": 50.0}
    assert DoubleIntegratorObstacles().identity() == {"horizon": 10, "n_obstacles": 3,
                                                      "infeasible_cost": 100.0}
