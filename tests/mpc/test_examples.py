"""The examples in ``examples/`` run (with small sizes) and do what they say."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def load(name):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_bicycle_tracks_the_moving_goal_on_the_road(capsys):
    out = load("bicycle_control_sequence").main(steps=60, n_samples=150, seed=0)
    assert "median solve" in capsys.readouterr().out
    assert out["tracking_error"] < 0.25 * out["start_error"]
    assert out["road_margin"] >= 0.0 and out["fallbacks"] == 0
    assert out["solve_ms"] > 0


def test_double_integrator_reaches_the_goal_without_touching_a_circle(capsys):
    out = load("double_integrator_obstacles").main(steps=80, n_samples=100, seed=0)
    assert "median solve" in capsys.readouterr().out
    assert out["reached"] and out["steps"] < 80
    module = load("double_integrator_obstacles")
    assert out["closest_obstacle"] >= module.MARGIN - 1e-9 and out["fallbacks"] == 0


def test_waypoint_mpc_in_an_own_loop_waits_for_the_patrol_and_reaches_the_goal(capsys):
    module = load("waypoint_own_loop")
    out = module.main(steps=700, n_samples=100, seed=0)
    assert "median solve" in capsys.readouterr().out
    assert out["reached"] and not out["hit_wall"] and not out["collided"]
    assert out["closest_other"] >= module.COLLISION_DISTANCE
    # the patrol crosses the corridor's exit: the robot waited for it (> 1 s longer than the
    # ~14.2 s of a free corridor) instead of driving through
    free = module.PATROL_PHASE
    try:
        module.PATROL_PHASE = 0.1  # the patrol far from the exit when the robot passes
        unhindered = module.main(steps=700, n_samples=100, seed=0, verbose=False)
    finally:
        module.PATROL_PHASE = free
    assert out["seconds"] > unhindered["seconds"] + 1.0 and out["solve_ms"] > 0


@pytest.mark.parametrize("name", ["bicycle_control_sequence", "double_integrator_obstacles",
                                  "waypoint_own_loop"])
def test_examples_are_deterministic_for_a_seed(name):
    module = load(name)
    a, b = (module.main(steps=15, n_samples=50, seed=3, verbose=False) for _ in range(2))
    assert {k: v for k, v in a.items() if k != "solve_ms"} == \
        {k: v for k, v in b.items() if k != "solve_ms"}
