"""Many robots' MPC steps in one compiled call (issue 16): the batch behind
:meth:`PercentileMPC.solve_batch <nmpc_gap.arena.waypoint.PercentileMPC.solve_batch>` and a
vector env's ``act``.

:class:`BatchStep` takes the robots' states, scenes and others, draws every robot's waypoints
in robot order from one generator (so the draws are those of a loop of single steps) and
evaluates all of them in one call of :func:`~nmpc_gap.arena.numba_kernels.batch_step_costs`
(on numba's threads with ``PercentileMPC(batch_parallel=True)``); no per-robot
:class:`~nmpc_gap.arena.waypoint_problem.WaypointProblem` is built. The per-layout arrays
(obstacle masks, rectangles, distance lattices) are stacked once and updated only for the
robots whose layout changed. It covers the built-in model on grid scenes of one grid shape with
the compiled kernel (:meth:`BatchStep.layouts` says when); anything else runs robot by robot.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Any

import numpy as np

from nmpc_gap.arena.grid import WORKSPACE_HIGH, WORKSPACE_LOW
from nmpc_gap.arena.kernel_support import kernel_unsupported
from nmpc_gap.arena.scene import Scene
from nmpc_gap.arena.waypoint_config import MPCConfig
from nmpc_gap.arena.waypoint_problem import (
    Layout,
    WaypointProblem,
    fill_clipped,
    kernel_params,
    numba_kernels,
    predicted_others,
    scene_layout,
)

__all__ = ["BatchStep", "PARALLEL_FROM"]

PARALLEL_FROM = 8
"""With ``parallel``, batches of at least this many robots use the multi-threaded kernel (from
the main thread only; ``numba.set_num_threads`` sets how many threads)."""
FAR = 1e6
"""Position of the padding agents (for robots with fewer others than the batch's most)."""


class BatchStep:
    """The batched MPC step of one controller; it keeps the stacked per-layout arrays."""

    def __init__(self, config: MPCConfig) -> None:
        self.config = config
        self._scenes: dict[int, tuple[Scene, Layout | None]] = {}
        self._rows: list[Layout | None] = []
        self.pads = self.boxes = self.n_boxes = self.grids = self.values = np.empty((0, 0, 0))

    def layouts(self, scenes: Sequence[Any]) -> list[Layout] | None:
        """Each scene's layout; None unless numba is installed and every scene is a built-in
        grid scene (:func:`~nmpc_gap.arena.kernel_support.kernel_unsupported`) of one grid
        shape, i.e. unless :meth:`run` applies."""
        if numba_kernels() is None or not scenes:
            return None
        out = []
        for scene in scenes:
            hit = self._scenes.get(id(scene))
            if hit is None or hit[0] is not scene:
                if len(self._scenes) > 1024:
                    self._scenes.clear()
                ok = isinstance(scene, Scene) and not kernel_unsupported(
                    WaypointProblem, WaypointProblem, scene)
                hit = (scene, scene_layout(scene) if ok else None)
                self._scenes[id(scene)] = hit
            if hit[1] is None:
                return None
            out.append(hit[1])
        shape = out[0].pad.shape
        return out if all(lay.pad.shape == shape for lay in out) else None

    def run(self, X: np.ndarray, scenes: Sequence[Scene], others: Sequence[Any],
            vels: Sequence[Any], rng: np.random.Generator, layouts: list[Layout], *,
            parallel: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``(W (B, n, 2), costs (B, n))``: what ``WaypointProblem(scenes[b], X[b], others[b],
        config, others_velocity=vels[b]).sample_costs(n, rng)`` gives robot after robot."""
        from nmpc_gap.arena import numba_kernels as nk  # numba is installed (see layouts)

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
        ok = np.empty((size, n), dtype=bool)
        costs = np.empty((size, n))
        # numba's default (workqueue) threads must not be entered from two threads at once:
        # only the main thread uses them
        parallel = (parallel and size >= PARALLEL_FROM
                    and threading.current_thread() is threading.main_thread())
        run = nk.batch_step_costs_parallel if parallel else nk.batch_step_costs
        run(U, W, ~clipped, params, agents, self.pads, self.boxes, self.n_boxes, self.grids,
            self.values, c.infeasible_cost, ok, costs)
        return W, costs

    def _others(self, scenes: Sequence[Scene], others: Sequence[Any],
                vels: Sequence[Any]) -> np.ndarray:
        """``(B, T, m, 2)``: each robot's others as the kernel sees them (T = 1 when all are
        at rest, else the horizon), padded with far-away agents; checked as
        :class:`WaypointProblem` checks them."""
        c = self.config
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
        if (len(layouts) != len(self._rows) or n_max > self.boxes.shape[1]
                or layouts[0].pad.shape != self.pads.shape[1:]
                or layouts[0].field.values.shape != self.values.shape[1:]):
            size = len(layouts)
            self.pads = np.empty((size, *layouts[0].pad.shape), dtype=bool)
            self.boxes = np.zeros((size, max(n_max, 1), 8))
            self.n_boxes = np.zeros(size, dtype=np.int64)
            self.grids = np.empty((size, 6))
            self.values = np.empty((size, *layouts[0].field.values.shape))
            self._rows = [None] * size
        for b, lay in enumerate(layouts):
            if self._rows[b] is not lay:
                k = lay.boxes.shape[0]
                self.pads[b], self.n_boxes[b], self.grids[b] = lay.pad, k, lay.lattice
                self.boxes[b, :k] = lay.boxes
                self.values[b] = lay.field.values
                self._rows[b] = lay
