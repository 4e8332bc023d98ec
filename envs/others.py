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

from typing import Final

import numpy as np
from numpy.typing import NDArray

from nmpc_gap.arena.grid import EDGE_TOLERANCE
from nmpc_gap.arena.scene import Scene
from nmpc_gap.arena.unicycle import ANGULAR_GAIN, LINEAR_GAIN, lyapunov_control, unicycle_step

__all__ = ["ARRIVAL_TOLERANCE", "ALIGN_TOLERANCE", "CellRandomWalk"]

ARRIVAL_TOLERANCE: Final = 0.05
"""A robot within this distance (m) of its target cell centre picks a new target."""
ALIGN_TOLERANCE: Final = 0.3
"""A robot turns on the spot (v = 0) while its heading is more than this (rad) off the line to
its target, so it drives (nearly) straight between cell centres."""

_NEIGHBOURS: Final = ((1, 0), (-1, 0), (0, 1), (0, -1))


class CellRandomWalk:
    """The segments (from cell, to cell) the uncontrolled robots drive, and one step of them.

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
        self.segment_from = np.zeros((n_robots, 2), dtype=np.intp)
        self.segment_to = np.zeros((n_robots, 2), dtype=np.intp)

    def start(self, scene: Scene, positions: NDArray[np.float64]) -> None:
        """Begin in ``scene`` with the robots at ``positions`` ``(n, 2)``, each in its own cell."""
        self.scene = scene
        self.free = ~np.array(scene.obstacle_mask, dtype=bool)
        rows, cols = self.grid_shape
        bounds = [scene.cell_bounds(r, c) for r in range(rows) for c in range(cols)]
        self.cell_lows = np.array([b[0] for b in bounds], dtype=np.float64).reshape(rows, cols, 2)
        self.cell_highs = np.array([b[1] for b in bounds], dtype=np.float64).reshape(rows, cols, 2)
        cells = self._start_cells(positions)
        self.segment_from = cells.copy()
        self.segment_to = cells.copy()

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

    def _centres(self, cells: NDArray[np.intp]) -> NDArray[np.float64]:
        """Centres ``(n, 2)`` of the cells ``(n, 2)`` given as (row, col)."""
        r, c = cells[:, 0], cells[:, 1]
        return 0.5 * (self.cell_lows[r, c] + self.cell_highs[r, c])

    def _next_cell(self, current: NDArray[np.intp], previous: NDArray[np.intp],
                   rng: np.random.Generator) -> NDArray[np.intp]:
        """A uniformly drawn free 4-neighbour of ``current``, not ``previous`` unless forced."""
        rows, cols = self.grid_shape
        options = []
        for dr, dc in _NEIGHBOURS:
            r, c = int(current[0]) + dr, int(current[1]) + dc
            if 0 <= r < rows and 0 <= c < cols and self.free[r, c]:
                options.append((r, c))
        if not options:  # an isolated free cell: stay at its centre
            return current.copy()
        forward = [cell for cell in options if cell != (int(previous[0]), int(previous[1]))]
        choices = forward or options
        return np.array(choices[int(rng.integers(len(choices)))], dtype=np.intp)

    def _advance_targets(self, positions: NDArray[np.float64], rng: np.random.Generator) -> None:
        """Robots that arrived at their target cell's centre draw the next cell."""
        targets = self._centres(self.segment_to)
        arrived = np.linalg.norm(positions - targets, axis=1) <= ARRIVAL_TOLERANCE
        for i in np.flatnonzero(arrived):
            following = self._next_cell(self.segment_to[i], self.segment_from[i], rng)
            self.segment_from[i] = self.segment_to[i]
            self.segment_to[i] = following

    def step(self, poses: NDArray[np.float64], rng: np.random.Generator, *, max_speed: float,
             gain: float, dt: float) -> NDArray[np.float64]:
        """The poses ``(n, 3)`` after one step of ``dt`` from ``poses``, new targets from ``rng``.

        ``max_speed`` clips the linear speed; ``gain`` scales both controller gains.
        """
        assert self.scene is not None
        old = poses
        self._advance_targets(old[:, :2], rng)
        targets = self._centres(self.segment_to)
        parked = np.all(self.segment_from == self.segment_to, axis=1) & (
            np.linalg.norm(old[:, :2] - targets, axis=1) <= ARRIVAL_TOLERANCE)

        controls = np.array(lyapunov_control(old, targets, linear_gain=LINEAR_GAIN * gain,
                                             angular_gain=ANGULAR_GAIN * gain),
                            dtype=np.float64).reshape(-1, 2)
        controls[:, 0] = np.clip(controls[:, 0], -max_speed, max_speed)
        offset = targets - old[:, :2]
        bearing_error = np.arctan2(offset[:, 1], offset[:, 0]) - old[:, 2]
        misaligned = np.abs(np.sin(bearing_error)) > np.sin(ALIGN_TOLERANCE)  # fwd or backwards
        controls[misaligned, 0] = 0.0
        controls[parked] = 0.0
        moved = np.asarray(unicycle_step(old, controls, dt), dtype=np.float64)
        turned = np.asarray(unicycle_step(old, controls * np.array([0.0, 1.0]), dt),
                            dtype=np.float64)

        # The rectangle spanned by the segment's two (equal or 4-adjacent, free) cells is convex,
        # so staying in it keeps the robot out of obstacle cells and inside W.
        (r0, c0), (r1, c1) = self.segment_from.T, self.segment_to.T
        box_low = np.minimum(self.cell_lows[r0, c0], self.cell_lows[r1, c1])
        box_high = np.maximum(self.cell_highs[r0, c0], self.cell_highs[r1, c1])
        position = moved[:, :2]
        safe = (np.all((position >= box_low) & (position <= box_high), axis=1)
                & np.asarray(self.scene.in_workspace(position), dtype=bool)
                & ~np.asarray(self.scene.in_obstacle(position), dtype=bool))
        return np.where(safe[:, None], moved, turned)
