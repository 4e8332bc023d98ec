"""A unicycle through a narrow doorway (issue 24's family: a narrow optimum in 16 dimensions).

The README's model and decision: state ``(x, y, heading)``, control ``(speed, turn rate)`` in
``[-1, 1] x [-2, 2]``, ``dt = 0.1``, the decision is the control sequence over ``H = 8`` steps
(``dz = 16``) and the cost is the mean distance of the predicted positions to the goal (m).
A wall of two discs of radius 0.5 centred at ``x = 0.45`` leaves a door of width
``w ~ U(0.10, 0.20)`` m at ``y_d ~ U(-0.25, 0.25)``; the start is ``(0, U(-0.2, 0.2))`` with
heading ``U(-0.6, 0.6)`` and the goal ``(1.2, U(-0.6, 0.6))`` lies behind the wall, so the
best plans squeeze through the door, a thin set that uniform samples rarely hit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.families.scenario import ScenarioFamily
from nmpc_gap.mpc.control_sequence import control_sequence_space
from nmpc_gap.mpc.sampling import SamplingMPC

__all__ = ["DT", "U_LOW", "U_HIGH", "unicycle", "to_goal", "clear_of_upper", "clear_of_lower",
           "Doorway"]

DT = 0.1  # s
U_LOW, U_HIGH = np.array([-1.0, -2.0]), np.array([1.0, 2.0])  # speed m/s, turn rate rad/s


def unicycle(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """The README's unicycle: state ``(x, y, heading)``, control ``(speed, turn rate)``."""
    th = X[:, 2]
    return X + DT * np.stack([U[:, 0] * np.cos(th), U[:, 0] * np.sin(th), U[:, 1]], axis=1)


def to_goal(traj: np.ndarray, Z: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """The README's cost: mean distance of the predicted positions to the goal (m)."""
    return np.linalg.norm(traj[:, 1:, :2] - params["goal"], axis=2).mean(axis=1)


def _clear_of(traj: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    return np.linalg.norm(traj[:, 1:, :2] - centre, axis=2) - radius


def clear_of_upper(traj: np.ndarray, Z: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """``(n, H)``: distance of each predicted position to the upper disc minus its radius."""
    return _clear_of(traj, params["upper"], params["radius"])


def clear_of_lower(traj: np.ndarray, Z: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """``(n, H)``: distance of each predicted position to the lower disc minus its radius."""
    return _clear_of(traj, params["lower"], params["radius"])


@dataclass(frozen=True)
class Doorway(ScenarioFamily):
    """The family: a drawn door, start and goal; the unicycle's step problem (module doc)."""

    horizon: int = 8
    wall_x: float = 0.45
    radius: float = 0.5
    door_width: tuple[float, float] = (0.10, 0.20)
    door_y: float = 0.25
    start_y: float = 0.2
    start_heading: float = 0.6
    goal_x: float = 1.2
    goal_y: float = 0.6
    infeasible_cost: float = 100.0

    name: ClassVar[str] = "unicycle-doorway"
    units: ClassVar[str] = "m"
    POSITIVE_INTS: ClassVar[tuple[str, ...]] = ("horizon",)
    POSITIVE_FLOATS: ClassVar[tuple[str, ...]] = ("radius", "infeasible_cost")

    def __post_init__(self) -> None:
        super().__post_init__()
        lo, hi = self.door_width
        if not 0.0 < lo <= hi:
            raise ValueError(f"door_width must be (low, high) with 0 < low <= high, got "
                             f"{self.door_width!r}")

    def controller(self, n_samples: int = 300, rng: Any = None) -> SamplingMPC:
        """The controller this family's certificates are for."""
        return SamplingMPC(
            unicycle, to_goal, control_sequence_space(U_LOW, U_HIGH, self.horizon),
            horizon=self.horizon, constraints=[clear_of_upper, clear_of_lower],
            n_samples=n_samples, infeasible_cost=self.infeasible_cost, rng=rng, nx=3, nu=2,
            identity=self.name,
        )

    def scenario(self, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
        """A drawn start state and the step's ``params`` (goal, the two discs)."""
        width = rng.uniform(*self.door_width)
        yd = rng.uniform(-self.door_y, self.door_y)
        x0 = np.array([0.0, rng.uniform(-self.start_y, self.start_y),
                       rng.uniform(-self.start_heading, self.start_heading)])
        offset = 0.5 * width + self.radius
        params = {
            "goal": np.array([self.goal_x, rng.uniform(-self.goal_y, self.goal_y)]),
            "upper": np.array([self.wall_x, yd + offset]),
            "lower": np.array([self.wall_x, yd - offset]),
            "radius": self.radius,
        }
        return x0, params
