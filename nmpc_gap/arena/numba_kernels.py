"""Compiled (numba) copies of the waypoint MPC's hot path (optional: ``nmpc-gap[fast]``).

:func:`feasible_kernel` fuses the waypoint's own free-space test
(:meth:`nmpc_gap.arena.scene.Scene.in_obstacle`), the rollout of
:func:`nmpc_gap.arena.unicycle.lyapunov_rollout` and the barrier test of
:func:`nmpc_gap.arena.scene.barrier` (``h >= 0`` at every step) into one loop over waypoints;
:func:`lattice_values` is :meth:`nmpc_gap.arena.distance_field.DistanceField.__call__`. Both do
the same floating-point operations in the same order as the numpy reference, so they return the
same feasibility masks and costs (checked by the test suite on many random problems). The numpy
path stays the default when numba is not installed; this module imports numba at import time
and is loaded by :func:`nmpc_gap.arena.waypoint.numba_kernels`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

PARAMS = (
    "x",
    "y",
    "heading",
    "horizon",
    "dt",
    "linear_gain",
    "angular_gain",
    "v_max_dt",
    "omega_max_dt",
    "margin",
    "low_x",
    "low_y",
    "high_x",
    "high_y",
    "cell_w",
    "cell_h",
    "tol_x",
    "tol_y",
    "r2_span",
    "r2_min",
    "r_max",
    "line_of_sight",
)
"""Order of the packed float parameters of :func:`feasible_kernel` (one array: cheap dispatch)."""


@numba.njit(cache=True, fastmath=False, inline="always")
def _in_obstacle(
    x: float,
    y: float,
    pad: np.ndarray,
    low_x: float,
    low_y: float,
    high_x: float,
    high_y: float,
    cell_w: float,
    cell_h: float,
    tol_x: float,
    tol_y: float,
) -> bool:
    """:meth:`nmpc_gap.arena.scene.Scene.in_obstacle` for one point, same arithmetic."""
    if not (low_x <= x <= high_x and low_y <= y <= high_y):
        return False
    rows = pad.shape[0] - 2
    cols = pad.shape[1] - 2
    ux = (x - low_x) / cell_w
    uy = (y - low_y) / cell_h
    c_lo = int(min(max(math.floor(ux - tol_x), -1.0), float(cols))) + 1
    c_hi = int(min(max(math.floor(ux + tol_x), -1.0), float(cols))) + 1
    r_lo = int(min(max(math.floor(uy - tol_y), -1.0), float(rows))) + 1
    r_hi = int(min(max(math.floor(uy + tol_y), -1.0), float(rows))) + 1
    return pad[r_lo, c_lo] and pad[r_lo, c_hi] and pad[r_hi, c_lo] and pad[r_hi, c_hi]


@numba.njit(cache=True, fastmath=False, inline="always")
def _any_blocked(
    pad: np.ndarray, x: float, y: float, half: float, low_x: float, low_y: float,
    cell_w: float, cell_h: float,
) -> bool:
    """Some cell of ``pad`` (obstacle or the blocked border) meets the square ``x, y +- half``."""
    rows = pad.shape[0] - 2
    cols = pad.shape[1] - 2
    c_lo = int(min(max(math.floor((x - half - low_x) / cell_w), -1.0), float(cols))) + 1
    c_hi = int(min(max(math.floor((x + half - low_x) / cell_w), -1.0), float(cols))) + 1
    r_lo = int(min(max(math.floor((y - half - low_y) / cell_h), -1.0), float(rows))) + 1
    r_hi = int(min(max(math.floor((y + half - low_y) / cell_h), -1.0), float(rows))) + 1
    for r in range(r_lo, r_hi + 1):
        for c in range(c_lo, c_hi + 1):
            if pad[r, c]:
                return True
    return False


@numba.njit(cache=True, fastmath=False, inline="always")
def _segment_enters(ax: float, ay: float, bx: float, by: float, box: np.ndarray) -> bool:
    """:func:`nmpc_gap.arena.geometry.segment_enters` for one segment and one rectangle row of
    :func:`nmpc_gap.arena.visibility.obstacle_boxes`, same arithmetic (bounding-box test on the
    rectangle, then the slab test on it shrunk by the edge tolerance)."""
    if not (min(ax, bx) < box[2] and max(ax, bx) > box[0]
            and min(ay, by) < box[3] and max(ay, by) > box[1]):
        return False
    t0 = 0.0
    t1 = 1.0
    for k in range(2):
        a = ax if k == 0 else ay
        d = (bx if k == 0 else by) - a
        lo = box[4 + k]
        hi = box[6 + k]
        if d != 0.0:
            ta = (lo - a) / d
            tb = (hi - a) / d
            t0 = max(t0, min(ta, tb))
            t1 = min(t1, max(ta, tb))
        elif not (a > lo and a < hi):
            return False
    return t0 < t1


@numba.njit(cache=True, fastmath=False, nogil=True)
def ring_points(U: np.ndarray, params: np.ndarray, out: np.ndarray) -> None:
    """:meth:`nmpc_gap.certify.spaces.Annulus.sample` of an annulus that ``W`` does not clip,
    from its uniforms ``U`` (2, n) (``g.random((2, n))``), same arithmetic: ``r = sqrt(u0 (r_max^2 -
    r_min^2) + r_min^2)``, ``t = 2 pi u1``, ``w = (cos t r + x, sin t r + y)``."""
    x, y, span, r2_min = params[0], params[1], params[18], params[19]
    two_pi = 2.0 * math.pi
    for i in range(U.shape[1]):
        r = math.sqrt(U[0, i] * span + r2_min)
        t = U[1, i] * two_pi
        out[i, 0] = math.cos(t) * r + x
        out[i, 1] = math.sin(t) * r + y


@numba.njit(cache=True, fastmath=False, nogil=True)
def ring_points_inside(U: np.ndarray, params: np.ndarray, out: np.ndarray, filled: int) -> int:
    """One round of :meth:`nmpc_gap.certify.spaces.Annulus.sample`'s rejection for an annulus
    that ``W`` clips: the points of :func:`ring_points` from ``U`` (2, m) that lie in ``W``, in
    order, written to ``out[filled:]`` (as many as fit); returns how many lay in ``W``."""
    x, y, span, r2_min = params[0], params[1], params[18], params[19]
    low_x, low_y, high_x, high_y = params[10], params[11], params[12], params[13]
    two_pi = 2.0 * math.pi
    kept = 0
    for i in range(U.shape[1]):
        r = math.sqrt(U[0, i] * span + r2_min)
        t = U[1, i] * two_pi
        px = math.cos(t) * r + x
        py = math.sin(t) * r + y
        if low_x <= px <= high_x and low_y <= py <= high_y:
            if filled + kept < out.shape[0]:
                out[filled + kept, 0] = px
                out[filled + kept, 1] = py
            kept += 1
    return kept


@numba.njit(cache=True, fastmath=False, nogil=True)
def feasible_kernel(
    W: np.ndarray,  # (n, 2) waypoints
    params: np.ndarray,  # see PARAMS
    others: np.ndarray,  # (H, m, 2) predicted other-agent positions, or (1, m, 2) at rest
    pad: np.ndarray,  # (rows + 2, cols + 2) bool obstacle mask with a blocked border
    boxes: np.ndarray,  # (k, 8) obstacle rectangles (visibility.obstacle_boxes)
    out: np.ndarray,  # (n,) bool
) -> None:
    """``out[i]``: waypoint ``W[i]`` is feasible (:meth:`WaypointProblem.feasible`).

    Checks that cannot fail are skipped (exactly: the result is the same). A rollout point is
    within ``H v_max dt`` of the start and a waypoint within ``r_max``, so with no obstacle
    cell, no workspace edge or no other agent (minus its reach) within that distance plus a
    1e-6 m slack, the corresponding test is never run -- and with none of the three the
    rollout itself is not.
    """
    px0, py0, th0, h_f, dt, kv, kw, vmax, wmax, margin = params[:10]
    low_x, low_y, high_x, high_y, cell_w, cell_h, tol_x, tol_y = params[10:18]
    r_max, los = params[20], params[21] != 0.0
    horizon = int(h_f)
    n = W.shape[0]
    m = others.shape[1]
    slack = 1e-6
    reach = horizon * vmax + slack
    check_obstacles = _any_blocked(pad, px0, py0, reach, low_x, low_y, cell_w, cell_h)
    check_walls = not (low_x <= px0 - reach and px0 + reach <= high_x
                       and low_y <= py0 - reach and py0 + reach <= high_y)
    moving = others.shape[0] > 1
    check_others = False
    for j in range(horizon):
        jo = j if moving else 0
        for k in range(m):
            ex = px0 - others[jo, k, 0]
            ey = py0 - others[jo, k, 1]
            if math.sqrt(ex * ex + ey * ey) - (j + 1) * vmax - slack <= margin:
                check_others = True
    rollout = check_obstacles or check_walls or check_others
    check_waypoint = _any_blocked(pad, px0, py0, r_max + slack, low_x, low_y, cell_w, cell_h)
    near = np.empty(boxes.shape[0], dtype=np.int64)
    n_near = 0
    if los:
        for b in range(boxes.shape[0]):
            if (boxes[b, 0] <= px0 + r_max + slack and boxes[b, 2] >= px0 - r_max - slack
                    and boxes[b, 1] <= py0 + r_max + slack and boxes[b, 3] >= py0 - r_max - slack):
                near[n_near] = b
                n_near += 1
    cos0, sin0 = math.cos(th0), math.sin(th0)
    for i in range(n):
        wx = W[i, 0]
        wy = W[i, 1]
        # a waypoint inside an obstacle has no shortest path: S is undefined there
        if check_waypoint and _in_obstacle(
            wx, wy, pad, low_x, low_y, high_x, high_y, cell_w, cell_h, tol_x, tol_y
        ):
            out[i] = False
            continue
        ok = True
        for q in range(n_near):
            if _segment_enters(px0, py0, wx, wy, boxes[near[q]]):
                ok = False
                break
        if not ok or not rollout:
            out[i] = ok
            continue
        x, y, c, s = px0, py0, cos0, sin0
        heading = th0
        for j in range(horizon):
            if j > 0:  # the heading of step j (cos/sin of the last update are never needed)
                c = math.cos(heading)
                s = math.sin(heading)
            dx = wx - x
            dy = wy - y
            v = (dx * c + dy * s) * (kv * dt)
            om = (dy * c - dx * s) * (kw * dt)
            v = min(max(v, -vmax), vmax)
            om = min(max(om, -wmax), wmax)
            x = v * c + x
            y = v * s + y
            heading = heading + om
            # barrier: outside W or in an (open) obstacle -> h = -5
            if check_walls and not (low_x <= x <= high_x and low_y <= y <= high_y):
                ok = False
                break
            if check_obstacles and _in_obstacle(
                x, y, pad, low_x, low_y, high_x, high_y, cell_w, cell_h, tol_x, tol_y
            ):
                ok = False
                break
            if check_others:
                best = math.inf
                jo = j if moving else 0
                for k in range(m):
                    ex = x - others[jo, k, 0]
                    ey = y - others[jo, k, 1]
                    d2 = ex * ex + ey * ey
                    if d2 < best:
                        best = d2
                if math.sqrt(best) - margin < 0.0:
                    ok = False
                    break
        out[i] = ok


@numba.njit(cache=True, fastmath=False, nogil=True)
def lattice_values(
    W: np.ndarray,  # (n, 2) points
    ok: np.ndarray,  # (n,) bool: evaluate S only here
    grid: np.ndarray,  # x0, y0, x1, y1, sx, sy of the lattice
    values: np.ndarray,  # (ny, nx) lattice values of S
    fill: float,  # cost where not ok
    out: np.ndarray,  # (n,) float
) -> None:
    """``S`` where ``ok`` else ``fill``:
    :meth:`nmpc_gap.arena.distance_field.DistanceField.__call__`
    (bilinear on the lattice, clipped to W) with the same arithmetic, for finite points."""
    x0, y0, x1, y1, sx, sy = grid[0], grid[1], grid[2], grid[3], grid[4], grid[5]
    ny, nx = values.shape
    for i in range(W.shape[0]):
        if not ok[i]:
            out[i] = fill
            continue
        u = (min(max(W[i, 0], x0), x1) - x0) * sx
        v = (min(max(W[i, 1], y0), y1) - y0) * sy
        a = min(int(u), nx - 2)
        b = min(int(v), ny - 2)
        tx = u - a
        ty = v - b
        v00 = values[b, a]
        v10 = values[b, a + 1]
        v01 = values[b + 1, a]
        v11 = values[b + 1, a + 1]
        lower = v00 + tx * (v10 - v00)
        upper = v01 + tx * (v11 - v01)
        out[i] = lower + ty * (upper - lower)


@numba.njit(cache=True, fastmath=False, nogil=True)
def step_costs(
    U: np.ndarray,  # (2, n) uniforms of an unclipped annulus, or (2, 0) when W is given
    W: np.ndarray,  # (n, 2) waypoints: filled from U when U has n columns
    params: np.ndarray,  # see PARAMS
    others: np.ndarray,  # (H, m, 2) or (1, m, 2), as feasible_kernel
    pad: np.ndarray,
    boxes: np.ndarray,
    grid: np.ndarray,  # lattice_values' grid
    values: np.ndarray,  # lattice_values' values
    fill: float,  # infeasible cost
    ok: np.ndarray,  # (n,) bool out: feasible
    costs: np.ndarray,  # (n,) float out: augmented cost J
) -> None:
    """One MPC step's samples and costs in one call: :func:`ring_points` (when ``U`` is
    given), :func:`feasible_kernel`, :func:`lattice_values`."""
    if U.shape[1] == W.shape[0]:
        ring_points(U, params, W)
    feasible_kernel(W, params, others, pad, boxes, ok)
    lattice_values(W, ok, grid, values, fill, costs)


@numba.njit(cache=True, fastmath=False, inline="always")
def _choose(W: np.ndarray, costs: np.ndarray, centres: np.ndarray) -> int:
    """:func:`~nmpc_gap.certify.percentile.select_best` with the goal tie-break
    (:func:`~nmpc_gap.arena.waypoint_problem.goal_distance2`): the first lowest cost; among
    exact ties the first lowest squared distance to the nearest of ``centres`` (k >= 1, 2).
    -1 when a cost is not finite (the caller then raises as ``check_costs`` does)."""
    n = costs.shape[0]
    best = 0
    low = costs[0]
    for i in range(n):
        if not math.isfinite(costs[i]):
            return -1
        if costs[i] < low:
            low = costs[i]
            best = i
    tied = 0
    for i in range(n):
        if costs[i] == low:
            tied += 1
    if tied < 2:
        return best
    best = -1
    best_score = math.inf
    for i in range(n):
        if costs[i] != low:
            continue
        score = math.inf
        for k in range(centres.shape[0]):
            dx = W[i, 0] - centres[k, 0]
            dy = W[i, 1] - centres[k, 1]
            d2 = dx * dx + dy * dy
            if d2 < score:
                score = d2
        if best < 0 or score < best_score:
            best_score = score
            best = i
    return best


@numba.njit(cache=True, fastmath=False, inline="always")
def _first_control(params: np.ndarray, wx: float, wy: float, limits: np.ndarray,
                   out: np.ndarray) -> None:
    """:func:`~nmpc_gap.arena.waypoint_problem.unicycle_control`: ``U(x_k, w)`` clipped to
    ``limits`` (v_low, v_high, omega_low, omega_high), the same arithmetic."""
    dx = wx - params[0]
    dy = wy - params[1]
    c = math.cos(params[2])
    s = math.sin(params[2])
    v = (dx * c + dy * s) * params[5]
    om = (dy * c - dx * s) * params[6]
    out[0] = min(max(v, limits[0]), limits[1])
    out[1] = min(max(om, limits[2]), limits[3])


@numba.njit(cache=True, fastmath=False, nogil=True)
def step_choose(
    U: np.ndarray, W: np.ndarray, params: np.ndarray, others: np.ndarray, pad: np.ndarray,
    boxes: np.ndarray, grid: np.ndarray, values: np.ndarray, fill: float,
    centres: np.ndarray,  # (k >= 1, 2) goal-cell centres (the tie-break)
    limits: np.ndarray,  # (4,) v_low, v_high, omega_low, omega_high
    ok: np.ndarray, costs: np.ndarray,
    control: np.ndarray,  # (2,) out: U(x_k, w*) when w* is feasible (cost < fill)
) -> int:
    """One whole MPC step: :func:`step_costs`, then the chosen sample's index (:func:`_choose`;
    -1 for a non-finite cost) and, when it is feasible, its control (:func:`_first_control`).
    -2, before anything else, when an agent position in ``others`` is not finite."""
    for j in range(others.shape[0]):
        for k in range(others.shape[1]):
            if not (math.isfinite(others[j, k, 0]) and math.isfinite(others[j, k, 1])):
                return -2
    step_costs(U, W, params, others, pad, boxes, grid, values, fill, ok, costs)
    best = _choose(W, costs, centres)
    if best >= 0 and costs[best] < fill:
        _first_control(params, W[best, 0], W[best, 1], limits, control)
    return best


@numba.njit(cache=True, fastmath=False, inline="always")
def _robot_step(
    b: int, U: np.ndarray, W: np.ndarray, ring: np.ndarray, params: np.ndarray,
    others: np.ndarray, pads: np.ndarray, boxes: np.ndarray, n_boxes: np.ndarray,
    grids: np.ndarray, values: np.ndarray, fill: float, centres: np.ndarray,
    n_centres: np.ndarray, limits: np.ndarray, ok: np.ndarray, costs: np.ndarray,
    best: np.ndarray, controls: np.ndarray,
) -> None:
    """Row ``b`` of :func:`batch_step_choose`."""
    if ring[b]:
        ring_points(U[b], params[b], W[b])
    best[b] = step_choose(U[b, :, :0], W[b], params[b], others[b], pads[b],
                          boxes[b, :n_boxes[b]], grids[b], values[b], fill,
                          centres[b, :n_centres[b]], limits, ok[b], costs[b], controls[b])


@numba.njit(cache=True, fastmath=False, nogil=True)
def batch_step_choose(
    U: np.ndarray,  # (B, 2, n) uniforms (rows with ring[b] False are ignored)
    W: np.ndarray,  # (B, n, 2) waypoints: filled from U where ring[b]
    ring: np.ndarray,  # (B,) bool: robot b's annulus is unclipped (draw it from U[b])
    params: np.ndarray,  # (B, len(PARAMS))
    others: np.ndarray,  # (B, T, m, 2), padded with far-away agents
    pads: np.ndarray,  # (B, rows + 2, cols + 2)
    boxes: np.ndarray,  # (B, k, 8), robot b's first n_boxes[b] rows
    n_boxes: np.ndarray,  # (B,) int
    grids: np.ndarray,  # (B, 6)
    values: np.ndarray,  # (B, ny, nx)
    fill: float,
    centres: np.ndarray,  # (B, g, 2), robot b's first n_centres[b] (>= 1) rows
    n_centres: np.ndarray,  # (B,) int
    limits: np.ndarray,  # (4,), as step_choose
    ok: np.ndarray,  # (B, n) bool out
    costs: np.ndarray,  # (B, n) float out
    best: np.ndarray,  # (B,) int out: step_choose's index
    controls: np.ndarray,  # (B, 2) out: step_choose's control
) -> None:
    """:func:`step_choose` for ``B`` robots in one call (robot ``b`` is row ``b``)."""
    for b in range(W.shape[0]):
        _robot_step(b, U, W, ring, params, others, pads, boxes, n_boxes, grids, values, fill,
                    centres, n_centres, limits, ok, costs, best, controls)


@numba.njit(cache=True, fastmath=False, nogil=True, parallel=True)
def batch_step_choose_parallel(
    U: np.ndarray, W: np.ndarray, ring: np.ndarray, params: np.ndarray, others: np.ndarray,
    pads: np.ndarray, boxes: np.ndarray, n_boxes: np.ndarray, grids: np.ndarray,
    values: np.ndarray, fill: float, centres: np.ndarray, n_centres: np.ndarray,
    limits: np.ndarray, ok: np.ndarray, costs: np.ndarray, best: np.ndarray,
    controls: np.ndarray,
) -> None:
    """:func:`batch_step_choose` with the robots spread over numba's threads
    (``numba.set_num_threads``); the same numbers."""
    for b in numba.prange(W.shape[0]):
        _robot_step(b, U, W, ring, params, others, pads, boxes, n_boxes, grids, values, fill,
                    centres, n_centres, limits, ok, costs, best, controls)
