"""A double integrator reaching a point around circular obstacles (waypoint MPC, PD policy).

The model (also ``examples/double_integrator_obstacles.py``'s): state ``(x, y, vx, vy)``,
control ``(ax, ay)``. The decision is a waypoint in a box around the robot (:func:`around`), a
PD law (:func:`pd_to_waypoint`) tracks it over the horizon, :func:`clearance` keeps every
predicted position clear of the circles and the cost is the predicted distance to the goal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.certify.spaces import Box
from nmpc_gap.families.scenario import ScenarioFamily
from nmpc_gap.mpc.sampling import SamplingMPC

__all__ = ["DT", "A_MAX", "MARGIN", "double_integrator", "pd_to_waypoint", "around",
           "clearance", "DoubleIntegratorObstacles"]

DT, A_MAX = 0.1, 1.0  # s, m/s^2 per axis
MARGIN = 0.05  # clearance kept from each circle, m


def double_integrator(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """State ``(x, y, vx, vy)``, control ``(ax, ay)``."""
    return np.concatenate([X[:, :2] + DT * X[:, 2:] + 0.5 * DT**2 * U, X[:, 2:] + DT * U], axis=1)


def pd_to_waypoint(X: np.ndarray, Z: np.ndarray, j: int) -> np.ndarray:
    """Acceleration toward the waypoint ``Z`` (n, 2) with damping, clipped to the input box."""
    return np.clip(2.0 * (Z - X[:, :2]) - 2.0 * X[:, 2:], -A_MAX, A_MAX)


def around(x: np.ndarray) -> Box:
    """Waypoints within 1 m of the robot in each axis."""
    return Box(x[:2] - 1.0, x[:2] + 1.0)


def clearance(traj: np.ndarray, Z: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """``(n, H)``: distance of each predicted position to the nearest circle, minus the margin."""
    d = np.linalg.norm(traj[:, 1:, None, :2] - params["centres"], axis=3) - params["radii"]
    return d.min(axis=2) - MARGIN


def to_goal(traj: np.ndarray, Z: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """Predicted distance to the goal at the end of the horizon, plus a little on the way."""
    d = np.linalg.norm(traj[:, 1:, :2] - params["goal"], axis=2)
    return d[:, -1] + 0.1 * d.mean(axis=1)


@dataclass(frozen=True)
class DoubleIntegratorObstacles(ScenarioFamily):
    """The family: a drawn goal, start velocity and circles between them; the waypoint problem.

    Scenario: the robot at the origin with velocity ``~ U(-0.3, 0.3)^2``; the goal at distance
    ``~ U(2, 4)`` in a direction ``~ U(-0.5, 0.5)`` rad; ``n_obstacles`` circles of radius
    ``~ U(0.25, 0.45)`` centred at ``t ~ U(0.3, 0.9)`` of the way to the goal, offset sideways by
    ``~ U(-0.5, 0.5)`` m (so the start is clear).
    """

    horizon: int = 10
    n_obstacles: int = 3
    infeasible_cost: float = 100.0

    name: ClassVar[str] = "double-integrator-obstacles"

    def controller(self, n_samples: int = 300, rng: Any = None) -> SamplingMPC:
        """The controller this family's certificates are for."""
        return SamplingMPC(
            double_integrator, to_goal, around, horizon=self.horizon, constraints=[clearance],
            policy=pd_to_waypoint, n_samples=n_samples, infeasible_cost=self.infeasible_cost,
            rng=rng, nx=4, nu=2, identity=self.name,
        )

    def scenario(self, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
        """A drawn start state and the step's ``params`` (goal, circles)."""
        m = self.n_obstacles
        dist, angle = rng.uniform(2.0, 4.0), rng.uniform(-0.5, 0.5)
        direction = np.array([np.cos(angle), np.sin(angle)])
        normal = np.array([-direction[1], direction[0]])
        t, side = rng.uniform(0.3, 0.9, m), rng.uniform(-0.5, 0.5, m)
        x0 = np.concatenate([np.zeros(2), rng.uniform(-0.3, 0.3, 2)])
        params = {
            "goal": dist * direction,
            "centres": (t * dist)[:, None] * direction + side[:, None] * normal,
            "radii": rng.uniform(0.25, 0.45, m),
        }
        return x0, params
