"""StepProblem's structure (objective, per-step constraint values, box) agrees with its cost."""

from __future__ import annotations

import numpy as np
import pytest

from nmpc_gap import SamplingMPC, control_sequence_space
from nmpc_gap.families import BicycleCorridor, DoubleIntegratorObstacles
from nmpc_gap.families.doorway import Doorway


@pytest.mark.parametrize("family", [Doorway(), BicycleCorridor(), DoubleIntegratorObstacles()])
def test_structure_matches_cost_and_margin(family):
    problem = family.sample(np.random.default_rng(3))
    Z = problem.space.sample(500, np.random.default_rng(4))
    f, G = problem.structure(Z)
    assert f.shape == (500,) and G.shape[0] == 500
    np.testing.assert_array_equal(G.min(axis=1), problem.margin(Z))
    J = problem.cost(Z)
    feasible = G.min(axis=1) >= 0
    np.testing.assert_array_equal(J[feasible], f[feasible])  # same arithmetic, same numbers
    assert np.all(J[~feasible] == problem.infeasible_cost)
    np.testing.assert_array_equal(problem.objective(Z), f)
    np.testing.assert_array_equal(problem.constraint_values(Z), G)
    low, high = problem.bounds()
    np.testing.assert_array_equal(low, problem.space.low)
    np.testing.assert_array_equal(high, problem.space.high)


def test_columns_per_step_and_per_rollout():
    H = 4
    per_step = lambda traj, Z: 1.0 - np.abs(traj[:, 1:, 0])  # noqa: E731  (n, H)
    per_rollout = lambda traj, Z: 0.5 - np.abs(Z).sum(axis=1)  # noqa: E731  (n,)
    mpc = SamplingMPC(lambda X, U: X + 0.1 * U, lambda traj, Z: (traj[:, 1:, 0] ** 2).sum(1),
                      control_sequence_space([-1.0], [1.0], H), horizon=H,
                      constraints=[per_step, per_rollout])
    problem = mpc.problem(np.zeros(1))
    Z = problem.space.sample(7, np.random.default_rng(0))
    G = problem.constraint_values(Z)
    assert G.shape == (7, H + 1)
    np.testing.assert_allclose(G[:, H], per_rollout(None, Z))


def test_no_constraints_gives_no_columns():
    mpc = SamplingMPC(lambda X, U: X + U, lambda traj, Z: (Z ** 2).sum(1),
                      control_sequence_space([-1.0], [1.0], 3), horizon=3)
    problem = mpc.problem(np.zeros(1))
    assert problem.constraint_values(np.zeros((5, 3))).shape == (5, 0)


def test_bounds_none_for_a_space_without_a_box():
    class Ball:
        dim = 2

        def sample(self, n, rng=None):
            return np.zeros((n, 2))

        def contains(self, x):
            return np.ones(len(x), dtype=bool)

    mpc = SamplingMPC(lambda X, U: X + U, lambda traj, Z: (Z ** 2).sum(1), Ball(), horizon=1)
    assert mpc.problem(np.zeros(2)).bounds() is None


def test_nan_constraint_raises_naming_it():
    mpc = SamplingMPC(lambda X, U: X + U, lambda traj, Z: (Z ** 2).sum(1),
                      control_sequence_space([-1.0], [1.0], 2), horizon=2,
                      constraints=[lambda traj, Z: np.full(len(Z), np.nan)])
    with pytest.raises(ValueError, match="NaN"):
        mpc.problem(np.zeros(1)).structure(np.zeros((3, 2)))
