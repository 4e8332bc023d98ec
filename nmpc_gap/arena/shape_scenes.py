"""A random distribution of general scenes: rectangles, circles and goal points in any workspace.

:class:`ShapeSceneDistribution` is the general-geometry counterpart of the paper's
:class:`~nmpc_gap.arena.scene.SceneDistribution`: each draw places ``n_rectangles`` axis-aligned
rectangles and ``n_circles`` circles uniformly in the workspace (sizes uniform in the given
ranges, centres uniform), ``n_goals`` goal :class:`~nmpc_gap.arena.geometry.Point` s and the
agents uniformly in free space (headings uniform), and keeps the scene when a goal is reachable
from the controlled agent (``S`` at its start below the unreachable value of the general
lattice, :mod:`nmpc_gap.arena.lattice`). Rejection over whole scenes, so a draw is uniform over
the scenes satisfying the rules. Its :meth:`~ShapeSceneDistribution.to_dict` goes into an
MPC's certified configuration like the paper's distribution does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.arena.distance_field import distance_field
from nmpc_gap.arena.geometry import Circle, Point, Rectangle, in_union_interior
from nmpc_gap.arena.grid import (
    EDGE_TOLERANCE,
    GRID_SHAPE,
    WORKSPACE_HIGH,
    WORKSPACE_LOW,
    check_grid_shape,
)
from nmpc_gap.arena.scene import Scene, SceneDistribution
from nmpc_gap.arena.scene_fields import DistributionDict
from nmpc_gap.arena.unicycle import ROBOT_RADIUS
from nmpc_gap.certify._validation import (
    as_generator,
    check_nonnegative_float,
    check_positive_float,
    check_positive_int,
)

__all__ = ["ShapeSceneDistribution", "distribution_from_dict"]


def _range(name: str, value: Any) -> tuple[float, float]:
    if not isinstance(value, tuple | list) or len(value) != 2:
        raise ValueError(f"{name} must be a pair (low, high), got {value!r}")
    lo = check_positive_float(f"{name}[0]", value[0])
    hi = check_positive_float(f"{name}[1]", value[1])
    if lo > hi:
        raise ValueError(f"{name} must have low <= high, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class ShapeSceneDistribution(DistributionDict):
    """Random general scenes (see the module docstring); ``sample(rng)`` draws one."""

    KIND: ClassVar[str] = "nmpc_gap.ShapeSceneDistribution"

    workspace: tuple[tuple[float, float], tuple[float, float]] = (
        tuple(WORKSPACE_LOW.tolist()), tuple(WORKSPACE_HIGH.tolist()))  # fmt: skip
    """``(low, high)`` corners of the workspace (default the paper's ``W``)."""
    n_rectangles: int = 3
    rectangle_size: tuple[float, float] = (0.2, 0.6)
    """Range of each rectangle's width and height (m), drawn independently."""
    n_circles: int = 3
    circle_radius: tuple[float, float] = (0.1, 0.3)
    n_goals: int = 1
    goal_tolerance: float = 0.1
    """Tolerance radius (m) of the goal points."""
    n_others: int = 1
    agent_radius: float = ROBOT_RADIUS
    other_radius: float = ROBOT_RADIUS
    grid_shape: tuple[int, int] = GRID_SHAPE
    """Grid of the environment's mask observation (a rasterisation of the shapes)."""
    max_tries: int = 1000

    def __post_init__(self) -> None:
        ws = Rectangle(*self.workspace)  # checks low < high
        object.__setattr__(self, "workspace", (ws.low, ws.high))
        object.__setattr__(self, "rectangle_size", _range("rectangle_size", self.rectangle_size))
        object.__setattr__(self, "circle_radius", _range("circle_radius", self.circle_radius))
        object.__setattr__(self, "grid_shape", check_grid_shape(self.grid_shape))
        for name in ("n_rectangles", "n_circles", "n_others"):
            check_positive_int(name, getattr(self, name), minimum=0)
        check_positive_int("n_goals", self.n_goals)
        check_positive_int("max_tries", self.max_tries)
        check_positive_float("goal_tolerance", self.goal_tolerance)
        check_nonnegative_float("agent_radius", self.agent_radius)
        check_nonnegative_float("other_radius", self.other_radius)

    def sample(self, rng: int | np.random.Generator | None = None) -> Scene:
        """One scene, everything drawn from ``rng``; a ``RuntimeError`` if none satisfying the
        rules was drawn in ``max_tries`` attempts."""
        g = as_generator(rng)
        low, high = np.array(self.workspace[0]), np.array(self.workspace[1])
        for _ in range(self.max_tries):
            scene = self._draw(g, low, high)
            if scene is not None:
                return scene
        raise RuntimeError(
            f"no scene with a reachable goal was found in max_tries={self.max_tries} attempts "
            f"with {self.n_rectangles} rectangles and {self.n_circles} circles"
        )

    def _draw(self, g: np.random.Generator, low: np.ndarray, high: np.ndarray) -> Scene | None:
        size = g.uniform(*self.rectangle_size, size=(self.n_rectangles, 2))
        centre = g.uniform(low, high, size=(self.n_rectangles, 2))
        rects = [Rectangle(tuple((c - s / 2).tolist()), tuple((c + s / 2).tolist()))
                 for c, s in zip(centre, size, strict=True)]
        radius = g.uniform(*self.circle_radius, size=self.n_circles)
        centre = g.uniform(low, high, size=(self.n_circles, 2))
        circles = [Circle(tuple(c.tolist()), float(r)) for c, r in zip(centre, radius, strict=True)]
        shapes = rects + circles
        n_points = self.n_goals + 1 + self.n_others
        points = g.uniform(low, high, size=(n_points, 2))
        headings = 2.0 * math.pi * g.random(1 + self.n_others)
        if np.any(in_union_interior(points, shapes, low, high, EDGE_TOLERANCE)):
            return None
        goals = [Point(tuple(p.tolist()), self.goal_tolerance) for p in points[: self.n_goals]]
        poses = [(*p.tolist(), float(h))
                 for p, h in zip(points[self.n_goals:], headings, strict=True)]
        try:
            scene = Scene(obstacles=(), goals=(), agent=poses[0], others=poses[1:],
                          grid_shape=self.grid_shape,
                          workspace=Rectangle(tuple(low.tolist()), tuple(high.tolist())),
                          obstacle_shapes=shapes, goal_shapes=goals,
                          agent_radius=self.agent_radius,
                          other_radii=[self.other_radius] * self.n_others)
            field = distance_field(scene)
        except ValueError:  # e.g. a goal point with no free lattice node near it
            return None
        if float(field(np.array([poses[0][:2]]))[0]) >= field.unreachable_value:
            return None
        return scene


def distribution_from_dict(data: dict[str, Any]) -> SceneDistribution | ShapeSceneDistribution:
    """The scene distribution a ``to_dict`` describes, by its ``kind`` (a grid
    :class:`~nmpc_gap.arena.scene.SceneDistribution` when it names none)."""
    kinds = {"nmpc_gap.SceneDistribution": SceneDistribution,
             "nmpc_gap.ShapeSceneDistribution": ShapeSceneDistribution}
    kind = data.get("kind", "nmpc_gap.SceneDistribution") if isinstance(data, dict) else None
    if kind not in kinds:
        raise ValueError(f"unknown scene distribution kind {kind!r}; expected one of "
                         f"{sorted(kinds)}")
    return kinds[kind].from_dict(data)
