"""The line-of-sight rule of the waypoint MPC (a documented deviation from the paper, issue 15).

With ``MPCConfig(line_of_sight=True)`` (the default) a waypoint ``w`` is feasible only if the
straight segment from the robot's position ``p_k`` to ``w`` does not enter the open interior of
any static obstacle (:func:`nmpc_gap.arena.geometry.segment_enters` with
:data:`~nmpc_gap.arena.grid.EDGE_TOLERANCE`, obstacle cells as rectangles). A segment along an
obstacle's edge is free; one through a zero-width diagonal gap (two obstacle cells touching at a
corner) enters one of the cells unless it passes exactly through the corner point.

Why: the paper's feasibility checks the barrier only at the five rollout points (at most 3.3 cm
from the robot), while ``S`` is a shortest path from the *waypoint*, so a waypoint on the far side
of an obstacle corner can score as near the goal. Those slivers are the outlier class of the
NMPC gap distribution and most closed-loop truncations (REPRODUCTION.md, "The outlier class" and
"Closed loop"). ``line_of_sight=False`` is the paper's problem.
"""

from __future__ import annotations

import numpy as np

from nmpc_gap.arena import geometry
from nmpc_gap.arena.grid import EDGE_TOLERANCE
from nmpc_gap.arena.scene import Scene

__all__ = ["sight_blocked", "obstacle_boxes"]


def sight_blocked(scene: Scene, start: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
    """Bool (n,): the segment ``start -> waypoints[i]`` enters a static obstacle's interior."""
    W = np.asarray(waypoints, dtype=float)
    A = np.broadcast_to(np.asarray(start, dtype=float)[:2], W.shape)
    return geometry.segment_enters(A, W, scene.obstacle_regions, EDGE_TOLERANCE)


def obstacle_boxes(scene: Scene) -> np.ndarray:
    """``(k, 8)`` rows ``low_x, low_y, high_x, high_y`` and the same shrunk by
    :data:`EDGE_TOLERANCE`, for the compiled kernel's copy of :func:`sight_blocked` (grid scenes:
    every obstacle region is a rectangle)."""
    rows = []
    for s in scene.obstacle_regions:
        lo, hi = s.bounds
        if not isinstance(s, geometry.Rectangle):
            raise TypeError(f"the compiled line-of-sight test knows rectangles only, got {s!r}")
        # the same float operations as Rectangle.segment_enters: low + tol, high - tol
        slo, shi = np.array(s.low) + EDGE_TOLERANCE, np.array(s.high) - EDGE_TOLERANCE
        rows.append([*lo, *hi, *slo, *shi])
    return np.array(rows, dtype=float).reshape(-1, 8)
