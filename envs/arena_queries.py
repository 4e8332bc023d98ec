"""The arena queries of one environment step, for one point at a time, on Python floats.

One step of ``nmpc_gap/UnicycleGrid-v0`` asks a handful of questions about single points (is
the robot in ``W``, in an obstacle, in a goal; ``S`` and the barrier there). The numpy functions
that answer them for arrays cost microseconds per call on a 2-element array, so
:class:`GridQueries` answers them for a grid scene with the default radii with the same
floating-point operations in the same order on Python floats, from per-scene data built once per
episode: :meth:`Scene.in_workspace`, :meth:`Scene.in_obstacle`, :meth:`Scene.in_goal`,
:meth:`DistanceField.__call__`, :func:`~nmpc_gap.arena.scene.nearest_distance` and
:func:`~nmpc_gap.arena.scene.barrier` (tested equal, number for number). Any other scene gets
:class:`ArrayQueries`, which calls those numpy functions. :func:`wrap` is
:func:`~nmpc_gap.arena.unicycle.wrap_angle` for one float.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nmpc_gap.arena.grid import EDGE_TOLERANCE, WORKSPACE_LOW, cell_size
from nmpc_gap.arena.scene import BARRIER_MARGIN, BARRIER_OBSTACLE_VALUE, Scene, barrier
from nmpc_gap.arena.unicycle import COLLISION_DISTANCE, wrap_heading

__all__ = ["GridQueries", "ArrayQueries", "queries_for", "wrap_heading"]


class ArrayQueries:
    """The queries through the numpy functions (any scene, any radii, any distance field)."""

    def __init__(self, scene: Scene, field: Any) -> None:
        self.scene = scene
        self.field = field
        low, high = scene.workspace_low.tolist(), scene.workspace_high.tolist()
        self.low_x, self.low_y = low
        self.high_x, self.high_y = high
        self.collision_distances = scene.collision_distances().tolist()

    def locate(self, x: float, y: float) -> tuple[bool, bool, bool]:
        """``(in_workspace, in_obstacle, in_goal)`` of the point ``(x, y)``."""
        point = np.array([[x, y]])
        scene = self.scene
        return (bool(scene.in_workspace(point)[0]), bool(scene.in_obstacle(point)[0]),
                bool(scene.in_goal(point)[0]))

    def free(self, x: float, y: float) -> bool:
        """``(x, y)`` is in the workspace and not in an obstacle."""
        point = np.array([[x, y]])
        return bool(self.scene.in_workspace(point)[0]) and not bool(
            self.scene.in_obstacle(point)[0])

    def distance(self, x: float, y: float) -> float:
        """``S`` at ``(x, y)``."""
        return float(np.asarray(self.field(np.array([[x, y]])), dtype=np.float64)[0])

    def barrier(self, x: float, y: float, others: list[list[float]], nearest: float,
                blocked: bool) -> float:
        """``h`` at ``(x, y)`` with the uncontrolled robots at ``others`` (rows x, y, heading);
        ``nearest`` (the distance to the nearest of them) and ``blocked`` (in an obstacle or
        outside the workspace) are what :meth:`locate` and :func:`nearest` said of the point."""
        positions = np.array([o[:2] for o in others], dtype=np.float64).reshape(-1, 2)
        return float(barrier(np.array([[x, y]]), self.scene, positions)[0])


class GridQueries(ArrayQueries):
    """The queries of a grid scene with the default radii (and its cell-aligned ``S``) on floats."""

    def __init__(self, scene: Scene, field: Any) -> None:
        super().__init__(scene, field)
        pad_obs, pad_goal = scene.padded_masks
        self._blocked = pad_obs.tolist()
        self._goal = pad_goal.tolist()
        self._rows, self._cols = scene.grid_shape
        w, h = cell_size(scene.grid_shape)
        self._w, self._h = w, h
        self._grid_x, self._grid_y = WORKSPACE_LOW.tolist()  # grid.probe_indices uses W
        self._tol_x, self._tol_y = EDGE_TOLERANCE / w, EDGE_TOLERANCE / h
        xs, ys = field.xs, field.ys
        self._nx, self._ny = int(xs.size), int(ys.size)
        x0, y0, x1, y1 = xs[0], ys[0], xs[-1], ys[-1]
        self._sx = float((self._nx - 1) / (x1 - x0))
        self._sy = float((self._ny - 1) / (y1 - y0))
        self._x0, self._y0, self._x1, self._y1 = float(x0), float(y0), float(x1), float(y1)
        self._values = field.values.ravel()
        self._diagonal = float(scene.workspace_diagonal)

    def _probes(self, x: float, y: float) -> tuple[int, int, int, int]:
        """:func:`nmpc_gap.arena.grid.probe_indices` of one point (finite coordinates)."""
        ux = (x - self._grid_x) / self._w
        uy = (y - self._grid_y) / self._h
        cols, rows = self._cols, self._rows
        c_lo = math.floor(ux - self._tol_x)
        c_lo = -1 if c_lo < -1 else (cols if c_lo > cols else c_lo)
        c_hi = math.floor(ux + self._tol_x)
        c_hi = -1 if c_hi < -1 else (cols if c_hi > cols else c_hi)
        r_lo = math.floor(uy - self._tol_y)
        r_lo = -1 if r_lo < -1 else (rows if r_lo > rows else r_lo)
        r_hi = math.floor(uy + self._tol_y)
        r_hi = -1 if r_hi < -1 else (rows if r_hi > rows else r_hi)
        return r_lo + 1, r_hi + 1, c_lo + 1, c_hi + 1

    def locate(self, x: float, y: float) -> tuple[bool, bool, bool]:
        inside = self.low_x <= x <= self.high_x and self.low_y <= y <= self.high_y
        r_lo, r_hi, c_lo, c_hi = self._probes(x, y)
        low, high = self._blocked[r_lo], self._blocked[r_hi]
        obstacle = inside and low[c_lo] and low[c_hi] and high[c_lo] and high[c_hi]
        low, high = self._goal[r_lo], self._goal[r_hi]
        return inside, obstacle, low[c_lo] or low[c_hi] or high[c_lo] or high[c_hi]

    def free(self, x: float, y: float) -> bool:
        if not (self.low_x <= x <= self.high_x and self.low_y <= y <= self.high_y):
            return False
        r_lo, r_hi, c_lo, c_hi = self._probes(x, y)
        low, high = self._blocked[r_lo], self._blocked[r_hi]
        return not (low[c_lo] and low[c_hi] and high[c_lo] and high[c_hi])

    def distance(self, x: float, y: float) -> float:
        """``S`` at ``(x, y)``: :meth:`DistanceField.__call__` (bilinear, clipped to ``W``)."""
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError("points must be finite (got NaN or inf)")
        x0, x1, y0, y1 = self._x0, self._x1, self._y0, self._y1
        u = ((x1 if x > x1 else x) if x > x0 else x0) - x0  # maximum, then minimum
        u *= self._sx
        v = ((y1 if y > y1 else y) if y > y0 else y0) - y0
        v *= self._sy
        nx = self._nx
        i = min(int(u), nx - 2)
        j = min(int(v), self._ny - 2)
        u -= i
        v -= j
        f = j * nx + i
        item = self._values.item
        v00, v10, v01, v11 = item(f), item(f + 1), item(f + nx), item(f + nx + 1)
        lower = v00 + u * (v10 - v00)
        upper = v01 + u * (v11 - v01)
        return lower + v * (upper - lower)

    def barrier(self, x: float, y: float, others: list[list[float]], nearest: float,
                blocked: bool) -> float:
        """``h``: ``sqrt(min d^2) - margin`` is ``nearest - margin`` (the square root is
        monotone, so ``sqrt(min d^2) = min sqrt(d^2)``)."""
        if blocked:
            return BARRIER_OBSTACLE_VALUE
        if not others:
            return self._diagonal
        return nearest - BARRIER_MARGIN


def nearest(x: float, y: float, others: list[list[float]]) -> float:
    """:func:`~nmpc_gap.arena.scene.nearest_distance` from ``(x, y)`` to the rows of
    ``others`` (``inf`` without any)."""
    best = math.inf
    for o in others:
        dx = o[0] - x
        dy = o[1] - y
        d = math.sqrt(dx * dx + dy * dy)
        if d < best:
            best = d
    return best


def agent_collision(queries: ArrayQueries, x: float, y: float, others: list[list[float]],
                    nearest_other: float) -> bool:
    """The controlled robot at ``(x, y)`` touches an uncontrolled one (closer than the sum of
    their radii; ``COLLISION_DISTANCE`` with the default radii)."""
    if queries.scene.has_default_radii:
        return nearest_other < COLLISION_DISTANCE
    for o, limit in zip(others, queries.collision_distances, strict=True):
        dx = o[0] - x
        dy = o[1] - y
        if math.sqrt(dx * dx + dy * dy) < limit:
            return True
    return False


def queries_for(scene: Scene, field: Any) -> ArrayQueries:
    """:class:`GridQueries` for a grid scene with the default radii and its cell-aligned ``S``,
    else :class:`ArrayQueries`."""
    if (type(scene) is Scene and scene.is_grid and scene.has_default_radii
            and getattr(field, "free_nodes", None) is None and field.spacing is None):
        return GridQueries(scene, field)
    return ArrayQueries(scene, field)
