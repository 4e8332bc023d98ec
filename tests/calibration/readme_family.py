"""The README's family (section "Certify your own controller"), as written there, for tests."""

from __future__ import annotations

import numpy as np

from nmpc_gap import SamplingMPC, control_sequence_space

dt, H = 0.1, 8


def dynamics(X, U):
    th = X[:, 2]
    return X + dt * np.stack([U[:, 0] * np.cos(th), U[:, 0] * np.sin(th), U[:, 1]], axis=1)


def cost(traj, Z, params):
    return np.linalg.norm(traj[:, 1:, :2] - params["goal"], axis=2).mean(axis=1)


def clearance(traj, Z, params):
    return np.linalg.norm(traj[:, 1:, :2] - params["obstacle"], axis=2) - 0.3


def controller(n_samples=300, rng=None):
    return SamplingMPC(dynamics, cost, control_sequence_space([-1.0, -2.0], [1.0, 2.0], H),
                       horizon=H, constraints=[clearance], n_samples=n_samples, rng=rng)


class GoalPastObstacle:
    name = "unicycle-goal-obstacle"
    units = "m"

    def identity(self):
        return {"goal_box": 2.0, "clearance": 0.3}

    def scenario(self, rng):
        x0 = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        return x0, {"goal": rng.uniform(-2, 2, 2),
                    "obstacle": np.array([rng.uniform(0.5, 1.5), rng.uniform(-1, 1)])}

    def sample(self, rng):
        x0, params = self.scenario(rng)
        return controller().problem(x0, params=params)
