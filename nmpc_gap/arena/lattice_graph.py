"""The cell-aligned lattice graph of a grid scene's ``S`` (:mod:`nmpc_gap.arena.distance_field`).

:func:`lattice_geometry` is the scene-independent part, cached per grid, ``k`` and
``max_offset``: the lattice nodes, every candidate edge at a primitive offset and the doubled-grid
classification of its pieces, a fixed CSR structure with both directions, and the same edges as
fixed offsets on a padded lattice (for the compiled search).
:func:`lattice_values` is the per-scene part with numpy and :func:`scipy.sparse.csgraph.dijkstra`:
the nodes' classification, the edges that do not enter an obstacle, the multi-source Dijkstra
from the goal nodes, the unreachable constant and the squeeze corners' values (the module
docstring of :mod:`nmpc_gap.arena.distance_field` states the rules);
:func:`nmpc_gap.arena.field_kernels.lattice_values` is its compiled copy.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from nmpc_gap.arena.grid import (
    WORKSPACE_DIAGONAL,
    WORKSPACE_HIGH,
    WORKSPACE_LOW,
    cell_size,
    padded_masks,
)
from nmpc_gap.arena.lattice import lattice_offsets

__all__ = ["LatticeGeometry", "lattice_geometry", "lattice_values"]


@dataclass(frozen=True, eq=False)
class LatticeGeometry:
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
    csr_pattern: np.ndarray  # row of mid_patterns of each CSR entry's edge (int16 / int32)
    # the same edges on the lattice padded by max_offset nodes per side (compiled search):
    # node n is padded node pad_node[n]; offset o leads from padded node p to p + pad_delta[o]
    # with length pad_length[o] and the pattern pad_pattern[p * n_offsets + o]
    pad_node: np.ndarray  # (n_nodes,) int64
    pad_delta: np.ndarray  # (n_offsets,) int64
    pad_length: np.ndarray  # (n_offsets,) float64
    pad_pattern: np.ndarray  # (n_padded * n_offsets,) int16 / int32 (0 off the lattice)
    n_padded: int


def _classify(
    geo: LatticeGeometry, obstacle_mask: np.ndarray, goal_mask: np.ndarray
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
    geo: LatticeGeometry,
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


def _padded_neighbours(
    nx: int, ny: int, pad: int, indptr: np.ndarray, indices: np.ndarray, pattern: np.ndarray,
    length: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """The CSR edges as fixed offsets on the lattice padded by ``pad`` nodes per side.

    Returns ``(pad_node, pad_delta, pad_length, pad_pattern, n_padded)``: every CSR entry
    ``u -> v`` is the offset ``o`` with ``pad_node[v] = pad_node[u] + pad_delta[o]``, its length
    ``pad_length[o]`` (one length per offset, checked) and its pattern
    ``pad_pattern[pad_node[u] * n_offsets + o]``; an offset that leaves the lattice lands on a
    padding node. ``pad`` must be at least the largest offset.
    """
    nxp, nyp = nx + 2 * pad, ny + 2 * pad
    n_nodes = nx * ny
    u = np.repeat(np.arange(n_nodes), np.diff(indptr))
    v = indices.astype(np.int64)
    di, dj = v % nx - u % nx, v // nx - u // nx
    if di.size and max(int(np.abs(di).max()), int(np.abs(dj).max())) > pad:
        raise ValueError(f"pad must be at least the largest offset, got {pad}")
    offsets, o = np.unique(np.stack([di, dj], axis=1), axis=0, return_inverse=True)
    o = o.reshape(-1)
    n_off = offsets.shape[0]
    pad_length = np.zeros(n_off)
    pad_length[o] = length
    if not np.array_equal(pad_length[o], length):
        raise AssertionError("an offset of the lattice graph has more than one length")
    nodes = np.arange(n_nodes)
    pad_node = ((nodes // nx + pad) * nxp + nodes % nx + pad).astype(np.int64)
    pad_delta = (offsets[:, 1] * nxp + offsets[:, 0]).astype(np.int64)
    pad_pattern = np.zeros(nxp * nyp * n_off, dtype=pattern.dtype)
    pad_pattern[pad_node[u] * n_off + o] = pattern
    return pad_node, pad_delta, pad_length, pad_pattern, nxp * nyp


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
def lattice_geometry(rows: int, cols: int, k: int, max_offset: int) -> LatticeGeometry:
    """Candidate edges and their segment-midpoint classification (see :class:`LatticeGeometry`).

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
    csr_indices = np.concatenate([dst, src])[order].astype(np.int32)
    csr_pattern = inverse.reshape(-1)[edge].astype(
        np.int16 if patterns.shape[0] < 2**15 else np.int32)  # small: the hot loop reads it
    pad_node, pad_delta, pad_length, pad_pattern, n_padded = _padded_neighbours(
        nx, ny, max_offset, indptr, csr_indices, csr_pattern, length[edge])
    geo = LatticeGeometry(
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
        csr_indices=csr_indices,
        csr_indptr=indptr,
        csr_edge=edge,
        csr_length=length[edge],
        csr_pattern=csr_pattern,
        pad_node=pad_node,
        pad_delta=pad_delta,
        pad_length=pad_length,
        pad_pattern=pad_pattern,
        n_padded=n_padded,
    )
    for arr in (geo.xs, geo.ys, geo.node_q, geo.src, geo.dst, geo.length, geo.mid_patterns,
                geo.mid_inverse, geo.csr_indices, geo.csr_indptr, geo.csr_edge, geo.csr_length,
                geo.csr_pattern, geo.pad_node, geo.pad_delta, geo.pad_length, geo.pad_pattern):
        arr.setflags(write=False)
    return geo


def lattice_values(
    geo: LatticeGeometry, obstacle_mask: np.ndarray, goal_mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(values, reachable, node_blocked, unreachable_value)`` of the flat lattice nodes with
    numpy and scipy's Dijkstra; obstacle-interior nodes are left ``inf`` (the caller fills
    them). :func:`nmpc_gap.arena.field_kernels.lattice_values` is the compiled copy."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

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
    return values, reach, node_blocked, unreachable_value
