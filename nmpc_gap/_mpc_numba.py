"""Optional compiled kernel for :meth:`nmpc_gap.mpc.WaypointProblem.feasible` (numba).

It fuses the rollout of :func:`nmpc_gap.mpc._rollout_numpy` and the barrier test of
:func:`nmpc_gap.arena.barrier` (``h >= 0`` at every step) into one loop over waypoints, with the
same floating-point operations in the same order, so it returns the same feasibility mask as
the numpy path (checked by the test suite on many random problems). The numpy path is the
reference and stays the default when numba is not installed (``pip install nmpc-gap[fast]``).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, fastmath=False, nogil=True)
def feasible_kernel(
    wx: np.ndarray,
    wy: np.ndarray,
    state: np.ndarray,
    horizon: int,
    dt: float,
    kv: float,
    kw: float,
    vmax: float,
    wmax: float,
    others: np.ndarray,  # (H, m, 2)
    margin: float,
    pad: np.ndarray,  # (rows + 2, cols + 2) bool obstacle mask with a False border
    low_x: float,
    low_y: float,
    high_x: float,
    high_y: float,
    cell_w: float,
    cell_h: float,
    tol_x: float,
    tol_y: float,
    out: np.ndarray,
) -> None:
    n = wx.shape[0]
    rows = pad.shape[0] - 2
    cols = pad.shape[1] - 2
    m = others.shape[1]
    px0, py0, th0 = state[0], state[1], state[2]
    cos0, sin0 = math.cos(th0), math.sin(th0)
    for i in range(n):
        x, y, c, s = px0, py0, cos0, sin0
        heading = th0
        ok = True
        for j in range(horizon):
            dx = wx[i] - x
            dy = wy[i] - y
            v = (dx * c + dy * s) * (kv * dt)
            om = (dy * c - dx * s) * (kw * dt)
            v = min(max(v, -vmax), vmax)
            om = min(max(om, -wmax), wmax)
            x = v * c + x
            y = v * s + y
            heading = heading + om
            c = math.cos(heading)
            s = math.sin(heading)
            # barrier: outside W or in an (open) obstacle -> h = -5
            if not (low_x <= x <= high_x and low_y <= y <= high_y):
                ok = False
                break
            ux = (x - low_x) / cell_w
            uy = (y - low_y) / cell_h
            c_lo = int(min(max(math.floor(ux - tol_x), -1.0), float(cols))) + 1
            c_hi = int(min(max(math.floor(ux + tol_x), -1.0), float(cols))) + 1
            r_lo = int(min(max(math.floor(uy - tol_y), -1.0), float(rows))) + 1
            r_hi = int(min(max(math.floor(uy + tol_y), -1.0), float(rows))) + 1
            if pad[r_lo, c_lo] and pad[r_lo, c_hi] and pad[r_hi, c_lo] and pad[r_hi, c_hi]:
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
