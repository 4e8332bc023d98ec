"""The traveling-salesman cost model of the TSP experiment (paper Section IV-A).

A tour is a row of node indices; its cost ``J`` is the closed-tour length. For small instances
every tour with node 0 first is enumerated (:func:`enumerate_tours`), which gives the exact
optimum ``J*`` and the exact law of ``J`` under uniform sampling (:func:`all_tours` builds the
orderings by insertion, :func:`tour_lengths` sums edge lengths in row chunks).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "MAX_ENUMERATION_NODES",
    "TourLength",
    "TourEnumeration",
    "all_tours",
    "distance_matrix",
    "tour_lengths",
    "enumerate_tours",
    "random_nodes",
]

MAX_ENUMERATION_NODES = 12
"""``all_tours`` refuses more nodes: 11! rows of 12 int8 are already 479 MB."""


def distance_matrix(nodes: np.ndarray) -> np.ndarray:
    """Euclidean distances ``(n, n)`` between the rows of ``nodes`` ``(n, 2)``."""
    nodes = np.asarray(nodes, dtype=float)
    if nodes.ndim != 2 or nodes.shape[0] < 2:
        raise ValueError(f"nodes must have shape (n, d) with n >= 2, got shape {nodes.shape}")
    return np.linalg.norm(nodes[:, None, :] - nodes[None, :, :], axis=-1)


def all_tours(n_nodes: int, first: int = 0) -> np.ndarray:
    """All ``(n_nodes-1)!`` orderings of ``0..n_nodes-1`` that start with ``first``.

    Built without a loop over tours: the permutations of ``k`` items are made from those of
    ``k-1`` items by inserting item ``k-1`` at each of the ``k`` positions (one block copy per
    position). Returns an ``int8`` array of shape ``((n_nodes-1)!, n_nodes)``.
    """
    if isinstance(n_nodes, bool) or not isinstance(n_nodes, (int, np.integer)):
        raise TypeError(f"n_nodes must be an integer, got {n_nodes!r}")
    if not 2 <= n_nodes <= MAX_ENUMERATION_NODES:
        raise ValueError(f"n_nodes must be in [2, {MAX_ENUMERATION_NODES}], got {n_nodes}")
    if not 0 <= first < n_nodes:
        raise ValueError(f"first must be in [0, {n_nodes - 1}], got {first}")
    m = n_nodes - 1
    perms = np.zeros((1, 0), dtype=np.int8)
    for k in range(m):
        rows = perms.shape[0]
        out = np.empty((rows * (k + 1), k + 1), dtype=np.int8)
        for pos in range(k + 1):
            block = out[pos * rows : (pos + 1) * rows]
            block[:, :pos] = perms[:, :pos]
            block[:, pos] = k
            block[:, pos + 1 :] = perms[:, pos:]
        perms = out
    rest = np.array([i for i in range(n_nodes) if i != first], dtype=np.int8)
    tours = np.empty((perms.shape[0], n_nodes), dtype=np.int8)
    tours[:, 0] = first
    tours[:, 1:] = rest[perms]
    return tours


def tour_lengths(tours: np.ndarray, dist: np.ndarray, chunk_size: int = 65536) -> np.ndarray:
    """Closed-tour lengths ``sum_i ||w_{p_i} - w_{p_{i+1}}|| + ||w_{p_last} - w_{p_0}||``.

    ``tours`` is ``(n, |W|)`` (any integer dtype, or floats holding integers); rows are processed
    ``chunk_size`` at a time. Each row's edges are added in the same order whatever the chunking,
    so a tour's length is bit-identical whether it is evaluated alone or in the enumeration.
    """
    tours = np.asarray(tours)
    if tours.ndim != 2 or tours.shape[1] != dist.shape[0]:
        raise ValueError(
            f"tours must have shape (n, {dist.shape[0]}), got shape {tours.shape}"
        )
    n, m = tours.shape
    out = np.empty(n)
    for start in range(0, n, chunk_size):
        block = tours[start : start + chunk_size].astype(np.intp, copy=False)
        total = dist[block[:, m - 1], block[:, 0]].copy()
        for i in range(m - 1):
            total += dist[block[:, i], block[:, i + 1]]
        out[start : start + chunk_size] = total
    return out


class TourLength:
    """Vectorised TSP cost ``J(p)`` (closed tour length) over a fixed node set."""

    def __init__(self, nodes: np.ndarray, chunk_size: int = 65536) -> None:
        self.nodes = np.asarray(nodes, dtype=float)
        self.dist = distance_matrix(self.nodes)
        self.chunk_size = int(chunk_size)

    def __call__(self, tours: np.ndarray) -> np.ndarray:
        return tour_lengths(tours, self.dist, self.chunk_size)


@dataclass(frozen=True, eq=False)
class TourEnumeration:
    """Every tour with node 0 first and its length (the finite decision space, enumerated)."""

    tours: np.ndarray
    lengths: np.ndarray

    @property
    def optimum_index(self) -> int:
        return int(np.argmin(self.lengths))

    @property
    def optimum_length(self) -> float:
        """``J*``, the exact optimum."""
        return float(self.lengths[self.optimum_index])

    @property
    def optimum_tour(self) -> np.ndarray:
        return self.tours[self.optimum_index]


def enumerate_tours(cost: TourLength) -> TourEnumeration:
    """Enumerate all ``(|W|-1)!`` tours starting at node 0 and their lengths (exact ``J*``)."""
    tours = all_tours(cost.dist.shape[0], first=0)
    return TourEnumeration(tours=tours, lengths=cost(tours))


def random_nodes(seed: int, n_nodes: int = 10) -> np.ndarray:
    """The instance for ``seed``: ``n_nodes`` points uniform in the unit square."""
    g = np.random.default_rng(np.random.SeedSequence([int(seed), 0x75B]))
    return g.random((n_nodes, 2))
