"""A kinematic bicycle in a corridor with moving circular obstacles (control-sequence MPC).

The model (also ``examples/bicycle_control_sequence.py``'s): state ``(x, y, heading, speed)``,
control ``(acceleration, steering angle)``. The decision is the control sequence
``Z = (a_0, delta_0, ..., a_{H-1}, delta_{H-1})`` drawn uniformly from ``U^H``
(:func:`~nmpc_gap.control_sequence_space`); the cost is the mean distance of the predicted
positions to a goal down the corridor plus a little effort; the constraints keep every predicted
position inside the corridor ``|y| <= half_width`` and clear of each obstacle, predicted at
constant velocity.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.families.scenario import ScenarioFamily
from nmpc_gap.mpc.control_sequence import control_sequence_space, control_sequences
from nmpc_gap.mpc.sampling import SamplingMPC

__all__ = ["DT", "WHEELBASE", "U_LOW", "U_HIGH", "bicycle", "BicycleCorridor"]

DT, WHEELBASE = 0.1, 0.3  # s, m
U_LOW, U_HIGH = np.array([-1.0, -0.5]), np.array([1.0, 0.5])  # acceleration m/s^2, steering rad


def bicycle(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """State ``(x, y, heading, speed)``, control ``(acceleration, steering angle)``."""
    px, py, th, v = X.T
    a, delta = U.T
    return np.column_stack([
        px + DT * v * np.cos(th),
        py + DT * v * np.sin(th),
        th + DT * v / WHEELBASE * np.tan(delta),
        np.clip(v + DT * a, -0.5, 1.5),
    ])


def _ahead(traj: np.ndarray) -> np.ndarray:
    """``(H, 1)``: the time of each predicted step."""
    return DT * np.arange(1, traj.shape[1])[:, None]


def to_goal(traj: np.ndarray, Z: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """Mean distance of the predicted positions to the goal, plus 0.01 x the effort."""
    distance = np.linalg.norm(traj[:, 1:, :2] - params["goal"], axis=2).mean(axis=1)
    effort = (control_sequences(Z, traj.shape[1] - 1) ** 2).sum(axis=(1, 2))
    return distance + 0.01 * effort


def in_corridor(traj: np.ndarray, Z: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """``(n, H)``: >= 0 while the predicted position stays in the corridor."""
    return params["half_width"] - np.abs(traj[:, 1:, 1])


def clear_of_obstacles(traj: np.ndarray, Z: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """``(n, H)``: distance to the nearest obstacle (predicted at constant velocity) minus its
    radius."""
    centres = params["centres"][None, :, :] + _ahead(traj)[:, :, None] * params["velocities"]
    d = np.linalg.norm(traj[:, 1:, None, :2] - centres[None], axis=3) - params["radii"]
    return d.min(axis=2)


@dataclass(frozen=True)
class BicycleCorridor(ScenarioFamily):
    """The family: a drawn start, goal and moving obstacles; the bicycle's step problem.

    Scenario: start ``(0, y0, heading, speed)`` with ``y0 ~ U(-0.4, 0.4)``, heading
    ``~ U(-0.3, 0.3)``, speed ``~ U(0.2, 1)``; goal ``(goal_distance, U(-0.5, 0.5))``;
    ``n_obstacles`` circles with centres ``x ~ U(0.8, 3.5)``, ``y ~ U(-half_width, half_width)``,
    radii ``~ U(0.15, 0.3)`` and velocities ``~ U(-obstacle_speed, obstacle_speed)^2``.
    """

    horizon: int = 8
    half_width: float = 1.0
    n_obstacles: int = 3
    obstacle_speed: float = 0.3
    goal_distance: float = 4.0
    infeasible_cost: float = 100.0

    name: ClassVar[str] = "bicycle-corridor"
    POSITIVE_FLOATS = ("half_width", "obstacle_speed", "goal_distance", "infeasible_cost")

    def controller(self, n_samples: int = 300, rng: Any = None) -> SamplingMPC:
        """The controller this family's certificates are for."""
        return SamplingMPC(
            bicycle, to_goal, control_sequence_space(U_LOW, U_HIGH, self.horizon),
            horizon=self.horizon, constraints=[in_corridor, clear_of_obstacles],
            n_samples=n_samples, infeasible_cost=self.infeasible_cost, rng=rng, nx=4, nu=2,
            params={"half_width": self.half_width}, identity=self.name,
        )

    def scenario(self, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
        """A drawn start state and the step's ``params`` (goal, obstacles)."""
        m = self.n_obstacles
        x0 = np.array([0.0, rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3), rng.uniform(0.2, 1)])
        params = {
            "goal": np.array([self.goal_distance, rng.uniform(-0.5, 0.5)]),
            "centres": np.column_stack([rng.uniform(0.8, 3.5, m),
                                        rng.uniform(-self.half_width, self.half_width, m)]),
            "radii": rng.uniform(0.15, 0.3, m),
            "velocities": rng.uniform(-self.obstacle_speed, self.obstacle_speed, (m, 2)),
        }
        return x0, params
