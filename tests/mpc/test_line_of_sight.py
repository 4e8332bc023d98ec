"""The line-of-sight rule (issue 15) and the exact shortcuts of the feasibility test (issue 16).

``MPCConfig(line_of_sight=True)`` (the default) makes a waypoint infeasible when the segment from
the robot to it enters an obstacle; the numpy path, the numba kernel and the generic
``SamplingMPC`` form agree on it. The feasibility test skips checks that cannot fail (an
obstacle, a wall or another robot out of the rollout's reach): the answer must be that of the
full formula, also right at the reach's edge.
"""

from __future__ import annotations

import numpy as np
import pytest

from nmpc_gap import MPCConfig, PercentileMPC, Scene, WaypointProblem, sample_scene
from nmpc_gap.arena.scene import barrier
from nmpc_gap.arena.unicycle import U_HIGH
from nmpc_gap.arena.visibility import sight_blocked
from nmpc_gap.arena.waypoint import numba_kernels

KERNELS = ["numpy"] + (["numba"] if numba_kernels() is not None else [])

# two obstacle cells touching at the corner (0, 0.24): (2, 3) = [-0.4, 0] x [-0.24, 0.24] and
# (3, 4) = [0, 0.4] x [0.24, 0.72]; the robot is above the first, left of the second
DIAGONAL = Scene(obstacles=((2, 3), (3, 4)), goals=((2, 7),), agent=(-0.06, 0.30, 0.0),
                 others=())
ACROSS = np.array([[0.06, 0.17]])  # on the goal side of the diagonal gap, 0.18 m away
IN_SIGHT = np.array([[-0.2, 0.45]])


def full_feasible(prob: WaypointProblem, W: np.ndarray) -> np.ndarray:
    """Every test of WaypointProblem.feasible on every waypoint, nothing skipped."""
    h = barrier(prob.rollout(W), prob.scene, prob._others_at, prob.config.barrier_margin)
    ok = np.all(h >= 0.0, axis=0) & ~prob.scene.in_obstacle(W)
    if prob.config.line_of_sight:
        ok &= ~sight_blocked(prob.scene, prob.state, W)
    return ok


@pytest.mark.parametrize("kernel", KERNELS)
def test_a_waypoint_across_a_diagonal_gap_is_infeasible_only_with_the_rule(kernel):
    for los, expected in ((False, True), (True, False)):
        prob = WaypointProblem(DIAGONAL, DIAGONAL.agent, config=MPCConfig(line_of_sight=los),
                               kernel=kernel)
        assert prob.feasible(ACROSS).tolist() == [expected]
        assert prob.feasible(IN_SIGHT).tolist() == [True]
        assert prob.cost(ACROSS)[0] == (100.0 if los else prob.field(ACROSS)[0])


def test_sight_along_an_obstacle_edge_is_free_and_through_it_is_blocked():
    on_edge = np.array([-0.2, 0.24])  # the top edge of cell (2, 3), towards a free cell
    assert sight_blocked(DIAGONAL, on_edge, [[-0.35, 0.24]]).tolist() == [False]
    assert sight_blocked(DIAGONAL, on_edge, [[-0.3, 0.1]]).tolist() == [True]
    assert sight_blocked(DIAGONAL, DIAGONAL.agent, ACROSS).tolist() == [True]


def edge_states(seed: int):
    """States whose reach ends just inside / outside a wall, an obstacle or another robot."""
    g = np.random.default_rng(seed)
    reach = 5 * float(U_HIGH[0]) * 0.033  # H v_max dt of the default model
    for s in range(30):
        scene = sample_scene(500 + s, n_others=1)
        for eps in (-1e-7, 1e-7, -2e-3, -5e-3, -8e-3, -12e-3):
            # near the left wall
            y = g.uniform(-1.1, 1.1)
            yield scene, np.array([-1.6 + reach + eps, y, g.uniform(-3, 3)]), None
            # near an obstacle cell's left edge (if that point is free)
            r, c = scene.obstacles[s % len(scene.obstacles)]
            lo, _ = scene.cell_bounds(r, c)
            p = np.array([lo[0] - reach - eps, lo[1] + g.uniform(0.0, 0.48)])
            if scene.in_workspace(p[None])[0] and not scene.in_obstacle(p[None])[0]:
                yield scene, np.array([*p, g.uniform(-3, 3)]), None
            # another robot at the barrier margin plus the reach
            q = g.uniform([-1.2, -0.8], [1.2, 0.8])
            if not scene.in_obstacle(q[None])[0]:
                other = q + (0.18 + reach + eps) * np.array([1.0, 0.0])
                yield scene, np.array([*q, g.uniform(-3, 3)]), other[None]


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("los", [False, True])
def test_skipped_checks_never_change_the_answer(kernel, los):
    cfg = MPCConfig(line_of_sight=los)
    g = np.random.default_rng(3)
    n = 0
    for scene, state, others in edge_states(0):
        prob = WaypointProblem(scene, state, others, cfg, kernel=kernel)
        W = prob.space.sample(400, g)
        np.testing.assert_array_equal(prob.feasible(W), full_feasible(prob, W))
        n += 1
    assert n > 200


@pytest.mark.parametrize("los", [False, True])
def test_numpy_and_numba_agree_with_the_rule(los):
    if numba_kernels() is None:
        pytest.skip("numba is not installed")
    cfg = MPCConfig(line_of_sight=los, others_prediction="constant_velocity")
    a, b = PercentileMPC(cfg, kernel="numpy"), PercentileMPC(cfg, kernel="numba")
    g = np.random.default_rng(0)
    for s in range(40):
        scene = sample_scene(2000 + s, n_others=2)
        for _ in range(5):
            p = g.uniform([-1.6, -1.2], [1.6, 1.2])
            if scene.in_obstacle(p[None])[0]:
                continue
            x = np.array([*p, g.uniform(-3, 3)])
            vel = g.uniform(-0.3, 0.3, (2, 2))
            sa = a.solve(x, scene, rng=s, others_velocity=vel)
            sb = b.solve(x, scene, rng=s, others_velocity=vel)
            np.testing.assert_array_equal(sa.result.samples, sb.result.samples)
            np.testing.assert_array_equal(sa.result.costs, sb.result.costs)
            np.testing.assert_array_equal(sa.control, sb.control)


@pytest.mark.parametrize("kernel", KERNELS)
def test_sample_costs_is_the_space_sample_then_the_cost(kernel):
    for s in range(20):
        scene = sample_scene(s)
        for corner in (False, True):  # the clipped annulus near W's corner, and the free one
            x = np.array([-1.55, -1.15, 0.3]) if corner else np.array([*scene.agent[:2], 0.3])
            if scene.in_obstacle(x[None, :2])[0]:
                continue
            prob = WaypointProblem(scene, x, kernel=kernel)
            W, costs = prob.sample_costs(300, np.random.default_rng(s))
            W2 = prob.space.sample(300, np.random.default_rng(s))
            np.testing.assert_array_equal(W, W2)
            np.testing.assert_array_equal(costs, prob.cost(W2))
