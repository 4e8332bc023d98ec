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
two routes tie), which shrinks like ``1 / k``. Building takes ~2 ms per scene with numpy and
scipy's Dijkstra, and less than half that with the compiled copy of steps 2-3 and the squeeze
corners (:mod:`nmpc_gap.arena.field_kernels`, used when numba is installed; the same numbers,
tested), after a one-off ~20 ms per process for the scene-independent lattice geometry
(:mod:`nmpc_gap.arena.lattice_graph`); evaluation runs at ~1.3e7 points/s for 1e6 points (~2e7
for batches of 1000).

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
    padded_masks,
)
from nmpc_gap.arena.lattice import DEFAULT_SPACING, geodesic_values, lattice_offsets
from nmpc_gap.arena.lattice_graph import LatticeGeometry, lattice_geometry, lattice_values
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
        compiled: bool | None = None,
    ) -> DistanceField:
        """Precompute ``S`` on the lattice for ``scene`` (agents' poses are not used).

        A grid scene (:attr:`Scene.is_grid`) uses the cell-aligned lattice (``subdivisions``
        nodes per cell edge; ``spacing`` is not used); a general scene the regular lattice of
        :mod:`nmpc_gap.arena.lattice` (``spacing``; ``subdivisions`` is not used).

        ``compiled`` picks how a grid scene's lattice values are computed, with the same
        numbers either way: ``None`` (default) the compiled kernel of
        :mod:`nmpc_gap.arena.field_kernels` when numba is installed, else numpy and scipy's
        Dijkstra; ``False`` always numpy and scipy; ``True`` the kernel (ImportError without
        numba).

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
        if compiled not in (None, True, False):
            raise ValueError(f"compiled must be None, True or False, got {compiled!r}")
        return cls._build(
            scene.obstacle_mask, scene.goal_mask, subdivisions=subdivisions, max_offset=max_offset,
            compiled=compiled,
        )

    @classmethod
    def _build(
        cls,
        obstacle_mask: np.ndarray,
        goal_mask: np.ndarray,
        *,
        subdivisions: int,
        max_offset: int,
        compiled: bool | None = None,
    ) -> DistanceField:
        k = check_positive_int("subdivisions", subdivisions)
        r = check_positive_int("max_offset", max_offset)
        if not goal_mask.any():
            raise ValueError("scene must have at least one goal cell to define S")
        rows, cols = obstacle_mask.shape
        geo = lattice_geometry(rows, cols, k, r)
        kernel = _field_kernel() if compiled is None else (
            _field_kernel(required=True) if compiled else None)
        if kernel is not None:
            blocked_pad, goal_pad = padded_masks(obstacle_mask, goal_mask)
            values, reach, node_blocked, unreachable_value = kernel.lattice_values(
                blocked_pad, goal_pad, geo.pad_rl, geo.pad_rh, geo.pad_cl, geo.pad_ch,
                geo.node_q, geo.nx, geo.mid_patterns, geo.csr_indices, geo.csr_indptr,
                geo.csr_pattern, geo.csr_length, geo.pad_node, geo.pad_delta, geo.pad_length,
                geo.pad_pattern, geo.n_padded, WORKSPACE_DIAGONAL)
        if kernel is None or math.isnan(unreachable_value):
            values, reach, node_blocked, unreachable_value = lattice_values(
                geo, obstacle_mask, goal_mask)
        values = values.reshape(geo.ny, geo.nx)
        blocked = node_blocked.reshape(geo.ny, geo.nx)
        if kernel is None or not kernel.fill_obstacles(values, blocked, geo.hy, geo.hx):
            _fill_obstacles(values, blocked, geo)
        reach = reach.reshape(geo.ny, geo.nx)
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
        consts = self.__dict__.get("_locate_constants")
        if consts is None:  # Python floats of the lattice's numbers (the same values)
            nx, ny = self.xs.size, self.ys.size
            x0, y0, x1, y1 = self.xs[0], self.ys[0], self.xs[-1], self.ys[-1]
            consts = (nx, ny, *(float(c) for c in (x0, y0, x1, y1, (nx - 1) / (x1 - x0),
                                                   (ny - 1) / (y1 - y0))))
            object.__setattr__(self, "_locate_constants", consts)
        nx, ny, x0, y0, x1, y1, sx, sy = consts
        # clip to W with maximum/minimum (np.clip's wrapper costs more than the work here)
        u = np.maximum(P[..., 0], x0, out=np.empty(P.shape[:-1]))
        np.minimum(u, x1, out=u)
        u -= x0
        u *= sx
        v = np.maximum(P[..., 1], y0, out=np.empty(P.shape[:-1]))
        np.minimum(v, y1, out=v)
        v -= y0
        v *= sy
        # NaN survives the clip (inf does not): the sums are finite iff every point is
        if not math.isfinite(np.add.reduce(u, axis=None) + np.add.reduce(v, axis=None)):
            raise ValueError("points must be finite (got NaN or inf)")
        i = u.astype(np.intp)
        np.minimum(i, nx - 2, out=i)
        j = v.astype(np.intp)
        np.minimum(j, ny - 2, out=j)
        u -= i
        v -= j
        return i, j, u, v

    def __call__(self, points: Any) -> np.ndarray:
        """``S`` at ``points`` (..., 2) -> (...,): bilinear on the lattice, ``W``-clipped.

        ``lower = v00 + tx (v10 - v00)``, ``upper = v01 + tx (v11 - v01)``, ``S = lower + ty
        (upper - lower)``; on a grid scene's lattice the corner values and differences of each
        square come from one table (built on first use, the same numbers).
        """
        i, j, tx, ty = self._locate(points)
        nx = self.xs.size
        f = j * nx + i
        if self.free_nodes is None and f.ndim:
            corners = self.__dict__.get("_corners")
            if corners is None:  # [v00, v10 - v00, v01, v11 - v01] of every square's corner f
                V = self.values.ravel()
                m = V.size - nx - 1
                corners = np.stack([V[:m], V[1:m + 1] - V[:m], V[nx:nx + m],
                                    V[nx + 1:nx + 1 + m] - V[nx:nx + m]])
                corners.setflags(write=False)
                object.__setattr__(self, "_corners", corners)
            v00, d0, v01, d1 = corners.take(f, axis=1)
            lower = tx * d0
            lower += v00
            upper = tx * d1
            upper += v01
            upper -= lower
            upper *= ty
            upper += lower
            return upper
        V = self.values.ravel()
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


def _field_kernel(required: bool = False) -> Any:
    """The module :mod:`~nmpc_gap.arena.field_kernels` (compiled ``lattice_values`` and
    ``fill_obstacles``), or None without numba (``required``: raise the ImportError instead)."""
    try:
        from nmpc_gap.arena import field_kernels
    except ImportError:
        if required:
            raise
        return None
    return field_kernels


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


def _fill_obstacles(values: np.ndarray, blocked: np.ndarray, geo: LatticeGeometry) -> None:
    """Obstacle interior nodes of ``values`` (ny, nx), in place: the nearest non-blocked node's
    value plus the distance to it (scipy; :func:`nmpc_gap.arena.field_kernels.fill_obstacles`
    is the compiled copy)."""
    from scipy import ndimage

    if blocked.any():
        jj, ii = ndimage.distance_transform_edt(
            blocked, sampling=(geo.hy, geo.hx), return_distances=False, return_indices=True
        )
        # the distances only where they are used, with scipy's arithmetic for them
        j, i = np.nonzero(blocked)
        fj, fi = jj[j, i], ii[j, i]
        dy = (fj - j).astype(np.float64) * geo.hy
        dx = (fi - i).astype(np.float64) * geo.hx
        values[j, i] = values[fj, fi] + np.sqrt(dy * dy + dx * dx)


@functools.lru_cache(maxsize=_CACHE_SIZE)
def _cached_field(
    obstacles: tuple[tuple[int, int], ...],
    goals: tuple[tuple[int, int], ...],
    grid_shape: tuple[int, int],
    subdivisions: int,
    max_offset: int,
) -> DistanceField:
    # the masks Scene.obstacle_mask / goal_mask of these (already checked) cells
    masks = []
    for cells in (obstacles, goals):
        mask = np.zeros(grid_shape, dtype=bool)
        if cells:
            r, c = np.array(cells).T
            mask[r, c] = True
        masks.append(mask)
    return DistanceField._build(*masks, subdivisions=subdivisions, max_offset=max_offset)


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
