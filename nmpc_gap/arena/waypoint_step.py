"""One waypoint-MPC step in one compiled call (issue 16): the fast path of
:meth:`PercentileMPC.solve <nmpc_gap.arena.waypoint.PercentileMPC.solve>`.

:class:`CompiledStep` does what ``WaypointProblem(scene, state, others, config,
others_velocity=...)`` then ``sample_costs``, ``result_from_costs(..., tie_break)`` and
``control`` do, with the same checks, draws and numbers (tested), but builds no problem object:
the draw's transform, the feasibility test, the cost, the choice among the samples (ties to the
goal-cell centre) and the first control run in
:func:`~nmpc_gap.arena.numba_kernels.step_choose`. It covers the built-in model on grid scenes
with at least one goal cell (:meth:`SceneLayouts.get` says when); the controller runs the
problem object otherwise.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np

from nmpc_gap.arena.kernel_support import kernel_unsupported
from nmpc_gap.arena.scene import Scene
from nmpc_gap.arena.unicycle import U_HIGH, U_LOW
from nmpc_gap.arena.waypoint_config import MPCConfig
from nmpc_gap.arena.waypoint_problem import (
    Layout,
    WaypointProblem,
    annulus_clipped,
    check_state_pose,
    fill_clipped,
    kernel_params,
    numba_kernels,
    predicted_others,
    scene_layout,
)
from nmpc_gap.certify._validation import check_costs

__all__ = ["CompiledStep", "SceneLayouts", "LIMITS", "step_kernel"]

LIMITS = np.array([U_LOW[0], U_HIGH[0], U_LOW[1], U_HIGH[1]])
"""``v_low, v_high, omega_low, omega_high``: the input set ``U`` as the kernels take it."""
LIMITS.setflags(write=False)
_NO_UNIFORMS = np.empty((2, 0))
NOT_FINITE_AGENT = -2
"""What :func:`~nmpc_gap.arena.numba_kernels.step_choose` returns for a non-finite agent."""
_CACHE_SIZE = 256
"""Scenes a controller keeps the layout of (about 26 kB each; as many as `scene_layout` caches)."""


@functools.cache
def step_kernel() -> Callable[..., int] | None:
    """:func:`~nmpc_gap.arena.numba_kernels.step_choose`, or None without numba."""
    if numba_kernels() is None:
        return None
    from nmpc_gap.arena.numba_kernels import step_choose

    return step_choose


def _agents_at_rest(others: Any) -> np.ndarray | None:
    """``(1, m, 2)`` positions of others at rest given as a float ``(m, 2)`` or ``(m, 3)``
    array, without the finiteness check (:func:`~nmpc_gap.arena.numba_kernels.step_choose`
    makes it); None for any other input (then
    :func:`~nmpc_gap.arena.waypoint_problem.predicted_others` checks it)."""
    if type(others) is not np.ndarray or others.dtype != np.float64 or others.ndim != 2:
        return None
    if others.shape[1] == 2 and others.flags.c_contiguous:
        return others[None]
    if others.shape[1] == 3:
        return np.ascontiguousarray(others[:, :2])[None]
    return None


class SceneLayouts:
    """Each scene's :class:`~nmpc_gap.arena.waypoint_problem.Layout` for the compiled step, or
    None where it does not apply: numba missing, not the built-in model on a grid scene
    (:func:`~nmpc_gap.arena.kernel_support.kernel_unsupported`) or a scene without goal cells
    (whose tie-break the reference path refuses). Cached per scene object."""

    def __init__(self) -> None:
        self._scenes: dict[int, tuple[Any, Layout | None]] = {}

    def get(self, scene: Any) -> Layout | None:
        hit = self._scenes.get(id(scene))
        if hit is not None and hit[0] is scene:
            return hit[1]
        if len(self._scenes) >= _CACHE_SIZE:
            self._scenes.clear()
        lay = None
        if (numba_kernels() is not None and isinstance(scene, Scene)
                and not kernel_unsupported(WaypointProblem, WaypointProblem, scene)):
            lay = scene_layout(scene)
            if lay.goal_centres.shape[0] == 0:
                lay = None
        self._scenes[id(scene)] = (scene, lay)  # holding the scene keeps its id unique
        return lay


class CompiledStep:
    """The compiled single step of one controller configuration."""

    def __init__(self, config: MPCConfig) -> None:
        self.config = config
        self.layouts = SceneLayouts()

    def arguments(self, state: Any, scene: Any, others: Any, others_velocity: Any,
                  rng: np.random.Generator) -> tuple[np.ndarray, tuple] | None:
        """``(pose, args)``: the checked pose and the arguments of
        :func:`~nmpc_gap.arena.numba_kernels.step_choose` for this step, its uniforms (or, for
        a clipped annulus, its waypoints) drawn from ``rng``; None when this scene needs the
        problem object (:class:`SceneLayouts`). Bad input raises what
        :class:`~nmpc_gap.arena.waypoint_problem.WaypointProblem` raises, in its order."""
        lay = self.layouts.get(scene)
        if lay is None:
            return None
        c = self.config
        pose = check_state_pose("state", state)
        if others is None:
            others = scene.other_positions
        agents = _agents_at_rest(others) if (
            others_velocity is None or c.others_prediction != "constant_velocity") else None
        if agents is None:  # checked here; agents_at_rest's are checked in step_choose
            positions, trajectory = predicted_others(c, others, others_velocity)
            agents = positions[None] if trajectory is None else trajectory
        x, y = float(pose[0]), float(pose[1])
        low, high = scene.workspace_low, scene.workspace_high
        if not (low[0] <= x <= high[0] and low[1] <= y <= high[1]):
            predicted_others(c, others, others_velocity)  # its error comes first
            raise ValueError(f"state must lie in the workspace W, got {pose.tolist()}")
        params = kernel_params(c, lay.cell).copy()
        params[:3] = pose
        n = c.n_samples
        W = np.empty((n, 2))
        if annulus_clipped(x, y, c.r_max, low, high):
            kernels = numba_kernels()
            assert kernels is not None  # SceneLayouts.get
            fill_clipped(kernels, W, params, rng)  # Annulus.sample's rejection rounds
            U = _NO_UNIFORMS
        else:
            U = rng.random((2, n))
        return pose, (U, W, params, agents, lay.pad, lay.boxes, lay.lattice, lay.field.values,
                      c.infeasible_cost, lay.goal_centres, LIMITS, np.empty(n, dtype=bool),
                      np.empty(n), np.empty(2))

    def run(self, state: Any, scene: Any, others: Any, others_velocity: Any,
            rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, int,
                                                np.ndarray] | None:
        """``(pose, W (n, 2), costs (n,), chosen index, control (2,))`` of the step (see
        :meth:`arguments`), or None when this scene needs the problem object. ``control`` is
        meaningful only when the chosen cost is below ``infeasible_cost``."""
        prepared = self.arguments(state, scene, others, others_velocity, rng)
        if prepared is None:
            return None
        pose, args = prepared
        best = step_kernel()(*args)
        W, costs, control = args[1], args[12], args[13]
        if best == NOT_FINITE_AGENT:  # refused as the reference path refuses it
            predicted_others(self.config, scene.other_positions if others is None else others,
                             others_velocity)
            raise AssertionError("step_choose found a non-finite agent position that "
                                 "check_positions accepts")
        if best < 0:  # a cost is not finite: refused as the reference path refuses it
            check_costs(costs, W.shape[0])
            raise AssertionError("step_choose found a non-finite cost that check_costs accepts")
        return pose, W, costs, best, control
