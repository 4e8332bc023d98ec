"""The numpy feasibility test of the waypoint MPC's built-in model on a grid scene.

:meth:`WaypointProblem.feasible <nmpc_gap.arena.waypoint_problem.WaypointProblem.feasible>`
without numba: :func:`grid_reach` says which of its tests can fail at the robot's state (walls,
obstacle cells, other agents, the waypoint itself; the numba kernel's bounds), and only those
are computed: :func:`rollout_safe` (the barrier along the rollout as booleans) and
:func:`clear_sight_blocked` (the line-of-sight rule per nearby rectangle). Every test has the
reference's floating-point operations in the same order, so the masks are the same (tested
against outputs recorded from the reference, ``tests/mpc/test_numpy_path_unchanged.py``).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from nmpc_gap.arena.grid import (
    EDGE_TOLERANCE,
    WORKSPACE_HIGH,
    WORKSPACE_LOW,
    inside_xy,
    probe_obstacle,
)
from nmpc_gap.arena.unicycle import U_HIGH, rollout_rows
from nmpc_gap.arena.waypoint_config import MPCConfig

Layout = Any
"""A :class:`~nmpc_gap.arena.waypoint_problem.Layout` (not imported: that module imports this
one)."""

__all__ = ["Reach", "SLACK", "any_blocked", "grid_reach", "near_indices", "rollout_safe",
           "clear_sight_blocked"]

LOW_X, LOW_Y = WORKSPACE_LOW.tolist()
HIGH_X, HIGH_Y = WORKSPACE_HIGH.tolist()
_V_HIGH = float(U_HIGH[0])
SLACK = 1e-6
"""Metres added to the reach bounds (as the numba kernel adds them)."""


def any_blocked(lay: Layout, x: float, y: float, half: float) -> bool:
    """Some cell of the padded obstacle mask (or its blocked border) meets ``x, y +- half``
    (the cell range as the numba ``_any_blocked`` rounds it; a summed-area table counts it)."""
    t = _layout_lists(lay)
    rows, cols, w, h = t.rows, t.cols, t.cell_w, t.cell_h
    c0 = math.floor((x - half - LOW_X) / w)
    c1 = math.floor((x + half - LOW_X) / w)
    r0 = math.floor((y - half - LOW_Y) / h)
    r1 = math.floor((y + half - LOW_Y) / h)
    # clip to [-1, n] (the padding), then the padded index
    c0 = 0 if c0 < -1 else (cols + 1 if c0 > cols else c0 + 1)
    c1 = 0 if c1 < -1 else (cols + 1 if c1 > cols else c1 + 1)
    r0 = 0 if r0 < -1 else (rows + 1 if r0 > rows else r0 + 1)
    r1 = 0 if r1 < -1 else (rows + 1 if r1 > rows else r1 + 1)
    s0, s1 = t.blocked_sums[r0], t.blocked_sums[r1 + 1]
    return s1[c1 + 1] - s0[c1 + 1] - s1[c0] + s0[c0] > 0


class _LayoutLists(NamedTuple):
    """Python forms of a :class:`Layout`'s arrays for :meth:`WaypointProblem._reach`."""

    layout: Layout
    blocked_sums: list
    """``[r][c]``: the number of blocked cells of ``pad[:r, :c]`` (a summed-area table)."""
    region_bounds: list
    """:attr:`Layout.region_bounds` as lists of floats."""
    rows: int
    cols: int
    cell_w: float
    cell_h: float
    boxes: list
    """:attr:`Layout.boxes` as lists of floats (empty when None)."""


_LAYOUT_LISTS: dict[int, _LayoutLists] = {}


def _layout_lists(lay: Layout) -> _LayoutLists:
    """The :class:`_LayoutLists` of ``lay`` (cached per layout object)."""
    hit = _LAYOUT_LISTS.get(id(lay))
    if hit is not None and hit.layout is lay:
        return hit
    if len(_LAYOUT_LISTS) > 512:
        _LAYOUT_LISTS.clear()
    sums = np.zeros((lay.pad.shape[0] + 1, lay.pad.shape[1] + 1), dtype=np.int64)
    sums[1:, 1:] = lay.pad.cumsum(axis=0).cumsum(axis=1)
    rows, cols = lay.pad.shape[0] - 2, lay.pad.shape[1] - 2
    boxes = [] if lay.boxes is None else lay.boxes.tolist()
    hit = _LayoutLists(lay, sums.tolist(), lay.region_bounds.tolist(), rows, cols, *lay.cell,
                       boxes)
    _LAYOUT_LISTS[id(lay)] = hit
    return hit


class Reach(NamedTuple):
    """Which tests of ``WaypointProblem.feasible`` can fail at a state (:func:`grid_reach`)."""

    rollout: bool
    """Some rollout point can have ``h < 0`` (one of the next three)."""
    walls: bool
    """A rollout point can leave ``W``."""
    obstacles: bool
    """A rollout point can be in an obstacle cell."""
    others: bool
    """A rollout point can come within ``barrier_margin`` of another agent."""
    waypoint: bool
    """A waypoint can be in an obstacle cell."""


def _within(dx: float, dy: float, step: float, slack: float, margin: float) -> bool:
    """``np.hypot(dx, dy) - step - slack <= margin``: with ``math.hypot`` (which can differ from
    ``np.hypot`` in the last bit), and ``np.hypot`` itself when that bit could matter."""
    v = math.hypot(dx, dy) - step - slack
    if abs(v - margin) <= 1e-9:
        v = float(np.hypot(dx, dy)) - step - slack
    return bool(v <= margin)


def grid_reach(config: MPCConfig, state: np.ndarray, layout: Layout, agents: np.ndarray,
               trajectory: np.ndarray | None) -> Reach:
    """Which tests of :meth:`WaypointProblem.feasible
    <nmpc_gap.arena.waypoint_problem.WaypointProblem.feasible>` can fail at ``state`` for the
    built-in model on a grid scene: a rollout point lies within ``H v_max dt`` of the robot
    and a waypoint within ``r_max`` (plus the slack), as the numba kernel bounds them."""
    lay = layout
    c = config
    x, y = state[:2].tolist()
    slack = SLACK
    reach = c.horizon * _V_HIGH * c.dt + slack
    if type(reach) is float:  # W's corners as Python floats: the same comparisons
        walls = not (LOW_X <= x - reach and x + reach <= HIGH_X
                     and LOW_Y <= y - reach and y + reach <= HIGH_Y)
    else:
        low, high = WORKSPACE_LOW, WORKSPACE_HIGH
        walls = not (low[0] <= x - reach and x + reach <= high[0]
                     and low[1] <= y - reach and y + reach <= high[1])
    obstacles = any_blocked(lay, x, y, reach)
    others = False
    m = agents.shape[0]
    if m:
        step = float(_V_HIGH * c.dt)
        margin = c.barrier_margin
        horizon = int(c.horizon)
        if trajectory is None:  # the same distance at every step: the last decides
            points = [(horizon, p) for p in agents.tolist()]
        else:
            points = [(j + 1, p) for j, row in enumerate(trajectory.tolist())
                      for p in row]
        for j, (ox, oy) in points:
            others = _within(x - ox, y - oy, j * step, slack, margin)
            if others:
                break
    return Reach(walls or obstacles or others, walls, obstacles, others,
                  any_blocked(lay, x, y, c.r_max + slack))


def rollout_safe(state: np.ndarray, W: np.ndarray, config: MPCConfig, reach: Reach,
                 others: np.ndarray, trajectory: np.ndarray | None, pad: np.ndarray,
                 grid_shape: tuple[int, int]) -> np.ndarray:
    """``(n,)`` bool: ``h(x^j) >= 0`` for ``j = 1..H`` along the rollout to each of ``W``.

    :func:`~nmpc_gap.arena.scene.barrier` of the rollout from ``state``, as booleans:
    ``h < 0`` iff the point is outside ``W`` or in an obstacle (all four probed cells blocked)
    or ``sqrt(min_o |p - p_o|^2) - margin < 0``; a part that ``reach`` (:func:`grid_reach`)
    rules out is not computed (``(b & w) | ~w == b | ~w``, and ``b`` / ``~w`` are all False
    out of reach).
    """
    c = config
    X, Y = rollout_rows(state, W, int(c.horizon), float(c.dt), float(c.linear_gain),
                        float(c.angular_gain), coordinates_first=True)  # (H, n) each
    good = None
    if reach.others:
        best = None
        for k in range(others.shape[0]):  # the agents one by one (m is small)
            if trajectory is None:
                ox, oy = others[k].tolist()
            else:
                ox, oy = trajectory[:, k, 0, None], trajectory[:, k, 1, None]
            dx = X - ox
            dx *= dx
            dy = Y - oy
            dy *= dy
            dx += dy  # dx dx + dy dy, as barrier's einsum
            best = dx if best is None else np.minimum(best, dx, out=best)
        assert best is not None
        np.sqrt(best, out=best)
        best -= float(c.barrier_margin)
        good = best >= 0.0
    if reach.obstacles:  # in an obstacle or outside W (outside W only if reach.walls)
        free = probe_obstacle(pad, X, Y, grid_shape, outside=True)
        np.logical_not(free, out=free)
    elif reach.walls:
        free = inside_xy(X, Y)
    else:
        free = None
    if free is not None:
        good = free if good is None else (good & free)
    assert good is not None
    return good.all(axis=0)


def clear_sight_blocked(state: np.ndarray, W: np.ndarray, layout: Layout, near: list[int],
                        ok: np.ndarray) -> None:
    """Set ``ok`` (n,) False where :func:`~nmpc_gap.arena.geometry.segment_enters` says the
    segment from the robot to ``W`` enters one of the obstacle rectangles ``near`` (indices
    of :attr:`Layout.boxes`, rows of :func:`~nmpc_gap.arena.visibility.obstacle_boxes`): per
    rectangle its bounding-box test, then the slab test on the rectangle shrunk by the edge
    tolerance, with the same arithmetic (the robot's coordinates as scalars)."""
    ax, ay = state[:2].tolist()
    wx, wy = W[:, 0], W[:, 1]
    lay = layout
    boxes = _layout_lists(lay).boxes
    for i in near:
        lo_x, lo_y, hi_x, hi_y, slo_x, slo_y, shi_x, shi_y = boxes[i]
        # min(a, w) < hi iff a < hi or w < hi; max(a, w) > lo iff a > lo or w > lo
        hit = None
        for robot, w, bound, below in ((ax < hi_x, wx, hi_x, True),
                                       (ax > lo_x, wx, lo_x, False),
                                       (ay < hi_y, wy, hi_y, True),
                                       (ay > lo_y, wy, lo_y, False)):
            if robot:
                continue
            m = (w < bound) if below else (w > bound)
            hit = m if hit is None else np.logical_and(hit, m, out=hit)
        if hit is None:  # (the robot inside the rectangle's bounding box)
            idx = None
            dx, dy = wx - ax, wy - ay
        else:  # the slab test only where the bounding boxes meet (often a few points)
            idx = hit.nonzero()[0]
            if not idx.size:
                continue
            dx, dy = wx[idx], wy[idx]
            dx -= ax
            dy -= ay
        # beside the rectangle on an axis (the robot at or beyond an edge) every point the
        # bounding-box test keeps lies beyond that edge: d != 0, both slab times > 0 and
        # their order is d's sign, so min / max (and the max with 0) pick one of them
        side_x = 0 if lo_x < ax < hi_x else (1 if ax <= lo_x else -1)
        side_y = 0 if lo_y < ay < hi_y else (1 if ay <= lo_y else -1)
        if ((not side_x and np.count_nonzero(dx) < dx.size)
                or (not side_y and np.count_nonzero(dy) < dy.size)):
            # a waypoint level with the robot (rare): the rectangle's own test
            B = W if idx is None else W[idx]
            A = np.broadcast_to(state[:2], B.shape)
            enters = lay.regions[i].segment_enters(A, B, EDGE_TOLERANCE)
        else:
            a = (slo_x - ax) / dx
            b = (shi_x - ax) / dx
            if side_x:
                t0, t1 = (a, b) if side_x > 0 else (b, a)
                np.minimum(1.0, t1, out=t1)
            else:
                t0 = np.minimum(a, b)
                np.maximum(0.0, t0, out=t0)
                t1 = np.maximum(a, b, out=a)
                np.minimum(1.0, t1, out=t1)
            a = (slo_y - ay) / dy
            b = (shi_y - ay) / dy
            if side_y:
                lo_t, hi_t = (a, b) if side_y > 0 else (b, a)
                np.maximum(t0, lo_t, out=t0)
                np.minimum(t1, hi_t, out=t1)
            else:
                np.maximum(t0, np.minimum(a, b), out=t0)
                np.minimum(t1, np.maximum(a, b, out=a), out=t1)
            enters = t0 < t1
        if idx is None:
            ok &= ~enters
        else:
            ok[idx[enters]] = False


def near_indices(layout: Layout, state: np.ndarray, r_max: float) -> list[int]:
    """Indices of the obstacle regions whose bounding box lies within ``r_max`` (plus the
    slack) of the robot at ``state``."""
    x, y = state[:2].tolist()
    r = r_max + SLACK
    x0, x1, y0, y1 = x - r, x + r, y - r, y + r
    return [i for i, (lx, ly, hx, hy) in enumerate(_layout_lists(layout).region_bounds)
            if lx <= x1 and hx >= x0 and ly <= y1 and hy >= y0]
