"""Compiled (numba) copy of the grid distance field's per-scene build (``nmpc-gap[fast]``).

:func:`lattice_values` does what :func:`nmpc_gap.arena.lattice_graph.lattice_values` does with
numpy and :func:`scipy.sparse.csgraph.dijkstra`: classify the doubled grid, find shortest paths
from the goal nodes over the candidate edges that do not enter an obstacle, give unreachable free
nodes their constant and squeeze corners the larger of their two one-sided limits. The values
are the same numbers: a node's shortest-path value is the unique fixed point of
``d[v] = min_u (d[u] + w(u, v))`` in floating point (every weight is positive and far above the
rounding of the sums, so each addition increases the value), whatever the order in which an
implementation scans the nodes and their edges, and each sum ``d[u] + w`` is the one scipy
forms. The search walks each node's edges as the fixed offsets of
:attr:`~nmpc_gap.arena.lattice_graph.LatticeGeometry.pad_delta` on a padded lattice (no index
lists to read); it is the same edge set as the CSR structure scipy searches.

:func:`fill_obstacles` is :func:`nmpc_gap.arena.distance_field._fill_obstacles` (scipy's
``distance_transform_edt`` feature transform, then nearest value plus distance): the same
separable Voronoi algorithm (Maurer, Qi & Raghavan 2003) with scipy's floating-point operations
in scipy's order, so it picks the same nearest node, ties included. Both are tested equal to the
scipy path on many scenes. This module imports numba at import time; the distance field loads it
lazily and uses scipy when numba is not installed.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["lattice_values", "fill_obstacles"]


@numba.njit(cache=True, fastmath=False)
def lattice_values(
    blocked_pad: np.ndarray,
    goal_pad: np.ndarray,
    pad_rl: np.ndarray,
    pad_rh: np.ndarray,
    pad_cl: np.ndarray,
    pad_ch: np.ndarray,
    node_q: np.ndarray,
    nx: int,
    mid_patterns: np.ndarray,
    csr_indices: np.ndarray,
    csr_indptr: np.ndarray,
    csr_pattern: np.ndarray,
    csr_length: np.ndarray,
    pad_node: np.ndarray,
    pad_delta: np.ndarray,
    pad_length: np.ndarray,
    pad_pattern: np.ndarray,
    n_padded: int,
    diagonal: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """``(values, reachable, node_blocked, unreachable_value)`` over the flat lattice nodes.

    ``values`` holds ``S`` at graph nodes and squeeze corners and ``inf`` at obstacle-interior
    nodes (filled afterwards by the caller); the arguments are the padded masks and fields of
    the scene-independent :class:`~nmpc_gap.arena.lattice_graph.LatticeGeometry`. An
    ``unreachable_value`` of NaN means the kernel gave up (its entry buffer, enough when every
    node is scanned once, ran out) and the caller computes the values with scipy instead.
    """
    # the doubled grid: blocked, squeeze corners (free above-left & below-right / all), goal
    q_rows, q_cols = pad_rl.size, pad_cl.size
    n_q = q_rows * q_cols
    blocked_d = np.empty(n_q, dtype=np.bool_)
    squeeze_a_d = np.empty(n_q, dtype=np.bool_)
    squeeze_d = np.empty(n_q, dtype=np.bool_)
    goal_d = np.empty(n_q, dtype=np.bool_)
    for a in range(q_rows):
        rl, rh = pad_rl[a], pad_rh[a]
        for b in range(q_cols):
            cl, ch = pad_cl[b], pad_ch[b]
            b_ll, b_lh = blocked_pad[rl, cl], blocked_pad[rl, ch]
            b_hl, b_hh = blocked_pad[rh, cl], blocked_pad[rh, ch]
            q = a * q_cols + b
            blocked_d[q] = b_ll and b_lh and b_hl and b_hh
            squeeze_a_d[q] = b_ll and b_hh and not b_lh and not b_hl
            squeeze_d[q] = squeeze_a_d[q] or (b_lh and b_hl and not b_ll and not b_hh)
            goal_d[q] = goal_pad[rl, cl] or goal_pad[rl, ch] or goal_pad[rh, cl] or goal_pad[rh, ch]

    # the search's values on the padded lattice: -inf at every node that is not a graph node
    # (padding, obstacle interior, squeeze corner), so one comparison rejects an edge to it
    n_nodes = node_q.size
    node_blocked = np.empty(n_nodes, dtype=np.bool_)
    squeeze = np.empty(n_nodes, dtype=np.bool_)
    in_graph = np.empty(n_nodes, dtype=np.bool_)
    work = np.full(n_padded, -np.inf)
    for n in range(n_nodes):
        q = node_q[n]
        node_blocked[n] = blocked_d[q]
        squeeze[n] = squeeze_d[q]
        in_graph[n] = not (blocked_d[q] or squeeze_d[q])
        if in_graph[n]:
            work[pad_node[n]] = np.inf
    # an edge enters an obstacle iff a piece of its pattern is blocked
    n_patterns, n_pieces = mid_patterns.shape
    enters = np.zeros(n_patterns, dtype=np.bool_)
    for p in range(n_patterns):
        for k in range(n_pieces):
            if blocked_d[mid_patterns[p, k]]:
                enters[p] = True
                break

    # Shortest paths from the goal nodes over the edges between graph nodes that do not enter
    # an obstacle, by label correcting over buckets of the shortest edge's width: a node is
    # (re)scanned whenever its value drops, so the result is the fixed point whatever the
    # order, and with these buckets nearly every node is scanned once.
    n_offsets = pad_delta.size
    w_min = np.inf
    w_max = 0.0
    for o in range(n_offsets):
        w_min = min(w_min, pad_length[o])
        w_max = max(w_max, pad_length[o])
    inv_width = 1.0 / w_min
    n_buckets = int(n_nodes * w_max * inv_width) + 2  # a simple path has < n_nodes edges
    # each bucket a linked list of entries; head is set to -1 up to the last bucket used (top)
    head = np.empty(n_buckets, dtype=np.int64)
    tail = np.empty(n_buckets, dtype=np.int64)
    head[0] = -1
    top = 0
    capacity = n_nodes + csr_indices.size
    entry_node = np.empty(capacity, dtype=np.int64)
    entry_key = np.empty(capacity)
    entry_next = np.empty(capacity, dtype=np.int64)
    n_entries = 0
    for n in range(n_nodes):
        if goal_d[node_q[n]] and in_graph[n]:
            work[pad_node[n]] = 0.0
            entry_node[n_entries], entry_key[n_entries] = pad_node[n], 0.0
            entry_next[n_entries] = -1
            if head[0] < 0:
                head[0] = n_entries
            else:
                entry_next[tail[0]] = n_entries
            tail[0] = n_entries
            n_entries += 1
    bucket = 0
    while bucket <= top:
        e = head[bucket]
        while e >= 0:
            u, d = entry_node[e], entry_key[e]
            e = entry_next[e]
            if d != work[u]:  # a stale entry: the node's value dropped since
                continue
            base = u * n_offsets
            for o in range(n_offsets):
                v = u + pad_delta[o]
                candidate = d + pad_length[o]
                if candidate >= work[v] or enters[pad_pattern[base + o]]:
                    continue
                work[v] = candidate
                if n_entries == capacity:  # only if nodes were rescanned: give up
                    return work, node_blocked, node_blocked, np.nan
                b = min(int(candidate * inv_width), n_buckets - 1)
                b = max(b, bucket)  # never behind the bucket being scanned
                while top < b:
                    top += 1
                    head[top] = -1
                entry_node[n_entries], entry_key[n_entries] = v, candidate
                entry_next[n_entries] = -1
                if head[b] < 0:
                    head[b] = n_entries
                else:
                    entry_next[tail[b]] = n_entries
                tail[b] = n_entries
                n_entries += 1
                if b == bucket and e < 0:  # appended to the bucket being scanned
                    e = tail[b]
        bucket += 1

    values = np.full(n_nodes, np.inf)
    reach = np.zeros(n_nodes, dtype=np.bool_)
    any_reach = False
    max_reach = 0.0
    for n in range(n_nodes):
        if in_graph[n]:
            value = work[pad_node[n]]
            values[n] = value
            if np.isfinite(value):
                reach[n] = True
                if not any_reach or value > max_reach:
                    max_reach = value
                any_reach = True
    unreachable = max_reach + diagonal
    for n in range(n_nodes):
        if in_graph[n] and not reach[n]:
            values[n] = unreachable

    # squeeze corners: the larger of the two one-sided limits over the edges that leave the
    # corner into the graph without entering an obstacle, on the side they leave into
    for c in range(n_nodes):
        if not squeeze[c]:
            continue
        side_min = np.array([np.inf, np.inf])
        ci, cj = c % nx, c // nx
        above_left = squeeze_a_d[node_q[c]]
        for k in range(csr_indptr[c], csr_indptr[c + 1]):
            other = csr_indices[k]
            if not in_graph[other] or enters[csr_pattern[k]]:
                continue
            sx, sy = other % nx - ci, other // nx - cj  # the direction from the corner
            if above_left:  # 0: above-left, 1: below-right
                side = 0 if (sx <= 0 and sy >= 0) else 1
            else:  # 0: above-right, 1: below-left
                side = 0 if (sx >= 0 and sy >= 0) else 1
            candidate = values[other] + csr_length[k]
            if candidate < side_min[side]:
                side_min[side] = candidate
        low = side_min[0] if np.isfinite(side_min[0]) else unreachable
        high = side_min[1] if np.isfinite(side_min[1]) else unreachable
        value = low if low >= high else high
        values[c] = value
        reach[c] = value < unreachable
    return values, reach, node_blocked, unreachable


@numba.njit(cache=True, fastmath=False)
def _voronoi_line(
    f0: np.ndarray, f1: np.ndarray, n: int, fixed: int, along_cols: bool, s0: float, s1: float,
    g: np.ndarray, out0: np.ndarray, out1: np.ndarray,
) -> bool:
    """scipy's ``_VoronoiFT`` on one line: ``f0`` / ``f1`` the (row, col) features along it
    (``f0 < 0``: none), ``fixed`` the line's index across it, ``s0`` / ``s1`` the sampling of
    rows / cols. Writes each point's nearest feature to ``out0`` / ``out1``; False (nothing
    written) if the line has no feature."""
    sa, sc = (s1, s0) if along_cols else (s0, s1)
    # the features' Voronoi cells along the line (a stack g), removal rule and arithmetic as scipy
    top = -1
    for ii in range(n):
        if f0[ii] < 0:
            continue
        fd = np.float64(f1[ii] if along_cols else f0[ii])
        tw = np.float64((f0[ii] if along_cols else f1[ii]) - fixed) * sc
        w_r = 0.0 + tw * tw
        while top >= 1:
            i1, i2 = g[top], g[top - 1]
            a1 = np.float64(f1[i1] if along_cols else f0[i1])
            a = (a1 - np.float64(f1[i2] if along_cols else f0[i2])) * sa
            b = (fd - a1) * sa
            c = a + b
            tu = np.float64((f0[i2] if along_cols else f1[i2]) - fixed) * sc
            tv = np.float64((f0[i1] if along_cols else f1[i1]) - fixed) * sc
            u_r = 0.0 + tu * tu
            v_r = 0.0 + tv * tv
            if c * v_r - b * u_r - a * w_r - a * b * c <= 0.0:
                break
            top -= 1
        top += 1
        g[top] = ii
    if top < 0:
        return False
    # each point's nearest feature: walk the stack (ties keep the earlier one)
    last, l = top, 0
    for ii in range(n):
        k = g[l]
        if along_cols:
            t0, t1 = np.float64(f0[k] - fixed) * s0, np.float64(f1[k] - ii) * s1
        else:
            t0, t1 = np.float64(f0[k] - ii) * s0, np.float64(f1[k] - fixed) * s1
        delta1 = 0.0 + t0 * t0 + t1 * t1
        while l < last:
            k = g[l + 1]
            if along_cols:
                t0, t1 = np.float64(f0[k] - fixed) * s0, np.float64(f1[k] - ii) * s1
            else:
                t0, t1 = np.float64(f0[k] - ii) * s0, np.float64(f1[k] - fixed) * s1
            delta2 = 0.0 + t0 * t0 + t1 * t1
            if delta1 <= delta2:
                break
            delta1 = delta2
            l += 1
        k = g[l]
        out0[ii], out1[ii] = f0[k], f1[k]
    return True


@numba.njit(cache=True, fastmath=False)
def fill_obstacles(values: np.ndarray, blocked: np.ndarray, hy: float, hx: float) -> bool:
    """Obstacle interior nodes of ``values`` (ny, nx), in place: the nearest non-blocked node's
    value plus the distance to it, that node being the one of scipy's
    ``distance_transform_edt(blocked, sampling=(hy, hx), return_indices=True)``. False (nothing
    changed) if every node is blocked."""
    ny, nx = blocked.shape
    m = max(ny, nx)
    f0 = np.empty(m, dtype=np.int64)
    f1 = np.empty(m, dtype=np.int64)
    g = np.empty(m, dtype=np.int64)
    # pass 1, along each column (kept transposed: col_r[c, r], col_c[c, r])
    col_r = np.empty((nx, ny), dtype=np.int64)
    col_c = np.empty((nx, ny), dtype=np.int64)
    any_free = False
    for c in range(nx):
        has_blocked = False
        for r in range(ny):
            f0[r], f1[r] = (-1, 0) if blocked[r, c] else (r, c)
            has_blocked = has_blocked or blocked[r, c]
        if not has_blocked:  # every node is its own nearest (distance 0, the others' > 0)
            col_r[c, :ny] = f0[:ny]
            col_c[c, :ny] = f1[:ny]
            any_free = True
        elif _voronoi_line(f0, f1, ny, c, False, hy, hx, g, col_r[c], col_c[c]):
            any_free = True
        else:
            col_r[c, :] = -1
            col_c[c, :] = 0
    if not any_free:
        return False
    # pass 2, along each row, and the fill
    near_r = np.empty(nx, dtype=np.int64)
    near_c = np.empty(nx, dtype=np.int64)
    for r in range(ny):
        has_blocked = False
        for c in range(nx):
            f0[c], f1[c] = col_r[c, r], col_c[c, r]
            has_blocked = has_blocked or blocked[r, c]
        if not has_blocked:  # every node is its own nearest
            continue
        _voronoi_line(f0, f1, nx, r, True, hy, hx, g, near_r, near_c)
        for i in range(nx):
            if blocked[r, i]:
                fj, fi = near_r[i], near_c[i]
                dy = np.float64(fj - r) * hy
                dx = np.float64(fi - i) * hx
                values[r, i] = values[fj, fi] + np.sqrt(dy * dy + dx * dx)
    return True
