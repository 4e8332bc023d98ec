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


@numba.njit(cache=True, fastmath=False, nogil=True)
def feasible_kernel(
    W: np.ndarray,  # (n, 2) waypoints
    params: np.ndarray,  # see PARAMS
    others: np.ndarray,  # (H, m, 2) predicted other-agent positions
    pad: np.ndarray,  # (rows + 2, cols + 2) bool obstacle mask with a blocked border
    out: np.ndarray,  # (n,) bool
) -> None:
    """``out[i]``: waypoint ``W[i]`` is feasible (:meth:`WaypointProblem.feasible`)."""
    px0, py0, th0, h_f, dt, kv, kw, vmax, wmax, margin = params[:10]
    low_x, low_y, high_x, high_y, cell_w, cell_h, tol_x, tol_y = params[10:18]
    horizon = int(h_f)
    n = W.shape[0]
    m = others.shape[1]
    cos0, sin0 = math.cos(th0), math.sin(th0)
    for i in range(n):
        # a waypoint inside an obstacle has no shortest path: S is undefined there
        if _in_obstacle(
            W[i, 0], W[i, 1], pad, low_x, low_y, high_x, high_y, cell_w, cell_h, tol_x, tol_y
        ):
            out[i] = False
            continue
        x, y, c, s = px0, py0, cos0, sin0
        heading = th0
        ok = True
        for j in range(horizon):
            if j > 0:  # the heading of step j (cos/sin of the last update are never needed)
                c = math.cos(heading)
                s = math.sin(heading)
            dx = W[i, 0] - x
            dy = W[i, 1] - y
            v = (dx * c + dy * s) * (kv * dt)
            om = (dy * c - dx * s) * (kw * dt)
            v = min(max(v, -vmax), vmax)
            om = min(max(om, -wmax), wmax)
            x = v * c + x
            y = v * s + y
            heading = heading + om
            # barrier: outside W or in an (open) obstacle -> h = -5
            if not (low_x <= x <= high_x and low_y <= y <= high_y):
                ok = False
                break
            if _in_obstacle(x, y, pad, low_x, low_y, high_x, high_y, cell_w, cell_h, tol_x, tol_y):
                ok = False
                break
            if m > 0:
                best = math.inf
                for k in range(m):
                    ex = x - others[j, k, 0]
                    ey = y - others[j, k, 1]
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
