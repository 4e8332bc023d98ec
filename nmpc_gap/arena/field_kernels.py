"""Compiled (numba) copy of the grid distance field's per-scene build (``nmpc-gap[fast]``).

:func:`lattice_values` does what :func:`nmpc_gap.arena.lattice_graph.lattice_values` does with
numpy and :func:`scipy.sparse.csgraph.dijkstra`: classify the doubled grid, find shortest paths
from the goal nodes over the candidate edges that do not enter an obstacle, give unreachable free
nodes their constant and squeeze corners the larger of their two one-sided limits. The values
are the same numbers: a node's shortest-path value is the unique fixed point of
``d[v] = min_u (d[u] + w(u, v))`` in floating point (every weight is positive and far above the
rounding of the sums, so each addition increases the value), whatever the order in which an
implementation scans the nodes, and each sum ``d[u] + w`` is the one scipy forms. Tested equal
to the scipy path on many scenes. This module imports numba at import time; the distance field
loads it lazily and uses scipy when numba is not installed.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["lattice_values"]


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

    n_nodes = node_q.size
    node_blocked = np.empty(n_nodes, dtype=np.bool_)
    squeeze = np.empty(n_nodes, dtype=np.bool_)
    in_graph = np.empty(n_nodes, dtype=np.bool_)
    for n in range(n_nodes):
        q = node_q[n]
        node_blocked[n] = blocked_d[q]
        squeeze[n] = squeeze_d[q]
        in_graph[n] = not (blocked_d[q] or squeeze_d[q])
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
    values = np.full(n_nodes, np.inf)
    reach = np.zeros(n_nodes, dtype=np.bool_)
    w_min = np.inf
    w_max = 0.0
    for k in range(csr_length.size):
        w_min = min(w_min, csr_length[k])
        w_max = max(w_max, csr_length[k])
    inv_width = 1.0 / w_min
    n_buckets = int(n_nodes * w_max * inv_width) + 2  # a simple path has < n_nodes edges
    head = np.full(n_buckets, -1, dtype=np.int64)
    tail = np.full(n_buckets, -1, dtype=np.int64)
    capacity = n_nodes + csr_indices.size
    entry_node = np.empty(capacity, dtype=np.int64)
    entry_key = np.empty(capacity)
    entry_next = np.empty(capacity, dtype=np.int64)
    n_entries = 0
    for n in range(n_nodes):
        if goal_d[node_q[n]] and in_graph[n]:
            values[n] = 0.0
            entry_node[n_entries], entry_key[n_entries], entry_next[n_entries] = n, 0.0, -1
            if head[0] < 0:
                head[0] = n_entries
            else:
                entry_next[tail[0]] = n_entries
            tail[0] = n_entries
            n_entries += 1
    for bucket in range(n_buckets):
        e = head[bucket]
        while e >= 0:
            u, d = entry_node[e], entry_key[e]
            e = entry_next[e]
            if d != values[u]:  # a stale entry: the node's value dropped since
                continue
            for k in range(csr_indptr[u], csr_indptr[u + 1]):
                v = csr_indices[k]
                candidate = d + csr_length[k]
                if candidate >= values[v] or not in_graph[v] or enters[csr_pattern[k]]:
                    continue
                values[v] = candidate
                if n_entries == capacity:  # only if nodes were rescanned: give up
                    return values, reach, node_blocked, np.nan
                b = min(int(candidate * inv_width), n_buckets - 1)
                b = max(b, bucket)  # never behind the bucket being scanned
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

    any_reach = False
    max_reach = 0.0
    for n in range(n_nodes):
        if in_graph[n] and np.isfinite(values[n]):
            reach[n] = True
            if not any_reach or values[n] > max_reach:
                max_reach = values[n]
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
