"""Peer controllers of the waypoint MPC for ``nmpc-gap bench mpc`` (eq. NMPC-A in other tools).

* :class:`DoMPCWaypoint`: the waypoint problem as a do-mpc MPC solved by IPOPT
  (``pip install "nmpc-gap[peers]"``). do-mpc optimises a control per horizon step with the
  states as decision variables (multiple shooting), so the one waypoint ``w`` held over the
  horizon is posed as: model state ``(pose, held)``, input ``waypoint``; at step 0 (the
  time-varying flag ``first = 1``) the Lyapunov controller steers towards the input and
  ``held`` takes it, at later steps towards ``held``; the inputs of later steps are tied to
  ``held`` by a Lagrange term ``(1 - first) ||u - held||^2`` that is 0 at the optimum. The
  objective is the terminal ``S(held)``; the constraints are the smooth ones of
  :mod:`nmpc_gap.calibration.nlp` (its CasADi pieces: :func:`lyapunov_step`,
  :func:`smooth_cell_distance`, :func:`window_objective`) on the successor position of every
  step (so ``p^1..p^H``), the workspace as state bounds (terminal too), the annulus and the
  waypoint outside the obstacles at step 0, and the waypoint box (annulus square clipped to
  ``W``, which keeps it in the lattice window) as input bounds set per state. The scene's data
  enter as parameters: every obstacle cell and the window of ``S`` as ``_p``, the others'
  predicted positions as ``_tvp``; so one do-mpc model serves every scene with the same numbers
  of obstacle cells and agents (built once, its set-up timed separately from the steps).
* :class:`MPPIWaypoint`: the same problem for pytorch_mppi's ``MPPI`` (a one-step horizon whose
  control is the waypoint's offset, the exact ``J`` as running cost). pytorch_mppi needs torch,
  which this project does not install: the benchmark reports it as skipped when
  :func:`pytorch_mppi_available` is False.

Every peer's waypoint is re-scored by the benchmark with the controller's exact augmented cost
``J`` (a waypoint that violates the exact constraints scores 100).
"""

from __future__ import annotations

import contextlib
import importlib.util
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from nmpc_gap.arena.unicycle import U_HIGH
from nmpc_gap.arena.waypoint import MPCConfig, WaypointProblem
from nmpc_gap.calibration.nlp import (
    IpoptSettings,
    NLPStructure,
    lattice_window,
    lyapunov_step,
    smooth_cell_distance,
    window_objective,
)

__all__ = ["PeerStep", "DoMPCWaypoint", "MPPIWaypoint", "do_mpc_available",
           "pytorch_mppi_available", "scene_cells"]


def do_mpc_available() -> bool:
    """do-mpc can be imported (the ``peers`` extra)."""
    return importlib.util.find_spec("do_mpc") is not None


def pytorch_mppi_available() -> bool:
    """pytorch_mppi (and so torch) can be imported."""
    return (importlib.util.find_spec("pytorch_mppi") is not None
            and importlib.util.find_spec("torch") is not None)


@dataclass(frozen=True)
class PeerStep:
    """One peer solve: its waypoint, whether its solver reported success, its iterations and
    the solver's own wall time (seconds; NaN when not reported)."""

    waypoint: np.ndarray
    success: bool
    iterations: int
    solver_seconds: float


def scene_cells(problem: WaypointProblem) -> np.ndarray:
    """``(n, 4)`` ``[cx, cy, hx, hy]`` of every obstacle cell of ``problem``'s grid scene."""
    scene = problem.scene
    if not scene.is_grid:
        raise ValueError("the do-mpc peer takes grid scenes only, got a general scene")
    if not scene.obstacles:
        return np.empty((0, 4))
    lows = np.array([scene.cell_bounds(r, q)[0] for r, q in scene.obstacles], dtype=float)
    highs = np.array([scene.cell_bounds(r, q)[1] for r, q in scene.obstacles], dtype=float)
    return np.concatenate([0.5 * (lows + highs), 0.5 * (highs - lows)], axis=1)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """do-mpc's import notes its optional features (ONNX, opcua, torch), and it calls numpy on
    CasADi values (CasADi 3.8's legacy-mode notice): neither concerns the benchmark."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        warnings.simplefilter("ignore", FutureWarning)
        yield


class DoMPCWaypoint:
    """Eq. NMPC-A as a do-mpc MPC (see the module docstring) for one number of obstacle cells
    and agents; :meth:`structure` is the key to build one per. ``setup_seconds`` is the time the
    model and the MPC took to build (``MPC.setup``, the CasADi/IPOPT solver included)."""

    def __init__(self, problem: WaypointProblem, ipopt: IpoptSettings | None = None) -> None:
        t0 = time.perf_counter()
        c = problem.config
        self.key = self.structure(problem)
        st = NLPStructure.of(problem, ipopt or IpoptSettings())
        self._window, self._spacing = st.window, st.spacing
        self._config = c
        self._low = np.asarray(problem.scene.workspace_low, dtype=float)
        self._high = np.asarray(problem.scene.workspace_high, dtype=float)
        with _quiet():
            self._mpc = self._build(ipopt or IpoptSettings())
        self._started = False
        self.setup_seconds = time.perf_counter() - t0

    def _build(self, ipopt: IpoptSettings) -> Any:
        import casadi as ca
        import do_mpc

        c = self._config
        n_cells, m, _ = self.key
        wx, wy = self._window
        kw = {"dt": c.dt, "linear_gain": c.linear_gain, "angular_gain": c.angular_gain,
              "v_max": float(U_HIGH[0]), "omega_max": float(U_HIGH[1])}
        model = do_mpc.model.Model("discrete", "SX")
        for kind, name, shape in (("_x", "pose", 3), ("_x", "held", 2), ("_u", "waypoint", 2),
                                  ("_tvp", "first", 1), ("_tvp", "others", max(2 * m, 1)),
                                  ("_p", "cells", max(4 * n_cells, 1)), ("_p", "origin", 2),
                                  ("_p", "window", wx * wy)):
            model.set_variable(kind, name, shape=(shape, 1))

        def successor() -> tuple[Any, Any, Any, Any]:
            x, tvp = model.x, model.tvp
            target = tvp["first"] * model.u["waypoint"] + (1 - tvp["first"]) * x["held"]
            pose = x["pose"]
            return (*lyapunov_step(pose[0], pose[1], pose[2], target, **kw), target)

        px, py, th, target = successor()
        model.set_rhs("pose", ca.vertcat(px, py, th))
        model.set_rhs("held", target)
        model.setup()
        px, py, _, _ = successor()  # in the set-up model's symbols
        pose, held, u = model.x["pose"], model.x["held"], model.u["waypoint"]
        first, others = model.tvp["first"], model.tvp["others"]
        cells = model.p["cells"]

        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = c.horizon
        mpc.settings.t_step = c.dt
        mpc.settings.store_full_solution = False
        mpc.settings.store_lagr_multiplier = False
        mpc.settings.store_solver_stats = ["success", "iter_count", "t_wall_total"]
        mpc.settings.use_terminal_bounds = True  # the workspace on p^H as well
        mpc.settings.nlpsol_opts = {**ipopt.options(), "record_time": True}
        mpc.set_objective(
            mterm=window_objective(held, model.p["origin"], model.p["window"], self._window,
                                   self._spacing),
            lterm=(1 - first) * ca.sumsqr(u - held))
        mpc.set_rterm(waypoint=0.0)  # no move penalty: u_prev is the last step's waypoint
        off = 1 - first  # makes a step-0 constraint read -1 <= 0 at later steps
        if m:  # successor position (p^{k+1}) against the others' predictions at k+1
            d2 = ca.vertcat(*[(px - others[2 * a]) ** 2 + (py - others[2 * a + 1]) ** 2
                              for a in range(m)])
            mpc.set_nl_cons("agents", c.barrier_margin**2 - d2, ub=0.0)
        if n_cells:
            box = [cells[4 * k:4 * k + 4] for k in range(n_cells)]
            mpc.set_nl_cons("rollout_cells", -ca.vertcat(
                *[smooth_cell_distance(px, py, b) for b in box]), ub=0.0)
            mpc.set_nl_cons("waypoint_cells", -first * ca.vertcat(
                *[smooth_cell_distance(u[0], u[1], b) for b in box]) - off, ub=0.0)
        r2 = ca.sumsqr(u - pose[:2])
        mpc.set_nl_cons("annulus", first * ca.vertcat(c.r_min**2 - r2, r2 - c.r_max**2) - off,
                        ub=0.0)
        mpc.bounds["lower", "_x", "pose"] = np.array([*self._low, -np.inf])
        mpc.bounds["upper", "_x", "pose"] = np.array([*self._high, np.inf])
        self._tvp = mpc.get_tvp_template()
        for k in range(c.horizon + 1):
            self._tvp["_tvp", k, "first"] = 1.0 if k == 0 else 0.0
        self._p = mpc.get_p_template(1)
        mpc.set_tvp_fun(lambda t: self._tvp)
        mpc.set_p_fun(lambda t: self._p)
        mpc.setup()
        return mpc

    @staticmethod
    def structure(problem: WaypointProblem) -> tuple[int, int, MPCConfig]:
        """``(obstacle cells, agents, config)``: what fixes one do-mpc model."""
        return (len(problem.scene.obstacles), int(problem.others.shape[0]), problem.config)

    def solve(self, problem: WaypointProblem, warm: np.ndarray | None = None) -> PeerStep:
        """One ``make_step`` at ``problem``'s state. ``warm`` (a waypoint) resets do-mpc's
        initial guess (and its history: a new episode); otherwise do-mpc warm-starts from its
        previous solution, as it does by itself."""
        if self.structure(problem) != self.key:
            raise ValueError(f"problem has structure {self.structure(problem)[:2]}, this "
                             f"do-mpc model was built for {self.key[:2]}")
        mpc = self._mpc
        state = problem.state
        lo = np.maximum(state[:2] - self._config.r_max, self._low)
        hi = np.minimum(state[:2] + self._config.r_max, self._high)
        origin, window = lattice_window(problem.field, self._window, self._spacing, lo, hi)
        if self.key[0]:
            self._p["_p", 0, "cells"] = scene_cells(problem).ravel()
        self._p["_p", 0, "origin"] = origin
        self._p["_p", 0, "window"] = window.ravel()
        traj = np.asarray(problem.others_trajectory, dtype=float)  # (H, m, 2)
        if self.key[1]:
            for k in range(self._config.horizon + 1):  # tvp k is used by step k: p^{k+1}
                self._tvp["_tvp", k, "others"] = traj[min(k, traj.shape[0] - 1)].ravel()
        x0 = np.concatenate([state, state[:2]])
        if warm is None and not self._started:  # do-mpc sleeps 5 s without an initial guess
            warm = state[:2] + np.array([self._config.r_max, 0.0])
        self._started = True
        with _quiet():
            mpc.bounds["lower", "_u", "waypoint"] = lo
            mpc.bounds["upper", "_u", "waypoint"] = hi
            if warm is not None:
                mpc.reset_history()
                mpc.x0 = x0
                mpc.u0 = np.clip(np.asarray(warm, dtype=float), lo, hi)
                mpc.set_initial_guess()
            try:
                w = np.asarray(mpc.make_step(x0), dtype=float).reshape(2)
            except Exception:  # noqa: BLE001 - a failed solve is data here
                return PeerStep(np.clip(state[:2] if warm is None else warm, lo, hi), False, 0,
                                float("nan"))
        stats = mpc.solver_stats
        return PeerStep(w, bool(stats.get("success", False)) and bool(np.all(np.isfinite(w))),
                        int(stats.get("iter_count", 0)),
                        float(stats.get("t_wall_total", float("nan"))))


class MPPIWaypoint:
    """The waypoint problem for pytorch_mppi's ``MPPI`` (needs torch; not run by CI).

    MPPI optimises a control sequence; here its "state" is the robot position (held), its
    control the waypoint's offset ``w - p`` (bounded to the annulus' square), horizon 1, and its
    running cost the exact augmented ``J`` of the step (100 outside the annulus), so one
    ``command`` draws ``n_samples`` offsets around the nominal (0) and returns their
    softmin-weighted mean (temperature ``lambda_``).
    """

    def __init__(self, config: MPCConfig, *, seed: int = 0, lambda_: float = 1e-2) -> None:
        import torch
        from pytorch_mppi import MPPI

        t0 = time.perf_counter()
        torch.manual_seed(seed)
        self._torch = torch
        self._config = config
        self._problem: WaypointProblem | None = None
        r = float(config.r_max)
        sigma = torch.eye(2, dtype=torch.double) * (r / 2) ** 2
        bound = torch.full((2,), r, dtype=torch.double)
        self._mppi = MPPI(lambda s, a: s, self._cost, 2, sigma, num_samples=config.n_samples,
                          horizon=1, lambda_=lambda_, u_min=-bound, u_max=bound)
        self.setup_seconds = time.perf_counter() - t0

    def _cost(self, state: Any, action: Any) -> Any:
        assert self._problem is not None
        c = self._config
        offset = action.detach().cpu().numpy().reshape(-1, 2)
        w = state.detach().cpu().numpy().reshape(-1, 2) + offset
        r = np.linalg.norm(offset, axis=1)
        j = self._problem.cost(w)
        j = np.where((r >= c.r_min) & (r <= c.r_max), j, c.infeasible_cost)
        return self._torch.as_tensor(j, dtype=self._torch.double)

    def solve(self, problem: WaypointProblem) -> PeerStep:
        """One ``command`` at ``problem``'s state."""
        self._problem = problem
        p = problem.state[:2]
        a = self._mppi.command(self._torch.as_tensor(p, dtype=self._torch.double))
        w = p + np.asarray(a.detach().cpu().numpy(), dtype=float).reshape(2)
        return PeerStep(w, True, 1, float("nan"))
