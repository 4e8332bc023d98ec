"""The uncontrolled robots of ``nmpc_gap/UnicycleGrid-v0``: a random walk over the free cells.

Each robot drives with the paper's Lyapunov waypoint controller
(:func:`nmpc_gap.arena.unicycle.lyapunov_control`): first to the centre of its own cell, then
repeatedly to the centre of a uniformly chosen 4-neighbouring non-obstacle cell (goal cells
included; not straight back unless it is a dead end), drawn when it arrives within
:data:`ARRIVAL_TOLERANCE` of the target. Its linear speed is clipped to a top speed and set to 0
while its heading is more than :data:`ALIGN_TOLERANCE` off the line to the target (forwards or
backwards: the controller also reverses), so it turns on the spot and then drives nearly straight.
A step that would leave the rectangle formed by its current and its target cell (or enter an
obstacle cell) is replaced by turning on the spot; that rectangle is convex and free, so the
robots never enter obstacle cells and never leave ``W``.

In a general scene (:mod:`nmpc_gap.arena.geometry`) the cells are those of its grid over its own
workspace, a cell is free when its rasterised :attr:`Scene.obstacle_mask` is 0, and a step into
an obstacle shape (which may cover part of a "free" cell) is replaced by turning on the spot as
well: the robots still never enter an obstacle or leave the workspace.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from nmpc_gap.arena.grid import EDGE_TOLERANCE, cell_bounds
from nmpc_gap.arena.scene import Scene
from nmpc_gap.arena.unicycle import ANGULAR_GAIN, LINEAR_GAIN, U_HIGH, U_LOW, pose_step

__all__ = ["ARRIVAL_TOLERANCE", "ALIGN_TOLERANCE", "CellRandomWalk"]

ARRIVAL_TOLERANCE: Final = 0.05
"""A robot within this distance (m) of its target cell centre picks a new target."""
ALIGN_TOLERANCE: Final = 0.3
"""A robot turns on the spot (v = 0) while its heading is more than this (rad) off the line to
its target, so it drives (nearly) straight between cell centres."""

_NEIGHBOURS: Final = ((1, 0), (-1, 0), (0, 1), (0, -1))
_SIN_ALIGN: Final = float(np.sin(ALIGN_TOLERANCE))
_V_LOW, _W_LOW = (float(u) for u in U_LOW)
_V_HIGH, _W_HIGH = (float(u) for u in U_HIGH)

Cell = tuple[int, int]


@functools.lru_cache(maxsize=64)
def _cells(grid_shape: tuple[int, int], low: tuple[float, float], high: tuple[float, float]
           ) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[Any, ...]]:
    """Cell corners ``(rows, cols, 2)`` of a ``grid_shape`` grid over the workspace
    ``[low, high]`` (:meth:`Scene.cell_bounds`) and, per cell, ``(low, high, centre)`` as float
    pairs."""
    rows, cols = grid_shape
    w_low, w_high = np.array(low), np.array(high)
    bounds = [cell_bounds(r, c, grid_shape, w_low, w_high) for r in range(rows)
              for c in range(cols)]
    lows = np.array([b[0] for b in bounds], dtype=np.float64).reshape(rows, cols, 2)
    highs = np.array([b[1] for b in bounds], dtype=np.float64).reshape(rows, cols, 2)
    centres = 0.5 * (lows + highs)
    per_cell = tuple(
        tuple((tuple(lows[r, c].tolist()), tuple(highs[r, c].tolist()),
               tuple(centres[r, c].tolist())) for c in range(cols))
        for r in range(rows))
    for arr in (lows, highs):
        arr.setflags(write=False)
    return lows, highs, per_cell


class CellRandomWalk:
    """The segments (from cell, to cell) the uncontrolled robots drive, and one step of them.

    Poses are lists ``[x, y, heading]`` of Python floats and one step does, robot by robot, the
    floating-point operations of :func:`~nmpc_gap.arena.unicycle.lyapunov_control` and
    :func:`~nmpc_gap.arena.unicycle.unicycle_step` (numpy's ``hypot`` and ``arctan2``, whose
    results may differ in the last bit from :mod:`math`'s).

    Args:
        grid_shape: ``(rows, cols)`` of the environment's grid.
        n_robots: number of uncontrolled robots.
    """

    def __init__(self, grid_shape: tuple[int, int], n_robots: int) -> None:
        self.grid_shape = grid_shape
        self.scene: Scene | None = None
        self.free = np.ones(grid_shape, dtype=bool)
        self.cell_lows = np.zeros((*grid_shape, 2))  # cell corners, [row, col] -> (x, y)
        self.cell_highs = np.zeros((*grid_shape, 2))
        self.segment_from: list[Cell] = [(0, 0)] * n_robots
        self.segment_to: list[Cell] = [(0, 0)] * n_robots
        self._free: list[list[bool]] = []
        self._per_cell: tuple[Any, ...] = ()

    def start(self, scene: Scene, positions: NDArray[np.float64]) -> None:
        """Begin in ``scene`` with the robots at ``positions`` ``(n, 2)``, each in its own cell."""
        self.scene = scene
        self.free = ~np.array(scene.obstacle_mask, dtype=bool)
        self._free = self.free.tolist()
        self.cell_lows, self.cell_highs, self._per_cell = _cells(
            self.grid_shape, tuple(scene.workspace_low.tolist()),
            tuple(scene.workspace_high.tolist()))
        cells = self._cells_of(positions.tolist())
        if any(not self._free[r][c] for r, c in cells):  # on an obstacle's edge: repair
            cells = [(int(r), int(c)) for r, c in self._start_cells(positions).tolist()]
        self.segment_from = list(cells)
        self.segment_to = list(cells)

    def _cells_of(self, points: list[list[float]]) -> list[Cell]:
        """:meth:`Scene.cell_index` of each point ``[x, y]`` (half-open cells, clipped)."""
        assert self.scene is not None
        rows, cols = self.grid_shape
        low_x, low_y = self.scene.workspace_low.tolist()
        w, h = self.scene.cell_size
        out = []
        for x, y in points:
            c = math.floor((x - low_x) / w)
            r = math.floor((y - low_y) / h)
            out.append((0 if r < 0 else (rows - 1 if r > rows - 1 else r),
                        0 if c < 0 else (cols - 1 if c > cols - 1 else c)))
        return out

    def _start_cells(self, points: NDArray[np.float64]) -> NDArray[np.intp]:
        """(row, col) ``(n, 2)`` of a non-obstacle cell whose closed bounds contain each point.

        ``Scene.cell_index`` uses half-open cells, so a robot on the edge between a free cell and
        an obstacle cell (free, as obstacles are open) may be indexed into the obstacle cell; the
        free cell on the other side of the edge is used instead.
        """
        assert self.scene is not None
        if points.shape[0] == 0:
            return np.zeros((0, 2), dtype=np.intp)
        rows, cols = self.scene.cell_index(points)
        cells = np.stack([np.asarray(rows, dtype=np.intp), np.asarray(cols, dtype=np.intp)], 1)
        n_rows, n_cols = self.grid_shape
        tol = EDGE_TOLERANCE
        for i in np.flatnonzero(~self.free[cells[:, 0], cells[:, 1]]):
            r0, c0 = int(cells[i, 0]), int(cells[i, 1])
            for r in (r0, r0 - 1, r0 + 1):
                for c in (c0, c0 - 1, c0 + 1):
                    if not (0 <= r < n_rows and 0 <= c < n_cols and self.free[r, c]):
                        continue
                    if np.all(points[i] >= self.cell_lows[r, c] - tol) and np.all(
                            points[i] <= self.cell_highs[r, c] + tol):
                        cells[i] = (r, c)
                        break
                else:
                    continue
                break
        return cells

    def _next_cell(self, current: Cell, previous: Cell, rng: np.random.Generator) -> Cell:
        """A uniformly drawn free 4-neighbour of ``current``, not ``previous`` unless forced."""
        rows, cols = self.grid_shape
        free = self._free
        r0, c0 = current
        options = []
        for dr, dc in _NEIGHBOURS:
            r, c = r0 + dr, c0 + dc
            if 0 <= r < rows and 0 <= c < cols and free[r][c]:
                options.append((r, c))
        if not options:  # an isolated free cell: stay at its centre
            return current
        forward = [cell for cell in options if cell != previous]
        choices = forward or options
        return choices[int(rng.integers(len(choices)))]

    def step(self, poses: list[list[float]], rng: np.random.Generator, queries: Any, *,
             max_speed: float, gain: float, dt: float) -> list[list[float]]:
        """The poses after one step of ``dt`` from ``poses``, new targets from ``rng``.

        ``queries.free(x, y)`` says whether a point is in the workspace and not in an obstacle
        (:mod:`nmpc_gap.envs.arena_queries`); ``max_speed`` clips the linear speed; ``gain``
        scales both controller gains.
        """
        assert self.scene is not None
        kv, kw = LINEAR_GAIN * gain, ANGULAR_GAIN * gain
        hypot, arctan2 = np.hypot, np.arctan2
        cos, sin, sqrt = math.cos, math.sin, math.sqrt
        per_cell = self._per_cell
        out = []
        for i, (px, py, heading) in enumerate(poses):
            start, target = self.segment_from[i], self.segment_to[i]
            tx, ty = per_cell[target[0]][target[1]][2]
            ex, ey = px - tx, py - ty
            if sqrt(ex * ex + ey * ey) <= ARRIVAL_TOLERANCE:  # arrived: draw the next cell
                start, target = target, self._next_cell(target, start, rng)
                self.segment_from[i], self.segment_to[i] = start, target
                tx, ty = per_cell[target[0]][target[1]][2]
                ex, ey = px - tx, py - ty
            parked = start == target and sqrt(ex * ex + ey * ey) <= ARRIVAL_TOLERANCE

            # lyapunov_control, then the top speed, the alignment rule and parking
            dx, dy = tx - px, ty - py
            dist = float(hypot(dx, dy))
            err = float(arctan2(dy, dx)) - heading
            sin_err = sin(err)
            v = kv * dist * cos(err)  # each clip is np.clip: maximum, then minimum
            v = (_V_HIGH if v > _V_HIGH else v) if v > _V_LOW else _V_LOW
            v = (max_speed if v > max_speed else v) if v > -max_speed else -max_speed
            omega = kw * dist * sin_err
            omega = (_W_HIGH if omega > _W_HIGH else omega) if omega > _W_LOW else _W_LOW
            if abs(sin_err) > _SIN_ALIGN:  # fwd or backwards (the bearing error is err)
                v = 0.0
            if parked:
                v = omega = 0.0

            mx, my, new_heading = pose_step(px, py, heading, v, omega, dt)

            # The rectangle spanned by the segment's two (equal or 4-adjacent, free) cells is
            # convex, so staying in it keeps the robot out of obstacle cells and inside W.
            (l0x, l0y), (h0x, h0y), _ = per_cell[start[0]][start[1]]
            (l1x, l1y), (h1x, h1y), _ = per_cell[target[0]][target[1]]
            if (min(l0x, l1x) <= mx <= max(h0x, h1x) and min(l0y, l1y) <= my <= max(h0y, h1y)
                    and queries.free(mx, my)):
                out.append([mx, my, new_heading])
            else:  # turn on the spot: the step with controls * (0, 1)
                out.append(list(pose_step(px, py, heading, v * 0.0, omega, dt)))
        return out
