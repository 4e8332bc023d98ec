"""Scenes of the paper's NMPC example (Section IV-C), their distribution, and the barrier ``h``.

A :class:`Scene` is one environment ``d = [x_a, x_o, SO, g]`` of the paper's set ``D``: static
obstacle cells ``SO``, goal cells ``g``, the controlled agent's start pose ``x_a`` and the
uncontrolled agents' start poses ``x_o``, on the grid of :mod:`nmpc_gap.arena.grid` (whose module
docstring states the cell, obstacle and goal edge conventions). :class:`SceneDistribution` /
:func:`sample_scene` draw uniformly from ``D`` (the paper's three rules), and :func:`barrier` is
eq. (robotarium_barrier). A scene may also have a general geometry (its own workspace,
rectangles, circles, goal regions and points, agents' radii: :mod:`nmpc_gap.arena.geometry`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.arena import geometry, grid
from nmpc_gap.arena.geometry import Rectangle, Shape
from nmpc_gap.arena.grid import (
    EDGE_TOLERANCE,
    GRID_SHAPE,
    WORKSPACE_DIAGONAL,
    WORKSPACE_HIGH,
    WORKSPACE_LOW,
    cell_size,
    check_cells,
    check_grid_shape,
    check_points,
)
from nmpc_gap.arena.scene_fields import (
    DistributionDict,
    check_general,
    check_pose,
    check_radii,
    check_shapes,
    check_workspace,
    frozen_array,
    geometry_dict,
    geometry_kwargs,
    goal_connected,
    radius_excess,
    reachable_cells,
)
from nmpc_gap.arena.unicycle import COLLISION_DISTANCE, ROBOT_RADIUS
from nmpc_gap.certify._validation import (
    as_generator,
    check_nonnegative_float,
    check_positive_int,
)
from nmpc_gap.certify.records import NOT_SERIALISED, CertificateError, SerializableCertificate

__all__ = [
    "BARRIER_MARGIN",
    "BARRIER_OBSTACLE_VALUE",
    "Scene",
    "SceneDistribution",
    "sample_scene",
    "barrier",
    "nearest_distance",
]

BARRIER_MARGIN: float = 0.18
"""Safety distance between agents in eq. (robotarium_barrier), metres."""

BARRIER_OBSTACLE_VALUE: float = -5.0
"""Value of ``h`` inside a static obstacle (and outside ``W``)."""

_TWO_PI = 2.0 * math.pi


# --------------------------------------------------------------------------------------- Scene
@dataclass(frozen=True)
class Scene(SerializableCertificate):
    """One operating environment ``d = [x_a, x_o, SO, g]`` (paper Section IV-C).

    Frozen and hashable; equality and hashing use the fields only. Cells are stored sorted, so
    two scenes with the same obstacle and goal *sets* are equal. Headings are wrapped to
    ``[0, 2 pi)``. The constructor checks that cells are in the grid, unique, and that obstacles
    and goals are disjoint, and that every pose is finite and inside ``W``; it does not require
    the agents to start in free cells (that is :class:`SceneDistribution`'s rule (2)).

    Parameters
    ----------
    obstacles : sequence of (row, col)
        Static obstacle cells ``SO``.
    goals : sequence of (row, col)
        Goal cells ``g``.
    agent : (x, y, heading)
        Start pose ``x_a`` of the controlled agent.
    others : sequence of (x, y, heading)
        Start poses ``x_o`` of the uncontrolled agents (any number, including none).
    grid_shape : (rows, cols)
        Grid laid over the workspace; default ``(5, 8)``.
    workspace : Rectangle, optional
        The closed workspace; default (``None``) the paper's ``W = [-1.6, 1.6] x [-1.2, 1.2]``.
        A rectangle equal to ``W`` is stored as ``None``.
    obstacle_shapes : sequence of Rectangle / Circle
        Static obstacles besides the cells (open sets; :mod:`nmpc_gap.arena.geometry`).
    goal_shapes : sequence of Rectangle / Circle / Point
        Goal regions besides the cells (closed; a :class:`~.geometry.Point` is a disc of radius
        ``tolerance``).
    agent_radius : float
        Radius of the controlled agent (default ``ROBOT_RADIUS = 0.055`` m).
    other_radii : sequence of float, optional
        Radius of each uncontrolled agent (default ``ROBOT_RADIUS`` each). Two agents collide
        closer than the sum of their radii; the barrier ``h`` keeps the paper's extra clearance
        (``margin - 2 ROBOT_RADIUS = 0.07`` m) beyond that sum (:func:`barrier`).

    A scene with the paper's workspace and no shapes is a *grid scene* (:attr:`is_grid`): every
    number about it (masks, ``S``, feasibility, ``to_dict``) is what it was before shapes
    existed. Any other scene is *general*: its obstacles are the union of its obstacle cells
    (cells of the grid over its workspace) and shapes, its goals likewise, ``S`` comes from the
    general lattice builder (:mod:`nmpc_gap.arena.lattice`), its masks are rasterisations
    (:func:`~.geometry.rasterise`), and the constructor also refuses a goal whose centre lies in
    an obstacle and an agent starting in an obstacle.
    """

    obstacles: tuple[tuple[int, int], ...]
    goals: tuple[tuple[int, int], ...]
    agent: tuple[float, float, float]
    others: tuple[tuple[float, float, float], ...] = ()
    grid_shape: tuple[int, int] = GRID_SHAPE
    workspace: Rectangle | None = field(default=None, metadata=NOT_SERIALISED)
    obstacle_shapes: tuple[Shape, ...] = field(default=(), metadata=NOT_SERIALISED)
    goal_shapes: tuple[Shape, ...] = field(default=(), metadata=NOT_SERIALISED)
    agent_radius: float = field(default=ROBOT_RADIUS, metadata=NOT_SERIALISED)
    other_radii: tuple[float, ...] | None = field(default=None, metadata=NOT_SERIALISED)

    KIND: ClassVar[str] = "nmpc_gap.Scene"
    SCHEMA_VERSION: ClassVar[int] = 1

    def __post_init__(self) -> None:
        shape = check_grid_shape(self.grid_shape)
        obstacles = check_cells("obstacles", self.obstacles, shape)
        goals = check_cells("goals", self.goals, shape)
        both = sorted(set(obstacles) & set(goals))
        if both:
            raise ValueError(
                f"obstacles and goals must be disjoint, both contain {both[0]}"
                + (f" (and {len(both) - 1} more)" if len(both) > 1 else "")
            )
        ws = check_workspace(self.workspace)
        object.__setattr__(self, "workspace", ws)
        lo, hi = self.workspace_low, self.workspace_high
        agent = check_pose("agent", self.agent, lo, hi)
        if isinstance(self.others, str | bytes) or not isinstance(
            self.others, Sequence | np.ndarray
        ):
            raise TypeError(
                f"others must be a sequence of poses (x, y, heading), got {self.others!r:.80}"
            )
        others = tuple(check_pose(f"others[{k}]", p, lo, hi) for k, p in enumerate(self.others))
        obs_shapes = check_shapes("obstacle_shapes", self.obstacle_shapes, lo, hi, points=False)
        goal_shapes = check_shapes("goal_shapes", self.goal_shapes, lo, hi, points=True)
        agent_radius = check_nonnegative_float("agent_radius", self.agent_radius)
        radii = check_radii(self.other_radii, len(others))
        object.__setattr__(self, "grid_shape", shape)
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "goals", goals)
        object.__setattr__(self, "agent", agent)
        object.__setattr__(self, "others", others)
        object.__setattr__(self, "obstacle_shapes", obs_shapes)
        object.__setattr__(self, "goal_shapes", goal_shapes)
        object.__setattr__(self, "agent_radius", agent_radius)
        object.__setattr__(self, "other_radii", radii)
        if not self.is_grid:
            check_general(self)

    # pickling / copying carry only the fields (the cached masks are rebuilt on demand)
    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.obstacles, self.goals, self.agent, self.others, self.grid_shape,
                             self.workspace, self.obstacle_shapes, self.goal_shapes,
                             self.agent_radius, self.other_radii))

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON dict; a grid scene with default radii has exactly the fields of schema 1,
        any other scene adds a ``"geometry"`` entry (workspace, shapes, radii)."""
        out = super().to_dict()
        if not (self.is_grid and self.has_default_radii):
            out["geometry"] = geometry_dict(self)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scene:
        """Inverse of :meth:`to_dict`; a malformed field raises :class:`CertificateError`."""
        try:
            cls.validate_dict(data)
            kwargs = {name: data[name] for name in cls.schema()}
            if data.get("geometry") is not None:
                kwargs.update(geometry_kwargs(data["geometry"]))
            return cls(**kwargs)
        except CertificateError:
            raise
        except (TypeError, ValueError) as exc:
            raise CertificateError(f"Scene: {exc}") from exc

    # ------------------------------------------------------------------ geometry
    @property
    def rows(self) -> int:
        return self.grid_shape[0]

    @property
    def cols(self) -> int:
        return self.grid_shape[1]

    @property
    def cell_size(self) -> tuple[float, float]:
        """``(width, height)`` of a cell in metres: ``(0.4, 0.48)`` for the 5 x 8 grid."""
        return cell_size(self.grid_shape, self.workspace_low, self.workspace_high)

    @cached_property
    def is_grid(self) -> bool:
        """The paper's workspace and no shapes (obstacles and goals are cells only)."""
        return self.workspace is None and not self.obstacle_shapes and not self.goal_shapes

    @cached_property
    def has_default_radii(self) -> bool:
        """Every agent has radius ``ROBOT_RADIUS`` (the barrier is the paper's)."""
        return self.agent_radius == ROBOT_RADIUS and all(
            r == ROBOT_RADIUS for r in (self.other_radii or ())
        )

    @cached_property
    def workspace_low(self) -> np.ndarray:
        """Lower-left corner of the workspace (``WORKSPACE_LOW`` for the paper's ``W``)."""
        return WORKSPACE_LOW if self.workspace is None else frozen_array(self.workspace.low)

    @cached_property
    def workspace_high(self) -> np.ndarray:
        """Upper-right corner of the workspace (read-only)."""
        return WORKSPACE_HIGH if self.workspace is None else frozen_array(self.workspace.high)

    @cached_property
    def workspace_diagonal(self) -> float:
        """Length of the workspace's diagonal (4 m for ``W``)."""
        if self.workspace is None:
            return WORKSPACE_DIAGONAL
        return float(np.hypot(*(self.workspace_high - self.workspace_low)))

    @cached_property
    def obstacle_regions(self) -> tuple[Shape, ...]:
        """Every obstacle as a shape: the cells as rectangles, then :attr:`obstacle_shapes`."""
        return self._cell_rectangles(self.obstacles) + self.obstacle_shapes

    @cached_property
    def goal_regions(self) -> tuple[Shape, ...]:
        """Every goal as a shape: the cells as rectangles, then :attr:`goal_shapes`."""
        return self._cell_rectangles(self.goals) + self.goal_shapes

    def _cell_rectangles(self, cells: tuple[tuple[int, int], ...]) -> tuple[Shape, ...]:
        out = []
        for r, c in cells:
            low, high = self.cell_bounds(r, c)
            out.append(Rectangle(tuple(low.tolist()), tuple(high.tolist())))
        return tuple(out)

    @property
    def layout_key(self) -> tuple[Any, ...]:
        """Hashable static geometry (what ``S`` depends on): cells, grid, workspace, shapes."""
        return (self.obstacles, self.goals, self.grid_shape, self.workspace,
                self.obstacle_shapes, self.goal_shapes)

    def collision_distances(self) -> np.ndarray:
        """``(m,)``: the controlled agent collides with uncontrolled agent ``o`` closer than
        ``agent_radius + other_radii[o]`` (``COLLISION_DISTANCE`` = 0.11 m by default)."""
        if self.has_default_radii:
            return np.full(len(self.others), COLLISION_DISTANCE)
        return self.agent_radius + np.array(self.other_radii or (), dtype=float)

    @property
    def agent_position(self) -> np.ndarray:
        """``P x_a``: the controlled agent's start position, shape (2,)."""
        return np.array(self.agent[:2])

    @property
    def other_positions(self) -> np.ndarray:
        """``P x_o`` for every uncontrolled agent, shape (m, 2) (``m`` may be 0)."""
        return np.array([p[:2] for p in self.others], dtype=float).reshape(-1, 2)

    @cached_property
    def obstacle_mask(self) -> np.ndarray:
        """Read-only bool array (rows, cols), ``[row, col]`` True for obstacle cells (general
        scene: also the cells its obstacle shapes cover, :func:`~.geometry.rasterise`)."""
        return self._mask(self.obstacles, self.obstacle_shapes)

    @cached_property
    def goal_mask(self) -> np.ndarray:
        """Read-only bool array (rows, cols), ``[row, col]`` True for goal cells (general scene:
        also the cells its goal shapes cover)."""
        return self._mask(self.goals, self.goal_shapes)

    @cached_property
    def free_mask(self) -> np.ndarray:
        """Read-only bool array (rows, cols): cells that are neither obstacle nor goal."""
        m = ~(self.obstacle_mask | self.goal_mask)
        m.setflags(write=False)
        return m

    @cached_property
    def padded_masks(self) -> tuple[np.ndarray, np.ndarray]:
        """``(obstacles, goals)`` masks with a one-cell border (:func:`~.grid.padded_masks`).

        The obstacle mask's border is blocked (outside ``W``); the numba feasibility kernel
        probes it as :meth:`in_obstacle` does.
        """
        return grid.padded_masks(self.obstacle_mask, self.goal_mask)

    def _mask(self, cells: tuple[tuple[int, int], ...], shapes: tuple[Shape, ...]) -> np.ndarray:
        m = np.zeros(self.grid_shape, dtype=bool)
        if cells:
            r, c = np.array(cells).T
            m[r, c] = True
        if shapes:
            m |= geometry.rasterise(shapes, self.workspace_low, self.workspace_high,
                                    self.grid_shape)
        m.setflags(write=False)
        return m

    def cell_index(self, points: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(rows, cols)`` int arrays of the cells containing ``points`` (..., 2).

        Cells are half-open ``[x0, x1) x [y0, y1)``; the top and right edges of ``W`` belong to
        the last row / column and points outside ``W`` are clipped to the nearest cell.
        """
        return grid.cell_index(check_points("points", points), self.grid_shape,
                               self.workspace_low, self.workspace_high)

    def in_obstacle(self, points: Any) -> np.ndarray:
        """Bool (...,): ``points`` inside the (open) union of obstacle cells.

        A point on an obstacle edge that borders a free cell, a goal or the outside of ``W`` is
        *not* in the obstacle (a robot may drive along the edge); a point on the edge shared by
        two obstacle cells is. (On the border of ``W`` beside an obstacle a point is not in the
        obstacle; :mod:`nmpc_gap.arena.distance_field` closes that zero-width corridor for paths.)
        """
        P = check_points("points", points)
        if not self.is_grid:
            return geometry.in_union_interior(P, self.obstacle_regions, self.workspace_low,
                                              self.workspace_high, EDGE_TOLERANCE)
        pad, _ = self.padded_masks
        if P.ndim < 2:
            r_lo, r_hi, c_lo, c_hi = grid.probe_indices(P, self.grid_shape)
            blocked = pad[r_lo, c_lo] & pad[r_lo, c_hi] & pad[r_hi, c_lo] & pad[r_hi, c_hi]
            return blocked & grid.in_workspace(P)
        x, y = P[..., 0], P[..., 1]  # the same numbers, fewer numpy calls
        return grid.probe_obstacle(pad, x, y, self.grid_shape, outside=False)

    def in_goal(self, points: Any) -> np.ndarray:
        """Bool (...,): ``points`` inside a closed goal cell (edges and corners included)."""
        P = check_points("points", points)
        if not self.is_grid:
            return geometry.in_any(P, self.goal_regions, EDGE_TOLERANCE)
        _, pad = self.padded_masks
        r_lo, r_hi, c_lo, c_hi = grid.probe_indices(P, self.grid_shape)
        return pad[r_lo, c_lo] | pad[r_lo, c_hi] | pad[r_hi, c_lo] | pad[r_hi, c_hi]

    def in_workspace(self, points: Any) -> np.ndarray:
        """Bool (...,): ``points`` inside the closed workspace (``W`` for a grid scene)."""
        return grid.in_workspace(check_points("points", points), self.workspace_low,
                                 self.workspace_high)

    def cell_bounds(self, row: int, col: int) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` corners (each shape (2,)) of cell ``(row, col)``."""
        r, c = grid.check_cell(row, col, self.grid_shape)
        return grid.cell_bounds(r, c, self.grid_shape, self.workspace_low, self.workspace_high)

    def cell_center(self, row: int, col: int) -> np.ndarray:
        """Centre (x, y) of cell ``(row, col)``, shape (2,)."""
        low, high = self.cell_bounds(row, col)
        return 0.5 * (low + high)

    def free_cells(self) -> tuple[tuple[int, int], ...]:
        """Cells that are neither obstacle nor goal, in row-major order."""
        r, c = np.nonzero(self.free_mask)
        return tuple(zip(r.tolist(), c.tolist(), strict=True))

    def reachable_mask(self, start: tuple[int, int] | None = None) -> np.ndarray:
        """Bool (rows, cols): cells 4-connected to ``start`` through non-obstacle cells.

        ``start`` defaults to the controlled agent's cell. Goals are passable. Only edge-sharing
        cells are neighbours: two obstacles touching at a corner close the diagonal between them.
        """
        if start is None:
            row, col = self.cell_index(self.agent_position)
            start = (int(row), int(col))
        r0, c0 = grid.check_cell(*start, self.grid_shape)
        return reachable_cells(~self.obstacle_mask, r0, c0)

    def goal_reachable(self) -> bool:
        """Rule (3): a 4-connected path of non-obstacle cells joins the agent's cell to a goal."""
        return bool(np.any(self.reachable_mask() & self.goal_mask))


# --------------------------------------------------------------------------- SceneDistribution
@dataclass(frozen=True)
class SceneDistribution(DistributionDict):
    """Uniform distribution over the paper's environment set ``D`` (Section IV-C).

    A draw is uniform over the scenes that satisfy the paper's three rules:

    1. ``n_obstacles`` static obstacle cells and ``n_goals`` goal cells, all distinct, chosen
       uniformly among the grid's cells;
    2. the controlled and uncontrolled agents start uniformly in the free cells (neither
       obstacle nor goal; uniform over the union of their area, independently of each other)
       with headings uniform in ``[0, 2 pi)``;
    3. at least one path of non-obstacle cells joins the controlled agent's cell to a goal cell.
       Paths are 4-connected (cells sharing an edge): a diagonal squeeze between two obstacles
       touching at a corner has zero width, not a passage a robot of radius 0.055 m can use.

    Sampling is rejection over whole scenes, so the result is exactly uniform on ``D``.
    """

    KIND: ClassVar[str] = "nmpc_gap.SceneDistribution"

    n_obstacles: int = 8
    """Number of static obstacle cells ``SO`` (paper: 8)."""
    n_goals: int = 3
    """Number of goal cells ``g`` (paper: 3); at least 1."""
    n_others: int = 1
    """Number of uncontrolled agents ``x_o`` (paper: 1)."""
    grid_shape: tuple[int, int] = GRID_SHAPE
    """``(rows, cols)`` of the grid over ``W`` (paper: 5 x 8)."""
    max_tries: int = 10_000
    """Rejection-sampling budget per scene; exceeded -> ``RuntimeError``."""
    min_separation: float = 0.0
    """Extra rule (not in the paper, 0 = off): every uncontrolled agent starts at least this far
    (metres) from the controlled agent, e.g. ``0.18`` so that the barrier ``h`` starts >= 0."""

    def __post_init__(self) -> None:
        shape = check_grid_shape(self.grid_shape)
        object.__setattr__(self, "grid_shape", shape)
        n_obs = check_positive_int("n_obstacles", self.n_obstacles, minimum=0)
        n_goals = check_positive_int("n_goals", self.n_goals, minimum=1)
        check_positive_int("n_others", self.n_others, minimum=0)
        check_positive_int("max_tries", self.max_tries, minimum=1)
        sep = check_nonnegative_float("min_separation", self.min_separation)
        object.__setattr__(self, "min_separation", sep)
        n_cells = shape[0] * shape[1]
        if n_obs + n_goals > n_cells - 1:
            raise ValueError(
                f"n_obstacles + n_goals must be <= {n_cells - 1} (the {shape[0]} x {shape[1]} "
                f"grid needs a free cell for the agents), got n_obstacles={n_obs}, "
                f"n_goals={n_goals}"
            )

    def sample(self, rng: int | np.random.Generator | None = None) -> Scene:
        """One scene, uniform on ``D``; everything is drawn from ``rng``.

        Raises
        ------
        RuntimeError
            If no scene satisfying the rules was drawn in ``max_tries`` attempts.
        """
        g = as_generator(rng)
        rows, cols = self.grid_shape
        n_cells = rows * cols
        n_obs, n_goals, n_oth = self.n_obstacles, self.n_goals, self.n_others
        w, h = cell_size(self.grid_shape)
        size = np.array([w, h])
        sep2 = self.min_separation**2
        for _ in range(self.max_tries):
            chosen = g.choice(n_cells, size=n_obs + n_goals, replace=False)
            obs, goals = chosen[:n_obs], chosen[n_obs:]
            kind = np.zeros(n_cells, dtype=np.int8)  # 0 free, 1 obstacle, 2 goal
            kind[obs] = 1
            kind[goals] = 2
            free = np.flatnonzero(kind == 0)
            cells = free[g.integers(0, free.size, size=1 + n_oth)]
            offsets = g.random((1 + n_oth, 2))
            headings = _TWO_PI * g.random(1 + n_oth)
            rc = np.stack([cells // cols, cells % cols], axis=1)  # (row, col)
            pos = WORKSPACE_LOW + (rc[:, ::-1] + offsets) * size
            if sep2 > 0 and n_oth and np.any(np.sum((pos[1:] - pos[0]) ** 2, axis=1) < sep2):
                continue
            if not goal_connected(kind.tolist(), int(cells[0]), rows, cols):
                continue
            poses = np.column_stack([pos, headings]).tolist()
            return Scene(
                obstacles=tuple(divmod(int(i), cols) for i in obs),
                goals=tuple(divmod(int(i), cols) for i in goals),
                agent=tuple(poses[0]),
                others=tuple(tuple(p) for p in poses[1:]),
                grid_shape=self.grid_shape,
            )
        raise RuntimeError(
            "no scene satisfying the rules (goal reachable"
            + (f", min_separation={self.min_separation}" if sep2 > 0 else "")
            + f") was found in max_tries={self.max_tries} attempts with "
            f"n_obstacles={n_obs}, n_goals={n_goals} on a {rows} x {cols} grid"
        )


def sample_scene(
    rng: int | np.random.Generator | None = None,
    *,
    n_obstacles: int = 8,
    n_goals: int = 3,
    n_others: int = 1,
    grid_shape: tuple[int, int] = GRID_SHAPE,
    max_tries: int = 10_000,
    min_separation: float = 0.0,
) -> Scene:
    """One scene drawn uniformly from ``D``: ``SceneDistribution(...).sample(rng)``."""
    dist = SceneDistribution(n_obstacles, n_goals, n_others, grid_shape, max_tries, min_separation)
    return dist.sample(rng)


# ------------------------------------------------------------------------------------ barrier
def barrier(
    positions: Any,
    scene: Scene,
    other_positions: Any = None,
    margin: float = BARRIER_MARGIN,
) -> np.ndarray:
    """The barrier ``h`` of eq. (robotarium_barrier), vectorised.

    ``h(p) = -5`` if ``p`` is in a static obstacle (see :meth:`Scene.in_obstacle`) or outside
    the workspace, else ``min_o ||p - p_o|| - margin`` over the uncontrolled agents. With no
    uncontrolled agent, ``h`` is the workspace's diagonal (4.0 for ``W``) outside obstacles:
    finite, positive, and larger than any value an agent inside the workspace could give.

    Radii: ``margin`` is the paper's distance for two agents of radius ``ROBOT_RADIUS``; a scene
    whose agents have other radii uses ``||p - p_o|| - margin - (r_a + r_o - 2 ROBOT_RADIUS)``,
    i.e. the sum of the radii plus the paper's clearance ``margin - 2 ROBOT_RADIUS``. With the
    default radii that extra term is exactly 0 (and not computed): the paper's number.

    Parameters
    ----------
    positions : array_like (..., 2)
        Positions of the controlled agent (e.g. ``(n, 2)``, or ``(n, steps, 2)`` for rollouts).
    scene : Scene
    other_positions : array_like (m, 2) or (..., m, 2), optional
        Positions of the uncontrolled agents. ``(m, 2)`` applies to every position; a leading
        shape broadcasts against ``positions``' leading shape (e.g. ``(steps, m, 2)`` with
        positions ``(n, steps, 2)`` for per-step predictions). ``None`` uses the scene's start
        positions ``scene.other_positions``; pass an empty ``(0, 2)`` array for "no agents".
    margin : float
        Safety distance, default 0.18 m.

    Returns
    -------
    ndarray (...,)
    """
    P = check_points("positions", positions)
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    margin = check_nonnegative_float("margin", margin)
    others = scene.other_positions if other_positions is None else other_positions
    O = np.asarray(others, dtype=float)
    if O.ndim < 2 or O.shape[-1] != 2:
        raise ValueError(
            f"other_positions must have shape (m, 2) or (..., m, 2), got shape {O.shape}"
        )
    blocked = _blocked(scene, P)
    if O.shape[-2] == 0:
        h = np.full(P.shape[:-1], scene.workspace_diagonal)
    else:
        try:
            np.broadcast_shapes(P.shape[:-1], O.shape[:-2])
        except ValueError:
            raise ValueError(
                f"other_positions' leading shape {O.shape[:-2]} does not broadcast against "
                f"positions' leading shape {P.shape[:-1]}"
            ) from None
        d = P[..., None, :] - O  # (..., m, 2)
        if scene.has_default_radii:
            h = np.sqrt(np.min(np.einsum("...i,...i->...", d, d), axis=-1)) - margin
        else:
            extra = radius_excess(scene.agent_radius, scene.other_radii, O.shape[-2])
            h = np.min(np.sqrt(np.einsum("...i,...i->...", d, d)) - extra, axis=-1) - margin
        # h has the leading shape already; np.where broadcasts ``blocked`` against it
    return np.where(blocked, BARRIER_OBSTACLE_VALUE, h)


def _blocked(scene: Scene, P: np.ndarray) -> np.ndarray:
    """``scene.in_obstacle(P) | ~scene.in_workspace(P)``; on a grid scene as ``all four probed
    cells blocked or outside W`` (the same booleans: ``(b & w) | ~w == b | ~w``)."""
    if type(scene) is not Scene or not scene.is_grid or P.ndim < 2:  # (a subclass's own tests)
        return scene.in_obstacle(P) | ~scene.in_workspace(P)
    x, y = P[..., 0], P[..., 1]
    return grid.probe_obstacle(scene.padded_masks[0], x, y, scene.grid_shape, outside=True)


def nearest_distance(position: np.ndarray, others: np.ndarray) -> float:
    """Distance from ``position`` (x, y, ...) to the nearest row of ``others`` (m, >= 2).

    ``inf`` when ``m = 0``. Collisions between robots are ``nearest_distance < COLLISION_DISTANCE``
    (:data:`nmpc_gap.arena.unicycle.COLLISION_DISTANCE`).
    """
    if others.shape[0] == 0:
        return math.inf
    return float(np.min(np.linalg.norm(others[:, :2] - position[:2], axis=1)))
