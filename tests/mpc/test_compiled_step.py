"""The single MPC step in one compiled call (``waypoint_step.CompiledStep``) gives the answers of
the problem object's path: ``WaypointProblem.sample_costs``, ``result_from_costs`` with the
goal tie-break and ``WaypointProblem.control`` (issue 16)."""

from __future__ import annotations

import numpy as np
import pytest

from nmpc_gap import MPCConfig, PercentileMPC, sample_scene
from nmpc_gap.arena.unicycle import U_HIGH, U_LOW
from nmpc_gap.arena.waypoint import WaypointProblem, numba_kernels
from nmpc_gap.certify._validation import check_costs
from nmpc_gap.certify.percentile import result_from_costs

pytestmark = pytest.mark.skipif(numba_kernels() is None, reason="numba is not installed")


def reference(mpc: PercentileMPC, state, scene, others, vel, seed: int):
    """``(samples, costs, index, control, feasible)`` of the step through the problem object."""
    prob = WaypointProblem(scene, state, others, mpc.config, others_velocity=vel, kernel="numba")
    g = np.random.default_rng(seed)
    W, costs = prob.sample_costs(mpc.config.n_samples, g)
    res = result_from_costs(W, check_costs(costs, W.shape[0]), prob.tie_break)
    feasible = res.cost < mpc.config.infeasible_cost
    control = prob.control(res.x) if feasible else np.clip(prob.fallback_control(), U_LOW, U_HIGH)
    return W, costs, res.index, control, feasible


def states(scene, g: np.random.Generator, k: int):
    """Free poses: near and inside goal cells (ties at S = 0), at the workspace's edge (the
    clipped annulus) and anywhere."""
    out = []
    goals = [scene.cell_center(r, c) for r, c in scene.goals]
    while len(out) < k:
        kind = len(out) % 3
        if kind == 0:
            p = np.asarray(goals[len(out) % len(goals)]) + g.uniform(-0.3, 0.3, 2)
        elif kind == 1:
            p = g.uniform([-1.6, -1.2], [1.6, 1.2]) * 1.2
        else:
            p = g.uniform([-1.6, -1.2], [1.6, 1.2])
        p = np.clip(p, [-1.6, -1.2], [1.6, 1.2])
        if not scene.in_obstacle(p[None])[0]:
            out.append(np.array([*p, g.uniform(-np.pi, np.pi)]))
    return out


@pytest.mark.parametrize("line_of_sight", [True, False])
@pytest.mark.parametrize("prediction", ["static", "constant_velocity"])
def test_compiled_step_equals_the_problem_path(line_of_sight, prediction):
    cfg = MPCConfig(line_of_sight=line_of_sight, others_prediction=prediction)
    mpc = PercentileMPC(cfg)
    assert mpc.compiled_steps()[0] is not None  # the compiled step is the one tested
    g = np.random.default_rng(7)
    tied = clipped = 0
    seed = 0
    for s in range(12):
        scene = sample_scene(300 + s, n_others=1 + s % 3)
        m = len(scene.others)
        for state in states(scene, g, 12):
            others = np.array(scene.other_positions, dtype=float).reshape(m, 2)
            if seed % 2:  # an agent near the robot: the barrier is active
                others[0] = state[:2] + g.uniform(-0.25, 0.25, 2)
            vel = g.uniform(-0.2, 0.2, (m, 2))
            W, costs, index, control, feasible = reference(mpc, state, scene, others, vel, seed)
            sol = mpc.solve(state, scene, others, rng=seed, others_velocity=vel)
            np.testing.assert_array_equal(sol.result.samples, W)
            np.testing.assert_array_equal(sol.result.costs, costs)
            assert sol.result.index == index
            assert sol.feasible == feasible
            np.testing.assert_array_equal(sol.control, control)
            tied += int(np.count_nonzero(costs == costs.min()) > 1)
            clipped += int(np.any(np.abs(state[:2]) + cfg.r_max > [1.6, 1.2]))
            seed += 1
    assert tied >= 10 and clipped >= 10  # the tie-break and the clipped draw were exercised


def test_compiled_step_falls_back_like_the_problem_path():
    scene = sample_scene(5, n_others=3)
    p = np.array(scene.cell_center(*scene.goals[0]))
    state = np.array([*p, 0.3])
    ring = p + 0.06 * np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])  # boxed in by agents
    mpc = PercentileMPC(MPCConfig())
    W, costs, index, control, feasible = reference(mpc, state, scene, ring, None, 3)
    assert not feasible
    sol = mpc.solve(state, scene, ring, rng=3)
    assert sol.fallback and not sol.feasible
    np.testing.assert_array_equal(sol.control, control)
    np.testing.assert_array_equal(sol.waypoint, state[:2])
    np.testing.assert_array_equal(sol.result.costs, costs)


def test_reassigned_config_and_kernel_take_effect():
    scene = sample_scene(1)
    mpc = PercentileMPC(MPCConfig(n_samples=50))
    assert mpc.solve(scene.agent, scene, rng=0).result.n_samples == 50
    mpc.config = MPCConfig(n_samples=80)
    assert mpc.solve(scene.agent, scene, rng=0).result.n_samples == 80
    mpc.kernel = "bogus"
    with pytest.raises(ValueError, match="(backend|kernel) must be one of"):
        mpc.solve(scene.agent, scene, rng=0)
    with pytest.raises(ValueError, match="(backend|kernel) must be one of"):
        mpc.solve_batch([scene.agent], scene, rng=0)


def test_compiled_step_checks_its_input_as_the_problem_does():
    scene = sample_scene(2)
    mpc = PercentileMPC()
    for state, match in [((0.0, 0.0), "state must be a finite pose"),
                         ((0.0, np.nan, 0.0), "state must be a finite pose"),
                         ((5.0, 0.0, 0.0), "state must lie in the workspace W")]:
        with pytest.raises(ValueError, match=match):
            mpc.solve(state, scene)
        with pytest.raises(ValueError, match=match):
            WaypointProblem(scene, state)
    for bad in ([[np.inf, 0.0]], np.array([[0.0, 0.0], [np.nan, 0.0]]),
                np.array([[0.0, np.inf, 0.0]])):  # a list; arrays checked in the kernel
        with pytest.raises(ValueError, match="others must be finite"):
            mpc.solve(scene.agent, scene, bad)
        with pytest.raises(ValueError, match="others must be finite"):  # before the state's
            mpc.solve((5.0, 0.0, 0.0), scene, bad)
    with pytest.raises(ValueError, match="others_velocity must have shape"):
        PercentileMPC(MPCConfig(others_prediction="constant_velocity")).solve(
            scene.agent, scene, [[0.0, 0.0]], others_velocity=[[0.0, 0.0], [1.0, 1.0]])


def test_a_pickled_controller_drops_its_caches_and_steps_the_same():
    import pickle

    mpc = PercentileMPC(rng=3)
    scenes = [sample_scene(600 + s) for s in range(20)]
    for scene in scenes:
        mpc.solve(scene.agent, scene)
    copy = pickle.loads(pickle.dumps(mpc))
    assert copy._steps is None and len(pickle.dumps(mpc)) < 100_000
    a, b = mpc.solve(scenes[0].agent, scenes[0]), copy.solve(scenes[0].agent, scenes[0])
    np.testing.assert_array_equal(a.result.samples, b.result.samples)  # the generator's state
    np.testing.assert_array_equal(a.control, b.control)
