"""Shortest-path cost ``S(w)`` of the paper's NMPC (eq. rob_NMPC): geodesic distance to a goal.

``S(w)`` is the length of the shortest path from ``w`` to the nearest goal cell that stays in the
workspace ``W`` and out of the static obstacles (:meth:`Scene.in_obstacle`: paths may run along
an obstacle's edge, but not through the edge two obstacle cells share, not along the border of
``W`` beside an obstacle, and not through the zero-width squeeze where two obstacles touch at a
corner; the outside of ``W`` counts as obstacle). It is 0 on the closed goal cells.

How it is computed (:meth:`DistanceField.from_scene`, once per scene):

1. A regular lattice aligned with the cells: spacing ``cell size / k`` in each axis
   (``k = subdivisions``), so every cell edge is a lattice line and every lattice square lies in
   one cell. ``values`` has shape ``(ny, nx)``, indexed ``[j, i]`` at ``(xs[i], ys[j])`` (rows
   are ``y``, as in :attr:`Scene.obstacle_mask`).
2. A graph on the lattice nodes that are not inside an obstacle, with an edge to every node at
   lattice offset ``(i, j)``, ``max(|i|, |j|) <= max_offset``, ``gcd(i, j) = 1`` whose segment
   does not enter an obstacle (checked exactly, in integer arithmetic, on every piece of the
   segment between cell lines). Edges along an obstacle's free edge are kept. With the default
   ``max_offset = 4`` the edge directions are at most 16.7 degrees apart, so the lattice metric
   overestimates straight-line distance by at most 1.07 %.
3. Multi-source Dijkstra (:func:`scipy.sparse.csgraph.dijkstra`) from every node of a closed
   goal cell (value 0).
4. Evaluation is bilinear interpolation on the lattice. A point in a free cell only uses that
   cell's nodes, all of which are free (the cell's boundary nodes included), so ``S`` is correct
   right up to obstacle edges; there are no "blocked node" artefacts beside obstacles.

Nodes that are not ordinary free nodes still get finite values (so ``S`` is finite everywhere
and the calibration's CasADi NLP has gradients):

* **Obstacle interior nodes:** value of the nearest free node plus the distance to it, so ``S``
  keeps growing into an obstacle (a waypoint inside an obstacle is never better than the free
  point beside it). Only points inside obstacles use them.
* **Unreachable free nodes** (a component with no goal): ``max(reachable S) + diagonal of W``,
  a constant larger than every reachable value.
* **Squeeze corners** (a cell corner where two obstacles touch diagonally, the other two cells
  open): the corner is left out of the graph so no path slips through it (the same rule as the
  4-connectivity of :class:`SceneDistribution`). The true ``S`` jumps there; the corner node
  gets the larger of its two one-sided limits. In the one lattice square of the lower-valued
  side that touches the corner, ``S`` is therefore overestimated and rises toward the corner,
  which pushes a robot away from the dead end instead of drawing it in. This holds for goal
  cells too: in a goal cell's lattice square at a squeeze corner ``S`` is not 0 (0.2 % of a
  goal cell's area per such corner); everywhere else in a closed goal cell it is 0.

Accuracy (defaults ``k = 8``, ``max_offset = 4``; measured against exact answers): within
1.07 % with no obstacles and around the end of a straight wall (points with ``S > 0.3``); on
sampled scenes, against an independent visibility-graph geodesic, at most 1.9 cm absolute,
2.2 % relative where ``S > 0.5`` and 1.5 % where ``S > 1``. Besides the lattice metric, the error
is bilinear interpolation where ``S`` has a kink (at an obstacle corner and on the ridges where
two routes tie), which shrinks like ``1 / k``. Building takes ~2 ms per scene after a one-off
~20 ms per process for the scene-independent lattice geometry; evaluation runs at ~1.3e7
points/s for 1e6 points (~2e7 for batches of 1000).

A general scene (its own workspace, rectangles, circles, goal regions or points; not
:attr:`Scene.is_grid`) gets its lattice values from :func:`nmpc_gap.arena.lattice.geodesic_values`
instead (a regular lattice of spacing ``spacing``, default 0.05 m), evaluated by the same
bilinear interpolation except in lattice squares cut by an obstacle (see
:attr:`DistanceField.free_nodes`); grid scenes keep everything above, number for number.

Points outside ``W`` are clipped to ``W`` before evaluation. :meth:`DistanceField.__call__` is the
one numpy evaluation; the numba ``lattice_values`` of :mod:`nmpc_gap.arena.numba_kernels` and the
CasADi form of :mod:`nmpc_gap.calibration.nlp` are copies of it, each tested equal to it.
"""

from __future__ import annotations

import collections
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from nmpc_gap.arena.grid import (
    WORKSPACE_DIAGONAL,
    WORKSPACE_HIGH,
    WORKSPACE_LOW,
    cell_size,
    padded_masks,
)
from nmpc_gap.arena.lattice import DEFAULT_SPACING, geodesic_values, lattice_offsets
from nmpc_gap.arena.scene import Scene
from nmpc_gap.certify._validation import check_positive_int

__all__ = [
    "DEFAULT_SUBDIVISIONS",
    "DEFAULT_MAX_OFFSET",
    "DEFAULT_SPACING",
    "DistanceField",
    "distance_field",
    "lattice_offsets",
]

DEFAULT_SUBDIVISIONS: int = 8
"""Lattice nodes per cell edge ``k`` (spacing 0.05 m x 0.06 m on the paper's grid)."""

DEFAULT_MAX_OFFSET: int = 4
"""Neighbourhood radius of the lattice graph (48 edge directions)."""

_CACHE_SIZE = 256


@dataclass(frozen=True, eq=False)
class DistanceField:
    """Lattice representation of the shortest-path cost ``S`` of one scene.

    Build with :meth:`from_scene` (or the cached :func:`distance_field`); call it on points.

    Attributes
    ----------
    xs : ndarray (nx,)
        Lattice ``x`` coordinates, from -1.6 to 1.6.
    ys : ndarray (ny,)
        Lattice ``y`` coordinates, from -1.2 to 1.2.
    values : ndarray (ny, nx)
        ``S`` at the lattice nodes, ``values[j, i]`` at ``(xs[i], ys[j])``. All finite.
    reachable : ndarray (ny, nx) of bool
        Nodes with a path to a goal (the others hold the fill values described in the module
        docstring).
    unreachable_value : float
        The value given to free nodes with no path to a goal.
    subdivisions : int
        Lattice nodes per cell edge.
    max_offset : int
        Neighbourhood radius of the lattice graph.
    spacing : float or None
        ``None`` for the cell-aligned lattice of a grid scene; for a general scene (built by
        :func:`nmpc_gap.arena.lattice.geodesic_values`, ``subdivisions = 0``) the largest
        lattice spacing asked for, in metres.
    """

    xs: np.ndarray
    ys: np.ndarray
    values: np.ndarray
    reachable: np.ndarray
    unreachable_value: float
    subdivisions: int
    max_offset: int
    spacing: float | None = None
    free_nodes: np.ndarray | None = None
    """General scenes only: (ny, nx) 1.0 at the nodes outside the obstacles, else 0.0.
    Evaluation then weights only these corners of a lattice square (bilinear weights
    renormalised over them), so an obstacle node's fill value, which may come from the far side
    of a wall the lattice does not align with, never leaks into free space; a square with no
    free corner is plain bilinear."""

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_scene(
        cls,
        scene: Scene,
        *,
        subdivisions: int = DEFAULT_SUBDIVISIONS,
        max_offset: int = DEFAULT_MAX_OFFSET,
        spacing: float = DEFAULT_SPACING,
    ) -> DistanceField:
        """Precompute ``S`` on the lattice for ``scene`` (agents' poses are not used).

        A grid scene (:attr:`Scene.is_grid`) uses the cell-aligned lattice (``subdivisions``
        nodes per cell edge; ``spacing`` is not used); a general scene the regular lattice of
        :mod:`nmpc_gap.arena.lattice` (``spacing``; ``subdivisions`` is not used).

        Raises
        ------
        ValueError
            If the scene has no goal cell.
        """
        if not isinstance(scene, Scene):
            raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
        if not scene.is_grid:
            xs, ys, values, reach, unreachable, free = geodesic_values(
                scene, spacing=spacing, max_offset=max_offset
            )
            for arr in (xs, ys, values, reach):
                arr.setflags(write=False)
            free = np.asarray(free, dtype=float)
            free.setflags(write=False)
            return cls(xs=xs, ys=ys, values=values, reachable=reach,
                       unreachable_value=float(unreachable), subdivisions=0,
                       max_offset=int(max_offset), spacing=float(spacing), free_nodes=free)
        return cls._build(
            scene.obstacle_mask, scene.goal_mask, subdivisions=subdivisions, max_offset=max_offset
        )

    @classmethod
    def _build(
        cls,
        obstacle_mask: np.ndarray,
        goal_mask: np.ndarray,
        *,
        subdivisions: int,
        max_offset: int,
    ) -> DistanceField:
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import dijkstra

        k = check_positive_int("subdivisions", subdivisions)
        r = check_positive_int("max_offset", max_offset)
        if not goal_mask.any():
            raise ValueError("scene must have at least one goal cell to define S")
        rows, cols = obstacle_mask.shape
        geo = _lattice_geometry(rows, cols, k, r)
        nx, ny = geo.nx, geo.ny
        n_nodes = nx * ny

        blocked_d, squeeze_a_d, squeeze_d, goal_d = _classify(geo, obstacle_mask, goal_mask)
        node_blocked = blocked_d[geo.node_q]
        squeeze = squeeze_d[geo.node_q]
        goal_node = goal_d[geo.node_q]
        in_graph = ~(node_blocked | squeeze)
        endpoint_ok = in_graph | squeeze

        # ---- edges: every candidate edge at once
        src, dst = geo.src, geo.dst
        enters = blocked_d[geo.mid_patterns].any(axis=1)[geo.mid_inverse]
        ok = endpoint_ok[src] & endpoint_ok[dst] & ~enters
        g_src, g_dst = in_graph[src], in_graph[dst]
        both = ok & g_src & g_dst
        weights = np.where(both[geo.csr_edge], geo.csr_length, np.inf)  # inf: no edge
        graph = csr_matrix((weights, geo.csr_indices, geo.csr_indptr), shape=(n_nodes, n_nodes))
        sources = np.flatnonzero(goal_node & in_graph)
        values = dijkstra(graph, directed=True, indices=sources, min_only=True)

        reach = np.isfinite(values) & in_graph
        max_reach = float(values[reach].max()) if reach.any() else 0.0
        unreachable_value = max_reach + WORKSPACE_DIAGONAL
        values[in_graph & ~reach] = unreachable_value

        # ---- squeeze corners: the larger of the two one-sided limits
        sq_nodes = np.flatnonzero(squeeze)
        if sq_nodes.size:
            from_src = ok & ~g_src & g_dst  # corner -> graph node, direction +(di, dj)
            from_dst = ok & g_src & ~g_dst  # corner -> graph node, direction -(di, dj)
            corner_val = _squeeze_values(geo, from_src, from_dst, squeeze_a_d, sq_nodes, values,
                                         unreachable_value)
            values[sq_nodes] = corner_val
            reach[sq_nodes] = corner_val < unreachable_value

        values = values.reshape(ny, nx)
        _fill_obstacles(values, node_blocked.reshape(ny, nx), geo)
        reach = reach.reshape(ny, nx)
        for arr in (values, reach):
            arr.setflags(write=False)
        return cls(
            xs=geo.xs,
            ys=geo.ys,
            values=values,
            reachable=reach,
            unreachable_value=float(unreachable_value),
            subdivisions=k,
            max_offset=r,
        )

    # ------------------------------------------------------------------ evaluation
    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)`` of the lattice."""
        return self.values.shape  # type: ignore[return-value]

    def _locate(self, points: Any) -> tuple[np.ndarray, ...]:
        """Lattice square ``(i, j)`` and position ``(tx, ty)`` in it of ``W``-clipped points."""
        P = np.asarray(points, dtype=float)
        if P.ndim == 0 or P.shape[-1] != 2:
            raise ValueError(f"points must have shape (..., 2), got shape {P.shape}")
        nx, ny = self.xs.size, self.ys.size
        x0, y0, x1, y1 = self.xs[0], self.ys[0], self.xs[-1], self.ys[-1]
        sx = (nx - 1) / (x1 - x0)
        sy = (ny - 1) / (y1 - y0)
        # clip to W with maximum/minimum (np.clip's wrapper costs more than the work here)
        u = np.maximum(P[..., 0], x0, out=np.empty(P.shape[:-1]))
        np.minimum(u, x1, out=u)
        u -= x0
        u *= sx
        v = np.maximum(P[..., 1], y0, out=np.empty(P.shape[:-1]))
        np.minimum(v, y1, out=v)
        v -= y0
        v *= sy
        if not (
            np.isfinite(np.add.reduce(u, axis=None)) and np.isfinite(np.add.reduce(v, axis=None))
        ):
            raise ValueError("points must be finite (got NaN or inf)")
        i = np.minimum(u.astype(np.intp), nx - 2)
        j = np.minimum(v.astype(np.intp), ny - 2)
        u -= i
        v -= j
        return i, j, u, v

    def __call__(self, points: Any) -> np.ndarray:
        """``S`` at ``points`` (..., 2) -> (...,): bilinear on the lattice, ``W``-clipped."""
        i, j, tx, ty = self._locate(points)
        V = self.values.ravel()
        nx = self.xs.size
        f = j * nx + i
        v00 = V[f]
        v10 = V[f + 1]
        v01 = V[f + nx]
        v11 = V[f + nx + 1]
        if self.free_nodes is not None:
            return _masked_bilinear(self.free_nodes.ravel(), f, nx, tx, ty, v00, v10, v01, v11)
        lower = v00 + tx * (v10 - v00)
        upper = v01 + tx * (v11 - v01)
        return lower + ty * (upper - lower)

    def __repr__(self) -> str:
        ny, nx = self.values.shape
        if self.spacing is not None:
            return (f"DistanceField(general lattice {nx} x {ny}, spacing={self.spacing}, "
                    f"max_offset={self.max_offset})")
        return (
            f"DistanceField(lattice {nx} x {ny}, subdivisions={self.subdivisions}, "
            f"max_offset={self.max_offset}, max reachable S="
            f"{float(self.values[self.reachable].max()):.3f})"
        )


def _masked_bilinear(
    F: np.ndarray, f: np.ndarray, nx: int, tx: np.ndarray, ty: np.ndarray, *v: np.ndarray
) -> np.ndarray:
    """Bilinear with weights only on the free corners ``F`` (float 0/1), renormalised."""
    sx, sy = 1.0 - tx, 1.0 - ty
    w = (sx * sy * F[f], tx * sy * F[f + 1], sx * ty * F[f + nx], tx * ty * F[f + nx + 1])
    total = w[0] + w[1] + w[2] + w[3]
    masked = (w[0] * v[0] + w[1] * v[1] + w[2] * v[2] + w[3] * v[3]) / np.maximum(total, 1e-300)
    lower = v[0] + tx * (v[1] - v[0])
    plain = lower + ty * (v[2] + tx * (v[3] - v[2]) - lower)
    return np.where(total > 1e-12, masked, plain)


@dataclass(frozen=True, eq=False)
class _LatticeGeometry:
    """Scene-independent part of the lattice graph for one grid, ``k`` and ``max_offset``.

    Points of the plane are classified on the *doubled grid* of shape ``(2 rows + 1, 2 cols + 1)``:
    index ``q`` per axis is even (``q / 2``-th cell line) or odd (interior of cell ``q // 2``).
    """

    nx: int
    ny: int
    hx: float
    hy: float
    xs: np.ndarray
    ys: np.ndarray
    pad_rl: np.ndarray  # padded row of the cell below / above each doubled-grid row
    pad_rh: np.ndarray
    pad_cl: np.ndarray  # padded col of the cell left / right of each doubled-grid col
    pad_ch: np.ndarray
    node_q: np.ndarray  # (n_nodes,) flat doubled-grid index of each lattice node
    src: np.ndarray  # (n_edges,) candidate edges (every node pair at a primitive offset)
    dst: np.ndarray
    di: np.ndarray
    dj: np.ndarray
    length: np.ndarray
    mid_patterns: np.ndarray  # (n_patterns, n_pieces) distinct rows of the doubled-grid index
    mid_inverse: np.ndarray  # (n_edges,) each edge's row of mid_patterns (its pieces' midpoints)
    csr_indices: np.ndarray  # both directions of every candidate edge, in CSR order
    csr_indptr: np.ndarray
    csr_edge: np.ndarray  # candidate edge of each CSR entry
    csr_length: np.ndarray


def _classify(
    geo: _LatticeGeometry, obstacle_mask: np.ndarray, goal_mask: np.ndarray
) -> tuple[np.ndarray, ...]:
    """Flat doubled-grid masks: blocked, squeeze corners (free above-left & below-right), all
    squeeze corners, in a closed goal. Outside ``W`` counts as blocked."""
    blocked_pad, goal_pad = padded_masks(obstacle_mask, goal_mask)
    rl, rh, cl, chh = geo.pad_rl, geo.pad_rh, geo.pad_cl, geo.pad_ch
    b_ll = blocked_pad[np.ix_(rl, cl)]  # cell below-left of each doubled-grid point
    b_lh = blocked_pad[np.ix_(rl, chh)]  # below-right
    b_hl = blocked_pad[np.ix_(rh, cl)]  # above-left
    b_hh = blocked_pad[np.ix_(rh, chh)]  # above-right
    blocked_d = (b_ll & b_lh & b_hl & b_hh).ravel()
    squeeze_a_d = (b_ll & b_hh & ~b_lh & ~b_hl).ravel()  # free above-left & below-right
    squeeze_d = squeeze_a_d | (b_lh & b_hl & ~b_ll & ~b_hh).ravel()
    goal_d = (
        goal_pad[np.ix_(rl, cl)]
        | goal_pad[np.ix_(rl, chh)]
        | goal_pad[np.ix_(rh, cl)]
        | goal_pad[np.ix_(rh, chh)]
    ).ravel()
    return blocked_d, squeeze_a_d, squeeze_d, goal_d


def _squeeze_values(
    geo: _LatticeGeometry,
    from_src: np.ndarray,
    from_dst: np.ndarray,
    squeeze_a_d: np.ndarray,
    sq_nodes: np.ndarray,
    values: np.ndarray,
    unreachable_value: float,
) -> np.ndarray:
    """Value of each squeeze corner ``sq_nodes``: the larger of its two one-sided limits.

    ``from_src`` / ``from_dst`` select the candidate edges that leave a corner into the graph in
    direction ``+(di, dj)`` / ``-(di, dj)``; ``values`` holds the graph nodes' ``S``.
    """
    src, dst = geo.src, geo.dst
    corner = np.concatenate([src[from_src], dst[from_dst]])
    other = np.concatenate([dst[from_src], src[from_dst]])
    sx = np.concatenate([geo.di[from_src], -geo.di[from_dst]])
    sy = np.concatenate([geo.dj[from_src], -geo.dj[from_dst]])
    length = np.concatenate([geo.length[from_src], geo.length[from_dst]])
    # which of the corner's two free cells the edge leaves into (0 or 1)
    side = np.where(
        squeeze_a_d[geo.node_q[corner]],
        ~((sx <= 0) & (sy >= 0)),  # 0: above-left, 1: below-right
        ~((sx >= 0) & (sy >= 0)),  # 0: above-right, 1: below-left
    ).astype(np.intp)
    pos = np.full(geo.nx * geo.ny, -1, dtype=np.intp)
    pos[sq_nodes] = np.arange(sq_nodes.size)
    side_min = np.full((sq_nodes.size, 2), np.inf)
    np.minimum.at(side_min, (pos[corner], side), values[other] + length)
    side_min[~np.isfinite(side_min)] = unreachable_value
    return side_min.max(axis=1)


def _fill_obstacles(values: np.ndarray, blocked: np.ndarray, geo: _LatticeGeometry) -> None:
    """Obstacle interior nodes of ``values`` (ny, nx), in place: the nearest non-blocked node's
    value plus the distance to it."""
    from scipy import ndimage

    if blocked.any():
        d, (jj, ii) = ndimage.distance_transform_edt(
            blocked, sampling=(geo.hy, geo.hx), return_indices=True
        )
        values[blocked] = values[jj[blocked], ii[blocked]] + d[blocked]


def _doubled(coord: np.ndarray, scale: int) -> np.ndarray:
    """Doubled-grid index of integer coordinates on lines every ``scale`` units."""
    return 2 * (coord // scale) + (coord % scale != 0)


def _unique_rows(a: np.ndarray, n_values: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(a, axis=0, return_inverse=True)`` for ints in ``[0, n_values)``, fast.

    Each row is packed into one int64 when it fits (a 1-D unique is ~10x faster than the
    row-wise one), else falls back to ``axis=0``.
    """
    bits = max(1, int(n_values - 1).bit_length())
    if bits * a.shape[1] > 63:
        u, inv = np.unique(a, axis=0, return_inverse=True)
        return u, inv.reshape(-1)
    shifts = (bits * np.arange(a.shape[1] - 1, -1, -1)).astype(np.int64)
    keys = (a.astype(np.int64) << shifts).sum(axis=1)
    _, first, inv = np.unique(keys, return_index=True, return_inverse=True)
    return a[first], inv.reshape(-1)


@functools.lru_cache(maxsize=16)
def _lattice_geometry(rows: int, cols: int, k: int, max_offset: int) -> _LatticeGeometry:
    """Candidate edges and their segment-midpoint classification (see :class:`_LatticeGeometry`).

    Between two consecutive crossings of cell lines an edge's segment lies in one closed cell;
    the midpoint of that piece decides whether the piece enters an obstacle (inside a cell: the
    cell is an obstacle; on a cell line, i.e. running along an edge: the cells on both sides are
    blocked). Crossings happen at parameters ``a/|di|`` and ``b/|dj|``, so the midpoints are
    multiples of ``1 / L`` with ``L = 2 |di| |dj|``; the classification is exact integer
    arithmetic. A primitive offset passes through no lattice node (so no cell corner) between
    its ends.
    """
    cw, ch = cell_size((rows, cols))
    nx, ny = cols * k + 1, rows * k + 1
    q_cols, q_rows = 2 * cols + 1, 2 * rows + 1
    qc, qr = np.arange(q_cols), np.arange(q_rows)
    flat = np.arange(nx * ny).reshape(ny, nx)
    node_q = (
        _doubled(np.arange(ny), k)[:, None] * q_cols + _doubled(np.arange(nx), k)[None, :]
    ).ravel()
    src_l, dst_l, di_l, dj_l, len_l, mid_l = [], [], [], [], [], []
    offsets = lattice_offsets(max_offset)
    n_pieces = int(np.max(np.abs(offsets).sum(axis=1)))
    for di, dj in offsets.tolist():
        i0, i1 = max(0, -di), nx - max(0, di)
        j0, j1 = max(0, -dj), ny - max(0, dj)
        if i0 >= i1 or j0 >= j1:
            continue
        I = np.arange(i0, i1)
        J = np.arange(j0, j1)
        adi, adj = abs(di), abs(dj)
        L = 2 * max(adi, 1) * max(adj, 1)
        x_breaks = {a * L // adi for a in range(adi + 1)} if adi else {0, L}
        y_breaks = {b * L // adj for b in range(adj + 1)} if adj else {0, L}
        breaks = np.array(sorted(x_breaks | y_breaks))
        mids = (breaks[:-1] + breaks[1:]) // 2
        mids = np.concatenate([mids, np.full(n_pieces - mids.size, mids[-1])])
        qx = _doubled(I[None, :] * L + mids[:, None] * di, k * L)  # (pieces, nI)
        qy = _doubled(J[None, :] * L + mids[:, None] * dj, k * L)  # (pieces, nJ)
        mq = qy[:, :, None] * q_cols + qx[:, None, :]  # (pieces, nJ, nI)
        n = I.size * J.size
        src_l.append(flat[j0:j1, i0:i1].ravel())
        dst_l.append(flat[j0 + dj : j1 + dj, i0 + di : i1 + di].ravel())
        di_l.append(np.full(n, di))
        dj_l.append(np.full(n, dj))
        len_l.append(np.full(n, math.hypot(di * cw / k, dj * ch / k)))
        mid_l.append(mq.reshape(n_pieces, n).T)
    rl = qr // 2 + (qr % 2)
    cl = qc // 2 + (qc % 2)
    src, dst = np.concatenate(src_l), np.concatenate(dst_l)
    length = np.concatenate(len_l)
    # ~45 edges share each pattern of pieces: classify the patterns, then look the edges up
    patterns, inverse = _unique_rows(np.concatenate(mid_l), q_cols * q_rows)
    # a fixed CSR structure with both directions (Dijkstra then needs no symmetrisation);
    # per scene only the weights change (inf = blocked)
    n_nodes = nx * ny
    both_src = np.concatenate([src, dst])
    order = np.lexsort((np.concatenate([dst, src]), both_src))
    indptr = np.zeros(n_nodes + 1, dtype=np.int32)
    np.cumsum(np.bincount(both_src, minlength=n_nodes), out=indptr[1:])
    edge = np.concatenate([np.arange(src.size)] * 2)[order]
    geo = _LatticeGeometry(
        nx=nx,
        ny=ny,
        hx=cw / k,
        hy=ch / k,
        xs=np.linspace(WORKSPACE_LOW[0], WORKSPACE_HIGH[0], nx),
        ys=np.linspace(WORKSPACE_LOW[1], WORKSPACE_HIGH[1], ny),
        pad_rl=rl,
        pad_rh=qr // 2 + 1,
        pad_cl=cl,
        pad_ch=qc // 2 + 1,
        node_q=node_q,
        src=src,
        dst=dst,
        di=np.concatenate(di_l),
        dj=np.concatenate(dj_l),
        length=length,
        mid_patterns=np.ascontiguousarray(patterns).astype(np.int32),
        mid_inverse=inverse.reshape(-1).astype(np.intp),
        csr_indices=np.concatenate([dst, src])[order].astype(np.int32),
        csr_indptr=indptr,
        csr_edge=edge,
        csr_length=length[edge],
    )
    for arr in (geo.xs, geo.ys, geo.node_q, geo.src, geo.dst, geo.length, geo.mid_patterns,
                geo.mid_inverse, geo.csr_indices, geo.csr_indptr, geo.csr_edge, geo.csr_length):
        arr.setflags(write=False)
    return geo


@functools.lru_cache(maxsize=_CACHE_SIZE)
def _cached_field(
    obstacles: tuple[tuple[int, int], ...],
    goals: tuple[tuple[int, int], ...],
    grid_shape: tuple[int, int],
    subdivisions: int,
    max_offset: int,
) -> DistanceField:
    layout = Scene(obstacles=obstacles, goals=goals, agent=(0.0, 0.0, 0.0), grid_shape=grid_shape)
    return DistanceField.from_scene(layout, subdivisions=subdivisions, max_offset=max_offset)


_GENERAL_CACHE: collections.OrderedDict[Any, DistanceField] = collections.OrderedDict()


def distance_field(
    scene: Scene,
    *,
    subdivisions: int = DEFAULT_SUBDIVISIONS,
    max_offset: int = DEFAULT_MAX_OFFSET,
    spacing: float = DEFAULT_SPACING,
) -> DistanceField:
    """:meth:`DistanceField.from_scene`, cached (LRU, 256 layouts) on the scene's static
    geometry (:attr:`Scene.layout_key`): agents' poses do not change ``S``.
    ``distance_field.cache_clear()`` empties the cache."""
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    if scene.is_grid:
        return _cached_field(scene.obstacles, scene.goals, scene.grid_shape, subdivisions,
                             max_offset)
    key = (scene.layout_key, max_offset, spacing)
    field = _GENERAL_CACHE.get(key)
    if field is None:
        field = DistanceField.from_scene(scene, max_offset=max_offset, spacing=spacing)
        _GENERAL_CACHE[key] = field
        if len(_GENERAL_CACHE) > _CACHE_SIZE:
            _GENERAL_CACHE.popitem(last=False)
    else:
        _GENERAL_CACHE.move_to_end(key)
    return field


def _cache_clear() -> None:
    _cached_field.cache_clear()
    _GENERAL_CACHE.clear()


distance_field.cache_clear = _cache_clear  # type: ignore[attr-defined]
distance_field.cache_info = _cached_field.cache_info  # type: ignore[attr-defined]
