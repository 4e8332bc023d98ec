"""``S(w)`` of a general scene: geodesic distance to the goals on a regular lattice.

The cell-aligned builder of :mod:`nmpc_gap.arena.distance_field` needs obstacles and goals that
are grid cells; a general :class:`~nmpc_gap.arena.scene.Scene` (its own workspace, rectangles
and circles, goal regions and points) gets its lattice values here. The steps:

1. A regular lattice over the workspace, spacing at most ``spacing`` in each axis (default
   :data:`DEFAULT_SPACING` = 0.05 m, the cell-aligned lattice's 0.05 x 0.06 m on the paper's
   grid); ``values[j, i]`` at ``(xs[i], ys[j])``.
2. Nodes in the open union of the obstacles (:func:`~.geometry.in_union_interior`: seams between
   touching obstacles and the workspace's border beside an obstacle included) are blocked, and
   so are squeeze points where two obstacles touch at a corner. Edges join every pair of free
   nodes at a primitive lattice offset up to ``max_offset`` (as in the cell-aligned builder) unless
   the segment meets an obstacle's open interior (exact for rectangles and discs, up to
   :data:`~.grid.EDGE_TOLERANCE`) or its midpoint lies in the union's interior (a segment along
   a seam).
3. Dijkstra (:func:`scipy.sparse.csgraph.dijkstra`) from a virtual source joined to every free
   node within one lattice diagonal of a goal region, with the weight ``1 +`` the node's
   distance to the region (0 inside it; the 1 is subtracted afterwards), so a goal smaller
   than the lattice spacing (a :class:`~.geometry.Point` goal) still has sources at the right
   distance. (An obstacle thinner than a lattice diagonal between a node and a goal is not
   seen by that first hop.)
4. Unreachable free nodes get ``max(reachable S) +`` the workspace's diagonal; blocked nodes the
   nearest free node's value plus the distance to it, so ``S`` grows into obstacles.

Evaluation is the same bilinear interpolation (:class:`~.distance_field.DistanceField`).
Accuracy: the lattice metric overestimates straight-line distance by at most 1.07 % (48 edge
directions); near obstacle boundaries that cut lattice squares the interpolation mixes free and
blocked-node values over one lattice square.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from nmpc_gap.arena import geometry
from nmpc_gap.arena.grid import EDGE_TOLERANCE
from nmpc_gap.arena.scene import Scene
from nmpc_gap.certify._validation import check_positive_float, check_positive_int

__all__ = ["DEFAULT_SPACING", "lattice_offsets", "lattice_axes", "geodesic_values"]

DEFAULT_SPACING: float = 0.05
"""Largest lattice spacing (m) of a general scene's ``S``."""


def lattice_offsets(max_offset: int) -> np.ndarray:
    """Primitive offsets ``(di, dj)``, ``max(|di|, |dj|) <= max_offset``, one per +- pair.

    Returned with ``di > 0`` or ``di == 0, dj > 0`` (the graph is undirected), shape (n, 2).
    """
    r = check_positive_int("max_offset", max_offset)
    out = [
        (i, j)
        for i in range(0, r + 1)
        for j in range(-r, r + 1)
        if (i > 0 or j > 0) and math.gcd(i, j) == 1
    ]
    return np.array(out, dtype=np.int64)


def lattice_axes(
    low: np.ndarray, high: np.ndarray, spacing: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(xs, ys)``: at least 2 nodes per axis, spacing at most ``spacing``, ends on the bounds."""
    nx = max(2, math.ceil((high[0] - low[0]) / spacing - 1e-9) + 1)
    ny = max(2, math.ceil((high[1] - low[1]) / spacing - 1e-9) + 1)
    return np.linspace(low[0], high[0], nx), np.linspace(low[1], high[1], ny)


@functools.lru_cache(maxsize=16)
def _candidate_edges(nx: int, ny: int, max_offset: int) -> tuple[np.ndarray, ...]:
    """``(src, dst, di, dj)`` of every node pair at a primitive offset (one direction each)."""
    flat = np.arange(nx * ny).reshape(ny, nx)
    src_l, dst_l, di_l, dj_l = [], [], [], []
    for di, dj in lattice_offsets(max_offset).tolist():
        i0, i1 = max(0, -di), nx - max(0, di)
        j0, j1 = max(0, -dj), ny - max(0, dj)
        if i0 >= i1 or j0 >= j1:
            continue
        src_l.append(flat[j0:j1, i0:i1].ravel())
        dst_l.append(flat[j0 + dj : j1 + dj, i0 + di : i1 + di].ravel())
        n = src_l[-1].size
        di_l.append(np.full(n, di))
        dj_l.append(np.full(n, dj))
    out = tuple(np.concatenate(a) for a in (src_l, dst_l, di_l, dj_l))
    for arr in out:
        arr.setflags(write=False)
    return out


def _segments_blocked(
    A: np.ndarray, B: np.ndarray, obstacles: tuple, low: np.ndarray, high: np.ndarray, tol: float
) -> np.ndarray:
    """Bool (n,): segment ``A -> B`` enters an obstacle, runs along a seam (midpoint in the
    union's interior) or slips through a squeeze corner."""
    bad = geometry.segment_enters(A, B, obstacles, tol)
    bad |= geometry.in_union_interior(0.5 * (A + B), obstacles, low, high, tol)
    return bad | _through_squeeze(A, B, obstacles, low, high, tol)


def _through_squeeze(
    A: np.ndarray, B: np.ndarray, obstacles: tuple, low: np.ndarray, high: np.ndarray, tol: float
) -> np.ndarray:
    """Bool (n,): segment ``A -> B`` passes within ``2 tol`` of a corner where two rectangles
    touch diagonally (a zero-width squeeze that no probe of a lattice node or midpoint sees)."""
    corners = [
        (x, y)
        for s in obstacles
        if isinstance(s, geometry.Rectangle)
        for x in (s.low[0], s.high[0])
        for y in (s.low[1], s.high[1])
    ]
    out = np.zeros(A.shape[0], dtype=bool)
    if not corners:
        return out
    C = np.unique(np.array(corners), axis=0)
    C = C[geometry.squeeze_points(C, obstacles, low, high, tol)]
    D = B - A
    dd = np.einsum("ni,ni->n", D, D)
    for c in C:
        t = np.clip(np.einsum("ni,ni->n", c - A, D) / np.maximum(dd, 1e-300), 0.0, 1.0)
        e = A + t[:, None] * D - c
        out |= np.einsum("ni,ni->n", e, e) <= (2.0 * tol) ** 2
    return out


def geodesic_values(
    scene: Scene, *, spacing: float = DEFAULT_SPACING, max_offset: int = 4
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, np.ndarray]:
    """``(xs, ys, values, reachable, unreachable_value, free)`` of ``S`` for ``scene`` (see the
    module docstring; ``free``: bool (ny, nx), the nodes outside the obstacles).

    Raises
    ------
    ValueError
        If the scene has no goal, or no free lattice node lies near one.
    """
    from scipy import ndimage
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    h_max = check_positive_float("spacing", spacing)
    r = check_positive_int("max_offset", max_offset)
    if not scene.goal_regions:
        raise ValueError("scene must have at least one goal to define S")
    low, high = scene.workspace_low, scene.workspace_high
    xs, ys = lattice_axes(low, high, h_max)
    nx, ny = xs.size, ys.size
    hx, hy = xs[1] - xs[0], ys[1] - ys[0]
    X, Y = np.meshgrid(xs, ys)
    P = np.stack([X.ravel(), Y.ravel()], axis=1)
    obstacles = scene.obstacle_regions
    tol = EDGE_TOLERANCE
    blocked = geometry.in_union_interior(P, obstacles, low, high, tol)
    excluded = blocked | (geometry.squeeze_points(P, obstacles, low, high, tol) & ~blocked)

    src, dst, di, dj = _candidate_edges(nx, ny, r)
    keep = ~excluded[src] & ~excluded[dst]
    src, dst, di, dj = src[keep], dst[keep], di[keep], dj[keep]
    if obstacles:
        bad = _segments_blocked(P[src], P[dst], obstacles, low, high, tol)
        src, dst, di, dj = src[~bad], dst[~bad], di[~bad], dj[~bad]
    length = np.hypot(di * hx, dj * hy)

    n = nx * ny
    d_goal = np.full(n, np.inf)
    for goal in scene.goal_regions:  # a free node near the goal with a clear line to it
        d = goal.distance(P)
        near = np.flatnonzero(~excluded & (d <= math.hypot(hx, hy)))
        if obstacles and near.size:
            clear = ~_segments_blocked(P[near], goal.nearest(P[near]), obstacles, low, high,
                                       tol)
            near = near[clear | (d[near] == 0.0)]
        d_goal[near] = np.minimum(d_goal[near], d[near])
    seeds = np.flatnonzero(np.isfinite(d_goal))
    if seeds.size == 0:
        raise ValueError("no free lattice node lies within one lattice diagonal of a goal; "
                         "use a smaller spacing or move the goal out of the obstacles")
    rows = np.concatenate([src, dst, np.full(seeds.size, n)])
    cols = np.concatenate([dst, src, seeds])
    weights = np.concatenate([length, length, 1.0 + d_goal[seeds]])
    graph = csr_matrix((weights, (rows, cols)), shape=(n + 1, n + 1))
    dist = dijkstra(graph, directed=True, indices=n)[:n]
    values = dist - 1.0
    reach = np.isfinite(dist) & ~excluded
    max_reach = float(values[reach].max()) if reach.any() else 0.0
    unreachable_value = max_reach + scene.workspace_diagonal
    values[~excluded & ~reach] = unreachable_value
    values = values.reshape(ny, nx)
    ex = excluded.reshape(ny, nx)
    if ex.all():
        raise ValueError("every lattice node lies inside an obstacle")
    if ex.any():
        d, (jj, ii) = ndimage.distance_transform_edt(ex, sampling=(hy, hx), return_indices=True)
        values[ex] = values[jj[ex], ii[ex]] + d[ex]
    return xs, ys, values, reach.reshape(ny, nx), unreachable_value, ~ex
