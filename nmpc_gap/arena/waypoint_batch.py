"""Many robots' MPC steps in one compiled call (issue 16): the batch behind
:meth:`PercentileMPC.solve_batch <nmpc_gap.arena.waypoint.PercentileMPC.solve_batch>` and a
vector env's ``act``.

:class:`BatchStep` takes the robots' states, scenes and others, draws every robot's waypoints
in robot order from one generator (so the draws are those of a loop of single steps), then
evaluates them, chooses each robot's waypoint and computes its control in one call of
:func:`~nmpc_gap.arena.numba_kernels.batch_step_choose` (on numba's threads with
``PercentileMPC(batch_parallel=True)``); no per-robot
:class:`~nmpc_gap.arena.waypoint_problem.WaypointProblem` is built. The per-layout arrays
(obstacle masks, rectangles, distance lattices) are stacked once and updated only for the
robots whose layout changed. It covers the built-in model on grid scenes of one grid shape with
the compiled kernel (:meth:`BatchStep.layouts` says when); anything else runs robot by robot.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from nmpc_gap.arena.grid import WORKSPACE_HIGH, WORKSPACE_LOW
from nmpc_gap.arena.scene import Scene
from nmpc_gap.arena.waypoint_config import MPCConfig
from nmpc_gap.arena.waypoint_problem import (
    Layout,
    fill_clipped,
    kernel_params,
    numba_kernels,
    predicted_others,
)
from nmpc_gap.arena.waypoint_step import LIMITS, SceneLayouts

__all__ = ["BatchStep", "PARALLEL_FROM", "batch_kernel"]

PARALLEL_FROM = 8
"""With ``parallel``, batches of at least this many robots use the multi-threaded kernel (from
the main thread only; ``numba.set_num_threads`` sets how many threads)."""
FAR = 1e6
"""Position of the padding agents (for robots with fewer others than the batch's most)."""


def batch_kernel(parallel: bool = False) -> Callable[..., None]:
    """:func:`~nmpc_gap.arena.numba_kernels.batch_step_choose` (``parallel``: its threaded
    form); numba must be installed."""
    from nmpc_gap.arena import numba_kernels as nk

    return nk.batch_step_choose_parallel if parallel else nk.batch_step_choose


class BatchStep:
    """The batched MPC step of one controller; it keeps the stacked per-layout arrays."""

    def __init__(self, config: MPCConfig) -> None:
        self.config = config
        self._layouts = SceneLayouts()
        self._rows: list[Layout | None] = []
        self.pads = self.boxes = self.n_boxes = self.grids = self.values = np.empty((0, 0, 0))
        self.centres = self.n_centres = np.empty((0, 0, 0))

    def layouts(self, scenes: Sequence[Any]) -> list[Layout] | None:
        """Each scene's layout; None unless every scene has one
        (:class:`~nmpc_gap.arena.waypoint_step.SceneLayouts`: numba installed, the built-in
        model on a grid scene with goal cells) and all are of one grid shape, i.e. unless
        :meth:`run` applies."""
        if not scenes:
            return None
        out = []
        for scene in scenes:
            lay = self._layouts.get(scene)
            if lay is None:
                return None
            out.append(lay)
        shape = out[0].pad.shape
        return out if all(lay.pad.shape == shape for lay in out) else None

    def arguments(self, X: np.ndarray, scenes: Sequence[Scene], others: Sequence[Any],
                  vels: Sequence[Any], rng: np.random.Generator, layouts: list[Layout]
                  ) -> tuple:
        """The arguments of :func:`~nmpc_gap.arena.numba_kernels.batch_step_choose` for these
        robots (checked; each robot's uniforms or clipped-annulus waypoints drawn from ``rng``
        in robot order; the stacked layout arrays updated)."""
        c = self.config
        size, n = X.shape[0], c.n_samples
        if not np.isfinite(X).all():
            raise ValueError(f"states must be finite poses (x, y, heading), got {X.tolist()}")
        xy = X[:, :2]
        outside = np.flatnonzero(~np.all((xy >= WORKSPACE_LOW) & (xy <= WORKSPACE_HIGH), axis=1))
        if outside.size:
            b = int(outside[0])
            raise ValueError(f"states[{b}] must lie in the workspace W, got {X[b].tolist()}")
        params = np.empty((size, kernel_params(c, layouts[0].cell).shape[0]))
        params[:] = kernel_params(c, layouts[0].cell)
        params[:, :3] = X
        r = c.r_max
        clipped = ((X[:, 0] - r < WORKSPACE_LOW[0]) | (X[:, 1] - r < WORKSPACE_LOW[1])
                   | (X[:, 0] + r > WORKSPACE_HIGH[0]) | (X[:, 1] + r > WORKSPACE_HIGH[1]))
        agents = self._others(scenes, others, vels)
        kernels = numba_kernels()
        assert kernels is not None
        U = np.empty((size, 2, n))
        W = np.empty((size, n, 2))
        b = 0
        while b < size:  # runs of unclipped annuli take one draw; a clipped one its own rounds
            e = b
            while e < size and not clipped[e]:
                e += 1
            if e > b:
                rng.random(out=U[b:e])
                b = e
            else:
                fill_clipped(kernels, W[b], params[b], rng)
                b += 1
        self._stack(layouts)
        return (U, W, ~clipped, params, agents, self.pads, self.boxes, self.n_boxes, self.grids,
                self.values, c.infeasible_cost, self.centres, self.n_centres, LIMITS,
                np.empty((size, n), dtype=bool), np.empty((size, n)),
                np.empty(size, dtype=np.int64), np.empty((size, 2)))

    def run(self, X: np.ndarray, scenes: Sequence[Scene], others: Sequence[Any],
            vels: Sequence[Any], rng: np.random.Generator, layouts: list[Layout], *,
            parallel: bool = False
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(W (B, n, 2), costs (B, n), best (B,), controls (B, 2))``: what
        :class:`~nmpc_gap.arena.waypoint_step.CompiledStep` gives robot after robot (samples,
        costs, chosen index -- -1 for a non-finite cost -- and the first control, meaningful
        where the chosen cost is below ``infeasible_cost``)."""
        args = self.arguments(X, scenes, others, vels, rng, layouts)
        # numba's default (workqueue) threads must not be entered from two threads at once:
        # only the main thread uses them
        parallel = (parallel and X.shape[0] >= PARALLEL_FROM
                    and threading.current_thread() is threading.main_thread())
        batch_kernel(parallel)(*args)
        return args[1], args[15], args[16], args[17]

    def _others(self, scenes: Sequence[Scene], others: Sequence[Any],
                vels: Sequence[Any]) -> np.ndarray:
        """``(B, T, m, 2)``: each robot's others as the kernel sees them (T = 1 when all are
        at rest, else the horizon), padded with far-away agents; checked as
        :class:`WaypointProblem` checks them."""
        c = self.config
        if c.others_prediction != "constant_velocity" or all(v is None for v in vels):
            at_rest = _stacked_at_rest([s.other_positions if o is None else o
                                        for s, o in zip(scenes, others, strict=True)])
            if at_rest is not None:
                return at_rest
        pairs = [predicted_others(c, s.other_positions if o is None else o, v)
                 for s, o, v in zip(scenes, others, vels, strict=True)]
        rows = [p for p, _ in pairs]
        moving = [t for _, t in pairs]
        steps = c.horizon if any(v is not None for v in moving) else 1
        out = np.full((len(rows), steps, max(max(o.shape[0] for o in rows), 1), 2), FAR)
        for b, o in enumerate(rows):
            out[b, :, :o.shape[0]] = o if moving[b] is None else moving[b]
        return out

    def _stack(self, layouts: list[Layout]) -> None:
        """Make row ``b`` of the stacked arrays hold ``layouts[b]`` (changed rows only)."""
        n_max = max(lay.boxes.shape[0] for lay in layouts)
        g_max = max(lay.goal_centres.shape[0] for lay in layouts)
        if (len(layouts) != len(self._rows) or n_max > self.boxes.shape[1]
                or g_max > self.centres.shape[1]
                or layouts[0].pad.shape != self.pads.shape[1:]
                or layouts[0].field.values.shape != self.values.shape[1:]):
            size = len(layouts)
            self.pads = np.empty((size, *layouts[0].pad.shape), dtype=bool)
            self.boxes = np.zeros((size, max(n_max, 1), 8))
            self.n_boxes = np.zeros(size, dtype=np.int64)
            self.grids = np.empty((size, 6))
            self.values = np.empty((size, *layouts[0].field.values.shape))
            self.centres = np.zeros((size, g_max, 2))
            self.n_centres = np.zeros(size, dtype=np.int64)
            self._rows = [None] * size
        for b, lay in enumerate(layouts):
            if self._rows[b] is not lay:
                k, g = lay.boxes.shape[0], lay.goal_centres.shape[0]
                self.pads[b], self.n_boxes[b], self.grids[b] = lay.pad, k, lay.lattice
                self.boxes[b, :k] = lay.boxes
                self.values[b] = lay.field.values
                self.centres[b, :g], self.n_centres[b] = lay.goal_centres, g
                self._rows[b] = lay


def _stacked_at_rest(rows: list[Any]) -> np.ndarray | None:
    """``(B, 1, m, 2)`` of robots whose others are all at rest, in one array operation when
    every row is a finite ``(m, 2)`` or ``(m, 3)`` array of the same ``m >= 1`` (the usual
    vector env); None otherwise (then checked robot by robot, with the errors of
    :func:`~nmpc_gap.arena.waypoint_problem.check_positions`)."""
    try:
        stacked = np.asarray(rows, dtype=float)
    except (TypeError, ValueError):  # ragged or not numbers
        return None
    if (stacked.ndim != 3 or stacked.shape[1] == 0 or stacked.shape[2] not in (2, 3)
            or not np.isfinite(stacked).all()):
        return None
    return np.ascontiguousarray(stacked[:, None, :, :2])
