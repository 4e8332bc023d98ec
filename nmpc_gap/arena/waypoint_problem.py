"""One step of the percentile waypoint MPC as a vectorised problem: :class:`WaypointProblem`.

The problem of eq. NMPC-B at state ``x_k`` (see :mod:`nmpc_gap.arena.waypoint` for the
controller): the annulus of waypoints, the rollout feasibility, the augmented cost, the fallback
and the tie-break, with per-layout data cached and an optional compiled (numba) kernel.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from nmpc_gap.arena import geometry
from nmpc_gap.arena.distance_field import DistanceField, distance_field
from nmpc_gap.arena.fallback import fallback_controls, safest_control
from nmpc_gap.arena.grid import (
    EDGE_TOLERANCE,
    WORKSPACE_HIGH,
    WORKSPACE_LOW,
    probe_obstacle,
)
from nmpc_gap.arena.kernel_support import kernel_unsupported
from nmpc_gap.arena.scene import Scene, barrier
from nmpc_gap.arena.unicycle import U_HIGH, U_LOW, lyapunov_rollout
from nmpc_gap.arena.visibility import obstacle_boxes
from nmpc_gap.arena.waypoint_config import MPCConfig
from nmpc_gap.arena.waypoint_numpy import (
    Reach,
    clear_sight_blocked,
    grid_reach,
    near_indices,
    rollout_safe,
)
from nmpc_gap.certify.spaces import Annulus

__all__ = ["WaypointProblem", "Kernels", "numba_kernels", "check_positions", "KERNELS",
           "goal_distance2", "unicycle_control", "check_state_pose", "fill_clipped",
           "predicted_others", "kernel_params", "Layout", "scene_layout", "annulus_clipped"]

KERNELS = ("auto", "numpy", "numba")
_NO_UNIFORMS = np.empty((2, 0))
_V_LOW, _W_LOW = U_LOW.tolist()
_V_HIGH, _W_HIGH = U_HIGH.tolist()


@dataclass(frozen=True, eq=False)
class Layout:
    """Per-layout data shared by every MPC step in the same obstacles/goals (cached)."""

    field: DistanceField
    goal_centres: np.ndarray
    pad: np.ndarray
    cell: tuple[float, float]
    lattice: np.ndarray
    """``x0, y0, x1, y1, sx, sy`` of ``field``'s lattice, for the numba ``lattice_values``."""
    regions: tuple
    """The scene's obstacle regions (shapes), for the line-of-sight rule."""
    region_bounds: np.ndarray
    """``(k, 4)`` bounding boxes ``low_x, low_y, high_x, high_y`` of ``regions``."""
    boxes: np.ndarray | None
    """``(k, 8)`` :func:`~nmpc_gap.arena.visibility.obstacle_boxes` of a grid scene (else None)."""


def _lattice(f: DistanceField) -> np.ndarray:
    return np.array([f.xs[0], f.ys[0], f.xs[-1], f.ys[-1],
                     (f.xs.size - 1) / (f.xs[-1] - f.xs[0]),
                     (f.ys.size - 1) / (f.ys[-1] - f.ys[0])])  # fmt: skip


def _regions(scene: Scene) -> tuple[tuple, np.ndarray]:
    regions = scene.obstacle_regions
    bounds = np.array([[*s.bounds[0], *s.bounds[1]] for s in regions], dtype=float)
    return regions, bounds.reshape(-1, 4)


@functools.lru_cache(maxsize=256)
def _layout_cached(obstacles: tuple, goals: tuple, grid_shape: tuple) -> Layout:
    scene = Scene(
        obstacles=obstacles, goals=goals, agent=(0.0, 0.0, 0.0), others=(), grid_shape=grid_shape
    )
    centres = np.array([scene.cell_center(r, c) for r, c in goals]).reshape(-1, 2)
    f = distance_field(scene)
    return Layout(f, centres, scene.padded_masks[0], scene.cell_size, _lattice(f),
                   *_regions(scene), obstacle_boxes(scene))


def scene_layout(scene: Scene) -> Layout:
    """The per-layout data of ``scene`` (cached per obstacles, goals and grid shape)."""
    if not scene.is_grid:  # general geometry: S from the general lattice, goal-region centres
        f = distance_field(scene)
        centres = np.array([g.centre for g in scene.goal_regions], dtype=float).reshape(-1, 2)
        return Layout(f, centres, scene.padded_masks[0], scene.cell_size, _lattice(f),
                       *_regions(scene), None)
    return _layout_cached(scene.obstacles, scene.goals, scene.grid_shape)


class Kernels(NamedTuple):
    """The compiled functions of :mod:`nmpc_gap.arena.numba_kernels` the MPC calls."""

    feasible: Callable[..., None]
    lattice_values: Callable[..., None]
    step_costs: Callable[..., None]
    ring_points_inside: Callable[..., int]


@functools.cache
def numba_kernels() -> Kernels | None:
    """The :class:`Kernels` of :mod:`nmpc_gap.arena.numba_kernels`, or None when numba is not
    installed (compiled on first call, cached on disk by numba)."""
    try:
        from nmpc_gap.arena.numba_kernels import (
            feasible_kernel,
            lattice_values,
            ring_points_inside,
            step_costs,
        )
    except ImportError:
        return None
    return Kernels(feasible_kernel, lattice_values, step_costs, ring_points_inside)


_PARAMS: dict[tuple[int, tuple[float, float]], tuple[MPCConfig, np.ndarray]] = {}


def kernel_params(config: MPCConfig, cell: tuple[float, float]) -> np.ndarray:
    """The pose-independent part of :meth:`WaypointProblem._params` (read-only; cached per
    configuration object, which saves hashing the configuration at every step)."""
    hit = _PARAMS.get((id(config), cell))
    if hit is not None and hit[0] is config:
        return hit[1]
    if len(_PARAMS) > 256:
        _PARAMS.clear()
    params = _pack_params(config, cell)
    _PARAMS[id(config), cell] = (config, params)
    return params


def _pack_params(config: MPCConfig, cell: tuple[float, float]) -> np.ndarray:
    c = config
    w, h = cell
    params = np.array([
        0.0, 0.0, 0.0, c.horizon, c.dt, c.linear_gain, c.angular_gain,
        float(U_HIGH[0]) * c.dt, float(U_HIGH[1]) * c.dt, c.barrier_margin,
        *WORKSPACE_LOW, *WORKSPACE_HIGH, w, h, EDGE_TOLERANCE / w, EDGE_TOLERANCE / h,
        c.r_max**2 - c.r_min**2, c.r_min**2, c.r_max, float(c.line_of_sight),
    ])  # fmt: skip
    params.setflags(write=False)
    return params


def goal_distance2(centres: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
    """``(n,)`` squared distance of each waypoint to the nearest of ``centres`` (k, 2)."""
    d = waypoints[:, None, :] - centres[None, :, :]
    return np.min(np.einsum("nkj,nkj->nk", d, d), axis=1)


def unicycle_control(config: MPCConfig, state: np.ndarray, waypoint: Any) -> tuple[float, float]:
    """``U(x, w)`` of the rollout's first step, clipped to ``U`` (Python floats)."""
    x, y, heading = state.tolist()
    dx = float(waypoint[0]) - x
    dy = float(waypoint[1]) - y
    cos_t, sin_t = math.cos(heading), math.sin(heading)
    v = (dx * cos_t + dy * sin_t) * config.linear_gain
    omega = (dy * cos_t - dx * sin_t) * config.angular_gain
    return min(max(v, _V_LOW), _V_HIGH), min(max(omega, _W_LOW), _W_HIGH)


def predicted_others(config: MPCConfig, others: Any, others_velocity: Any
                     ) -> tuple[np.ndarray, np.ndarray | None]:
    """``(positions (m, 2), trajectory)`` of the uncontrolled agents, checked: the trajectory
    ``(H, m, 2)`` at rollout steps 1..H under ``others_prediction="constant_velocity"`` with a
    non-zero velocity, else None (predicted at rest)."""
    positions = check_positions("others", others)
    if config.others_prediction != "constant_velocity" or others_velocity is None:
        return positions, None
    m = positions.shape[0]
    vel = check_positions("others_velocity", others_velocity)
    if vel.shape != (m, 2):
        raise ValueError(f"others_velocity must have shape ({m}, 2), got {vel.shape}")
    if not vel.any():
        return positions, None
    steps = config.dt * np.arange(1, config.horizon + 1)
    return positions, positions + steps[:, None, None] * vel


def fill_clipped(kernels: Kernels, W: np.ndarray, params: np.ndarray,
                 rng: np.random.Generator) -> None:
    """:meth:`Annulus.sample <nmpc_gap.certify.spaces.Annulus.sample>` of a clipped annulus
    (centre and radii in ``params``) into ``W`` (n, 2): the same rounds and draws as
    there, each round's transform and filter compiled."""
    n = W.shape[0]
    filled, draw = 0, n
    for _ in range(1000):
        if filled >= n:
            return
        m = max(draw, 16)
        kept = kernels.ring_points_inside(rng.random((2, m)), params, W, filled)
        filled += min(kept, n - filled)
        draw = int(math.ceil((n - filled) / max(kept / m, 1e-3) * 1.2)) + 8
    raise RuntimeError("Annulus.sample: the bounded annulus has (almost) no area")


def annulus_clipped(x: float, y: float, r_max: float, low: Any, high: Any) -> bool:
    """Whether the workspace ``[low, high]`` clips the annulus of outer radius ``r_max`` around
    ``(x, y)`` (then it is drawn by rejection, :func:`fill_clipped`)."""
    return x - r_max < low[0] or y - r_max < low[1] or x + r_max > high[0] or y + r_max > high[1]


def check_state_pose(name: str, value: Any) -> np.ndarray:
    """A robot state ``(x, y, heading)`` as a float array; a ``ValueError`` naming ``name``
    unless it is three finite numbers."""
    x = np.asarray(value, dtype=float).reshape(-1)
    if x.shape != (3,) or not all(map(math.isfinite, x.tolist())):
        raise ValueError(f"{name} must be a finite pose (x, y, heading), got {value!r}")
    return x


def check_positions(name: str, value: Any) -> np.ndarray:
    """Uncontrolled agents' ``(m, 2)`` positions (C-contiguous) from positions or ``(m, 3)``
    poses; a ``ValueError`` naming ``name`` unless finite and of one of those shapes."""
    o = np.asarray(value, dtype=float)
    if o.ndim == 1 and o.size == 0:
        o = o.reshape(0, 2)
    if o.ndim != 2 or o.shape[1] not in (2, 3) or not np.isfinite(o).all():
        raise ValueError(
            f"{name} must be finite (m, 2) positions or (m, 3) poses, got shape {o.shape}"
        )
    return np.ascontiguousarray(o[:, :2])


class WaypointProblem:
    """One MPC step as a vectorised optimisation problem (eq. NMPC-B).

    Parameters
    ----------
    scene : Scene
        Obstacles and goals (agents' poses in it are ignored; pass the current ones).
    state : array_like (3,)
        Current pose ``x_k`` of the controlled robot.
    others : array_like (m, 2) or (m, 3), optional
        Current positions (or poses) of the uncontrolled agents; default: the scene's.
    config : MPCConfig, optional
    others_velocity : array_like (m, 2), optional
        Planar velocities for ``others_prediction="constant_velocity"`` (zero if omitted).
    kernel : {"auto", "numpy", "numba"}
        Implementation of :meth:`feasible`: the numpy reference, or the optional compiled kernel
        (same results, ~10x faster); "auto" uses numba when it is installed. The kernel is the
        built-in model only: a subclass overriding :meth:`rollout`, :meth:`feasible` or
        :meth:`cost` (or a scene it cannot represent,
        :func:`~nmpc_gap.arena.kernel_support.kernel_unsupported`) runs numpy under "auto" and
        is refused under "numba".

    """

    def __init__(
        self,
        scene: Scene,
        state: Any,
        others: Any = None,
        config: MPCConfig | None = None,
        *,
        others_velocity: Any = None,
        kernel: str = "auto",
    ) -> None:
        if kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {KERNELS}, got {kernel!r}")
        self._kernels = None if kernel == "numpy" else numba_kernels()
        if kernel == "numba" and self._kernels is None:
            raise ImportError("kernel='numba' needs numba: pip install 'nmpc-gap[fast]'")
        if not isinstance(scene, Scene):
            raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
        custom = kernel_unsupported(type(self), WaypointProblem, scene)
        if custom and self._kernels is not None:
            if kernel == "numba":
                raise ValueError(f"kernel='numba' is the compiled form of the built-in waypoint "
                                 f"problem only, and this one has {', '.join(custom)}: use "
                                 "kernel='numpy' (or 'auto', which then runs numpy)")
            self._kernels = None  # never the built-in model in place of the user's parts
        self._builtin = not custom
        """The built-in model on a grid scene: the reach bounds of :meth:`feasible` hold."""
        self.scene = scene
        self.config = config if config is not None else MPCConfig()
        self.state = check_state_pose("state", state)
        c = self.config
        self.others, self._trajectory = predicted_others(
            c, scene.other_positions if others is None else others, others_velocity)
        if self._trajectory is not None:
            self._others_at = self._trajectory[:, None]
            self._others_kernel = self._trajectory
        else:  # at rest: every step sees the current positions
            self._others_at = self.others  # (m, 2) broadcasts against every rollout step
            self._others_kernel = self.others[None]  # (1, m, 2): the kernels' "at rest"
        x, y = self.state[0], self.state[1]
        low, high = scene.workspace_low, scene.workspace_high
        if not (low[0] <= x <= high[0] and low[1] <= y <= high[1]):
            raise ValueError(f"state must lie in the workspace W, got {self.state.tolist()}")
        self._space: Annulus | None = None
        self._clipped = annulus_clipped(x, y, c.r_max, low, high)
        lay = scene_layout(scene)
        self.field = lay.field
        self._layout = lay

    @property
    def space(self) -> Annulus:
        """``{w : r_min <= ||w - p_k|| <= r_max} ∩ W``, sampled uniformly in area."""
        if self._space is None:  # the pose is in W and the radii checked by MPCConfig
            c, sc = self.config, self.scene
            self._space = Annulus.unchecked(self.state, c.r_min, c.r_max, sc.workspace_low,
                                            sc.workspace_high)
        return self._space

    @property
    def others_trajectory(self) -> np.ndarray:
        """Predicted other-agent positions at rollout steps 1..H, ``(H, m, 2)`` (a read-only
        view of the current positions when they are predicted at rest)."""
        if self._trajectory is None:
            return np.broadcast_to(self.others, (self.config.horizon, *self.others.shape))
        return self._trajectory

    # ------------------------------------------------------------------ model
    def rollout(self, waypoints: np.ndarray) -> np.ndarray:
        """Positions ``p^1..p^H`` of the closed-loop rollout for each waypoint, ``(H, n, 2)``.

        Constraints (a), (b), (d): :func:`~nmpc_gap.arena.unicycle.lyapunov_rollout` from
        ``x^0 = x_k`` with this configuration's horizon, time step and gains.
        """
        c = self.config
        return lyapunov_rollout(self.state, waypoints, c.horizon, dt=c.dt,
                                linear_gain=c.linear_gain, angular_gain=c.angular_gain)

    def feasible(self, waypoints: np.ndarray) -> np.ndarray:
        """``(n,)`` bool: ``w`` is in free space, ``h(x^j) >= 0`` for ``j = 1..H`` and, with
        ``config.line_of_sight``, the segment from the robot to ``w`` enters no obstacle.

        Constraint (c) along the rollout, plus ``w`` itself outside the static obstacles: ``S``
        is a shortest-path length and no path starts inside an obstacle, so ``S(w)`` is
        undefined there and such a waypoint is scored as infeasible. (Scored with the lattice's
        fill value instead, a robot pressed against a wall chases waypoints inside it and
        stalls: 80.5 % goal rate over 200 episodes against 98.5 % with this rule.) The
        line-of-sight rule is :func:`~nmpc_gap.arena.visibility.sight_blocked`.

        Tests that cannot fail are skipped, with the same result: for the built-in model on a
        grid scene a rollout point lies within ``H v_max dt`` of the robot and a waypoint within
        ``r_max``, so with no obstacle cell, workspace edge or other agent in reach the
        rollout is not computed, and obstacles out of reach are not tested.
        """
        W = np.asarray(waypoints, dtype=float)
        if self._kernels is not None:
            return self._feasible_compiled(W)
        if self._builtin and W.ndim == 2 and W.shape[1] == 2:
            return self._feasible_grid(W)
        c = self.config
        reach = self._reach()
        ok = ~self.scene.in_obstacle(W) if reach.waypoint else np.ones(W.shape[0], dtype=bool)
        regions = self._near_regions() if c.line_of_sight else ()
        if regions:
            idx = np.flatnonzero(ok)
            A = np.broadcast_to(self.state[:2], (idx.size, 2))
            ok[idx] = ~geometry.segment_enters(A, W[idx], regions, EDGE_TOLERANCE)
        if reach.rollout:
            idx = np.flatnonzero(ok)
            h = barrier(self.rollout(W[idx]), self.scene, self._others_at, c.barrier_margin)
            ok[idx] = np.all(h >= 0.0, axis=0)
        return ok

    def _feasible_grid(self, W: np.ndarray) -> np.ndarray:
        """:meth:`feasible` of the built-in model on a grid scene, ``W`` (n, 2): the same tests
        with the same arithmetic, each only where :meth:`_reach` says it can fail (as the numba
        kernel: walls, obstacle cells and other agents apart)."""
        c = self.config
        reach = self._reach()
        lay = self._layout
        if reach.waypoint:  # Scene.in_obstacle of a grid scene
            x, y = W[:, 0], W[:, 1]
            ok = probe_obstacle(lay.pad, x, y, self.scene.grid_shape, outside=False)
            np.logical_not(ok, out=ok)
        else:
            ok = np.ones(W.shape[0], dtype=bool)
        if c.line_of_sight:
            near = near_indices(lay, self.state, c.r_max)
            if near:
                clear_sight_blocked(self.state, W, lay, near, ok)
        if reach.rollout:
            kept = np.count_nonzero(ok)
            args = (c, reach, self.others, self._trajectory, lay.pad, self.scene.grid_shape)
            if kept * 4 <= W.shape[0] * 3:  # many infeasible already: roll out the rest only
                idx = ok.nonzero()[0]
                if kept:
                    ok[idx] = rollout_safe(self.state, W[idx], *args)
            else:
                ok &= rollout_safe(self.state, W, *args)
        return ok

    def _near_regions(self) -> tuple:
        """The obstacle regions the segment to a waypoint can meet: within ``r_max`` (plus a
        slack) of the robot for the built-in model on a grid scene, else all of them."""
        lay = self._layout
        if not self._builtin:
            return lay.regions
        return tuple(lay.regions[i] for i in near_indices(lay, self.state, self.config.r_max))

    def _reach(self) -> Reach:
        """Which tests of :meth:`feasible` can fail (:func:`~nmpc_gap.arena.waypoint_numpy.
        grid_reach`): all of them when the reach bounds do not apply (not the built-in model
        on a grid scene). Cached."""
        reach = self.__dict__.get("_reach_cache")
        if reach is None:
            reach = Reach(True, True, True, True, True) if not self._builtin else grid_reach(
                self.config, self.state, self._layout, self.others, self._trajectory)
            self._reach_cache = reach
        return reach

    def _feasible_compiled(self, W: np.ndarray) -> np.ndarray:
        assert self._kernels is not None
        out = np.empty(W.shape[0], dtype=bool)
        self._kernels.feasible(np.ascontiguousarray(W), self._params(), self._others_kernel,
                               self._layout.pad, self._layout.boxes, out)  # fmt: skip
        return out

    def sample_costs(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``n`` waypoints drawn from :attr:`space` with ``rng`` and their :meth:`cost`: the
        same draws and numbers as ``space.sample(n, rng)`` then ``cost`` (tested), in one
        compiled call with the numba kernel (the unclipped annulus is drawn from ``rng``'s
        uniforms inside it)."""
        k = self._kernels
        if k is None:
            W = self.space.sample(n, rng)
            return W, self.cost(W)
        params = self._params()
        W = np.empty((n, 2))
        if self._clipped:  # the annulus inside W: Annulus.sample's rejection rounds, compiled
            self._fill_clipped(W, params, rng)
            U = _NO_UNIFORMS
        else:
            U = rng.random((2, n))
        ok = np.empty(n, dtype=bool)
        costs = np.empty(n)
        lay = self._layout
        k.step_costs(U, W, params, self._others_kernel, lay.pad, lay.boxes,
                     lay.lattice, self.field.values, self.config.infeasible_cost, ok, costs)
        return W, costs

    def _fill_clipped(self, W: np.ndarray, params: np.ndarray, rng: np.random.Generator) -> None:
        """:meth:`Annulus.sample <nmpc_gap.certify.spaces.Annulus.sample>` of the clipped
        annulus into ``W``: the same rounds and draws (so the same points), each round's
        transform and filter in :func:`~nmpc_gap.arena.numba_kernels.ring_points_inside`."""
        assert self._kernels is not None
        fill_clipped(self._kernels, W, params, rng)

    def _params(self) -> np.ndarray:
        """The packed float parameters of the compiled kernels (``numba_kernels.PARAMS``)."""
        params = kernel_params(self.config, self._layout.cell).copy()
        params[:3] = self.state
        return params

    def cost(self, waypoints: np.ndarray) -> np.ndarray:
        """Augmented cost (eq. NMPC-B): ``S(w)`` if :meth:`feasible`, else ``infeasible_cost``."""
        W = np.asarray(waypoints, dtype=float)
        ok = self.feasible(W)
        if self._kernels is None:
            return np.where(ok, self.field(W), self.config.infeasible_cost)
        out = np.empty(W.shape[0])
        lattice_values = self._kernels.lattice_values
        lattice_values(np.ascontiguousarray(W), ok, self._layout.lattice, self.field.values,
                       self.config.infeasible_cost, out)  # fmt: skip
        return out

    def fallback_control(self) -> np.ndarray:
        """The safest constant control ``(v, omega)`` for when no waypoint is feasible.

        :func:`~nmpc_gap.arena.fallback.safest_control` over
        :func:`~nmpc_gap.arena.fallback.fallback_controls` with this problem's horizon, time
        step, barrier margin and predicted other-agent positions :attr:`others_trajectory`.
        """
        c = self.config
        controls = fallback_controls(c.fallback_turn_rate)
        best, _ = safest_control(self.scene, self.state, self.others_trajectory, controls,
                                 dt=c.dt, margin=c.barrier_margin)
        return controls[best].copy()

    def tie_break(self, waypoints: np.ndarray) -> np.ndarray:
        """Score among exactly tied costs: distance to the nearest goal-cell centre."""
        return goal_distance2(self._layout.goal_centres, waypoints)

    def control(self, waypoint: Any) -> np.ndarray:
        """``u = U(x_k, w)`` for waypoint ``w``: the rollout's first step (equal to
        :func:`lyapunov_control` to rounding, tested)."""
        return np.array(unicycle_control(self.config, self.state, waypoint))
