"""CasADi/IPOPT refinement NLP for the reference optimum (paper Section IV-C, eq. NMPC-A).

The paper computes the "true" optimum ``J*`` of each sampled MPC problem by gradient refinement
of the best of 2000 uniform samples. This module is that refinement as a smooth NLP over the
waypoint ``w`` (2 decision variables)::

    minimise    S(w)                               (shortest-path cost, linear interpolant)
    subject to  x^0 = x_k,  x^j = f(x^{j-1}, U(x^{j-1}, w)),  j = 1..H   (constraints (a),(b),(d))
                ||P x^j - x_o^j||^2 >= margin^2        for every other agent     (part of (c))
                sd(P x^j, cell) >= 0                   for nearby obstacle cells (part of (c))
                P x^j in W                                                     (h = -5 outside W)
                r_min^2 <= ||w - P x_k||^2 <= r_max^2,  w in W                  (the annulus)

Only constraints that some waypoint can make active enter the NLP (:func:`screen`): the
rollout moves at most ``dt v_max`` per step (3.3 cm over the horizon), so obstacle cells, agents
and the border of ``W`` beyond that reach cannot be met and are left out, which does not change
the feasible set; the waypoint's own obstacle constraint uses the cells within ``r_max``. The
waypoint is boxed to the annulus' bounding square clipped to ``W`` (IPOPT keeps its iterates
inside the box; the annulus itself is a constraint).

One parametric ``nlpsol`` is built per *problem structure* (:class:`NLPStructure`: horizon,
numbers of screened agents and cells, whether ``W``'s border is within reach, the lattice window,
controller constants, IPOPT options; a run meets a few dozen) and cached per process
(:func:`get_refiner`); every problem's data (state, the agents' predicted positions, the cells,
the lattice window of ``S``) enter as the parameter vector, so nothing is rebuilt per problem.

``S`` is the lattice's bilinear interpolation on the window of nodes that covers the box
(``ceil(2 r_max / h) + 2`` nodes per axis: 10 x 9 on the paper's grid), written in SX as the
tensor product of hat functions ``sum_ij V_ij hat(u - i) hat(v - j)``, ``hat(t) = max(0,
1 - |t|)``, which equals the interpolant of :class:`~nmpc_gap.arena.distance_field.DistanceField`
to rounding. Only the window's values are parameters (not all ~2 700 lattice values, as a
parametric ``casadi.interpolant`` would take): with the screening, a solve takes about 2.7 ms
(4.8 ms with the whole lattice).

Obstacle cells enter as smooth signed distances to the cell rectangle: with
``q = |p - c| - b`` (centre ``c``, half-size ``b``),
``sd = sqrt(max(q, 0)^2 + delta^2) - delta + min(max(q_x, q_y), 0)`` (``delta = 1e-5`` m),
which is C1 outside the cell and has a gradient pointing out of it inside. They apply to the
rollout positions and to the waypoint itself (a waypoint inside an obstacle is infeasible, as in
:meth:`WaypointProblem.feasible`). A disc of radius 0.2 m meets at most four of the
0.4 m x 0.48 m cells; at most :data:`OBSTACLE_SLOTS` = 6 (the nearest) are used.

The smooth model is only a guide: every refined point is re-scored with the numpy augmented cost
``J`` of :class:`nmpc_gap.arena.waypoint.WaypointProblem` (the controller's own), so a model
error can only make the reference weaker (measured by the dense check in
:mod:`nmpc_gap.calibration.reference`), never make a gap negative.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from nmpc_gap.arena.grid import WORKSPACE_HIGH, WORKSPACE_LOW
from nmpc_gap.arena.unicycle import U_HIGH
from nmpc_gap.arena.waypoint import WaypointProblem
from nmpc_gap.certify._validation import check_positive_float, check_positive_int

__all__ = [
    "IpoptSettings",
    "ActiveSet",
    "NLPStructure",
    "Refinement",
    "RefinementNLP",
    "get_refiner",
    "OBSTACLE_SLOTS",
    "SCREEN_TOLERANCE",
    "screen",
    "smooth_cell_distance",
    "lyapunov_step",
    "window_objective",
    "lattice_window",
]

OBSTACLE_SLOTS: int = 6
"""Most obstacle cells the waypoint constraint uses (those within ``r_max``; at most 4 on the
paper's grid)."""

SCREEN_TOLERANCE: float = 1e-3
"""Slack (m) on every distance :func:`screen` compares, so rounding never drops a constraint."""
_SD_DELTA = 1e-5


@dataclass(frozen=True)
class IpoptSettings:
    """IPOPT options of the refinement (solver output is always silenced)."""

    max_iter: int = 15
    """Iteration limit per refinement. A start from a good sample converges in 5-6 iterations
    (85 % of the converging runs within 15) unless the optimum sits on a kink of the
    piecewise-bilinear ``S``, where IPOPT cycles between the two sides until this limit (its last
    point is re-scored all the same)."""

    tol: float = 1e-8
    """IPOPT's convergence tolerance ``tol``."""

    acceptable_tol: float = 1e20
    """IPOPT's ``acceptable_tol``. ``S`` is piecewise bilinear, so at an optimum on a lattice line
    the dual infeasibility does not vanish; "acceptable" therefore means: the objective changed
    by less than ``acceptable_obj_change_tol`` (relative) for ``acceptable_iter`` iterations with
    the constraints satisfied (violation <= 1e-8, complementarity <= 1e-6)."""

    acceptable_obj_change_tol: float = 1e-9
    """IPOPT's ``acceptable_obj_change_tol`` (see ``acceptable_tol``)."""

    acceptable_iter: int = 3
    """IPOPT's ``acceptable_iter``."""

    mu_init: float = 1e-3
    """Initial barrier parameter; small because starts are near-optimal samples."""

    bound_push: float = 1e-6
    """``bound_push`` / ``bound_frac``: how far IPOPT moves a start off active bounds."""

    hessian: str = "exact"
    """``hessian_approximation``: ``"exact"`` or ``"limited-memory"``."""

    def __post_init__(self) -> None:
        check_positive_int("max_iter", self.max_iter)
        check_positive_int("acceptable_iter", self.acceptable_iter, minimum=0)
        for name in ("tol", "acceptable_tol", "acceptable_obj_change_tol", "mu_init",
                     "bound_push"):
            check_positive_float(name, getattr(self, name))
        if self.hessian not in ("exact", "limited-memory"):
            raise ValueError(f"hessian must be 'exact' or 'limited-memory', got {self.hessian!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def options(self) -> dict[str, Any]:
        """The ``nlpsol`` options dict."""
        return {
            "print_time": False,
            "error_on_fail": False,
            "calc_lam_p": False,  # parameter multipliers are not needed
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": self.max_iter,
            "ipopt.tol": self.tol,
            "ipopt.acceptable_tol": self.acceptable_tol,
            "ipopt.acceptable_iter": self.acceptable_iter,
            "ipopt.acceptable_dual_inf_tol": 1e20,
            "ipopt.acceptable_obj_change_tol": self.acceptable_obj_change_tol,
            "ipopt.acceptable_constr_viol_tol": 1e-8,
            "ipopt.acceptable_compl_inf_tol": 1e-6,
            "ipopt.mu_init": self.mu_init,
            "ipopt.bound_push": self.bound_push,
            "ipopt.bound_frac": self.bound_push,
            "ipopt.hessian_approximation": self.hessian,
        }


@dataclass(frozen=True)
class ActiveSet:
    """The constraints of one problem that can be active for some waypoint (see :func:`screen`).

    Attributes
    ----------
    waypoint_cells : ndarray (k, 4)
        ``[cx, cy, hx, hy]`` of the obstacle cells within ``r_max`` of the robot (nearest first,
        at most :data:`OBSTACLE_SLOTS`); the waypoint must lie outside them.
    rollout_cells : ndarray (k', 4)
        The cells within the rollout's reach ``H dt v_max`` (+ :data:`SCREEN_TOLERANCE`); every
        rollout position must lie outside them.
    agents : ndarray (a,) of int
        Indices of the uncontrolled agents that some rollout step can come within the margin of.
    workspace : bool
        The rollout can reach the border of ``W``.
    """

    waypoint_cells: np.ndarray
    rollout_cells: np.ndarray
    agents: np.ndarray
    workspace: bool


def screen(problem: WaypointProblem) -> ActiveSet:
    """The constraints of ``problem`` that can be active; the others hold for every waypoint.

    Exact, by the reach of the rollout: each step moves at most ``dt v_max``, so the ``j``-th
    rollout position is within ``j dt v_max`` of the robot whatever the waypoint. An obstacle
    cell farther than ``H dt v_max``, an agent whose predicted position ``o^j`` is farther than
    ``margin + j dt v_max`` at every step, and the border of ``W`` when it is farther than
    ``H dt v_max`` cannot be met, so leaving their constraints out of the NLP does not change
    its feasible set (all distances get :data:`SCREEN_TOLERANCE` of slack against rounding).
    The waypoint itself lies within ``r_max``, which selects the waypoint's cells.
    """
    c = problem.config
    scene = problem.scene
    p0 = problem.state[:2]
    step = c.dt * float(U_HIGH[0])
    reach = c.horizon * step + SCREEN_TOLERANCE
    empty = np.empty((0, 4))
    wp_cells = roll_cells = empty
    if scene.obstacles:
        lows = np.array([scene.cell_bounds(r, q)[0] for r, q in scene.obstacles])
        highs = np.array([scene.cell_bounds(r, q)[1] for r, q in scene.obstacles])
        centre, half = 0.5 * (lows + highs), 0.5 * (highs - lows)
        dist = np.linalg.norm(np.maximum(np.abs(p0 - centre) - half, 0.0), axis=1)
        order = np.argsort(dist, kind="stable")
        near = order[dist[order] <= c.r_max + SCREEN_TOLERANCE][:OBSTACLE_SLOTS]
        cells = np.concatenate([centre, half], axis=1)
        wp_cells = cells[near]
        roll_cells = cells[order[dist[order] <= reach]]
    traj = np.asarray(problem.others_trajectory, dtype=float)  # (H, m, 2)
    if traj.shape[1]:
        d = np.linalg.norm(traj - p0, axis=2)  # (H, m)
        slack = c.barrier_margin + step * np.arange(1, c.horizon + 1) + SCREEN_TOLERANCE
        agents = np.flatnonzero(np.any(d <= slack[:, None], axis=0))
    else:
        agents = np.empty(0, dtype=np.intp)
    to_border = min(float(np.min(p0 - WORKSPACE_LOW)), float(np.min(WORKSPACE_HIGH - p0)))
    return ActiveSet(waypoint_cells=wp_cells, rollout_cells=roll_cells, agents=agents,
                     workspace=to_border <= reach)


def _window_shape(field_shape: tuple[int, int], spacing: tuple[float, float],
                  r_max: float) -> tuple[int, int]:
    """``(nx, ny)`` lattice nodes that cover any ``2 r_max`` square: ``ceil(2 r_max / h) + 2``."""
    ny, nx = field_shape
    hx, hy = spacing
    return (min(nx, math.ceil(2.0 * r_max / hx - 1e-9) + 2),
            min(ny, math.ceil(2.0 * r_max / hy - 1e-9) + 2))


@dataclass(frozen=True)
class NLPStructure:
    """Everything that fixes the symbolic NLP (the cache key); problem data are parameters.

    The counts come from :func:`screen`: one structure per combination of active constraint
    counts, so a run meets a few dozen structures, each built once per process.
    """

    horizon: int
    n_agents: int
    n_waypoint_cells: int
    n_rollout_cells: int
    workspace: bool
    window: tuple[int, int]
    spacing: tuple[float, float]
    dt: float
    linear_gain: float
    angular_gain: float
    barrier_margin: float
    r_min: float
    r_max: float
    v_max: float
    omega_max: float
    ipopt: IpoptSettings

    @classmethod
    def of(cls, problem: WaypointProblem, ipopt: IpoptSettings,
           active: ActiveSet | None = None) -> NLPStructure:
        c = problem.config
        f = problem.field
        a = screen(problem) if active is None else active
        spacing = ((float(f.xs[-1]) - float(f.xs[0])) / (f.xs.size - 1),
                   (float(f.ys[-1]) - float(f.ys[0])) / (f.ys.size - 1))
        return cls(
            horizon=int(c.horizon),
            n_agents=int(a.agents.size),
            n_waypoint_cells=int(a.waypoint_cells.shape[0]),
            n_rollout_cells=int(a.rollout_cells.shape[0]),
            workspace=bool(a.workspace),
            window=_window_shape(f.values.shape, spacing, float(c.r_max)),
            spacing=spacing,
            dt=float(c.dt),
            linear_gain=float(c.linear_gain),
            angular_gain=float(c.angular_gain),
            barrier_margin=float(c.barrier_margin),
            r_min=float(c.r_min),
            r_max=float(c.r_max),
            v_max=float(U_HIGH[0]),
            omega_max=float(U_HIGH[1]),
            ipopt=ipopt,
        )

    @property
    def reach(self) -> float:
        """Farthest the rollout can move from ``x_k``: ``H dt v_max``."""
        return self.horizon * self.dt * self.v_max


@dataclass(frozen=True)
class Refinement:
    """One IPOPT run from one start.

    Attributes
    ----------
    x : ndarray (2,) or None
        IPOPT's final waypoint (None when the call raised).
    status : str
        IPOPT's ``return_status`` (e.g. ``"Solve_Succeeded"``) or ``"exception: ..."``.
    iterations : int
        IPOPT iterations (0 after an exception).
    success : bool
        IPOPT reported success (``Solve_Succeeded`` or ``Solved_To_Acceptable_Level``).
    """

    x: np.ndarray | None
    status: str
    iterations: int
    success: bool


def smooth_cell_distance(x: Any, y: Any, cell: Any) -> Any:
    """Smooth signed distance (CasADi) of ``(x, y)`` to the rectangle ``cell = [cx, cy, hx,
    hy]``: the NLP's obstacle constraint ``>= 0`` (see the module docstring)."""
    import casadi as ca

    qx = ca.fabs(x - cell[0]) - cell[2]
    qy = ca.fabs(y - cell[1]) - cell[3]
    out = ca.sqrt(ca.fmax(qx, 0) ** 2 + ca.fmax(qy, 0) ** 2 + _SD_DELTA**2)
    return out - _SD_DELTA + ca.fmin(ca.fmax(qx, qy), 0)


def lyapunov_step(px: Any, py: Any, th: Any, w: Any, *, dt: float, linear_gain: float,
                  angular_gain: float, v_max: float, omega_max: float) -> tuple[Any, Any, Any]:
    """One step (CasADi) of the unicycle under the Lyapunov controller towards waypoint ``w``:
    the NLP's rollout (constraints (a), (b), (d)); returns the next ``(px, py, th)``."""
    import casadi as ca

    c, sn = ca.cos(th), ca.sin(th)
    dx, dy = w[0] - px, w[1] - py
    v = ca.fmin(ca.fmax(linear_gain * (dx * c + dy * sn), -v_max), v_max)
    om = ca.fmin(ca.fmax(angular_gain * (dy * c - dx * sn), -omega_max), omega_max)
    return px + dt * v * c, py + dt * v * sn, th + dt * om


def window_objective(w: Any, origin: Any, coef: Any, window: tuple[int, int],
                     spacing: tuple[float, float]) -> Any:
    """``S(w)`` (CasADi) on a lattice window: origin ``(2,)``, values ``coef`` ``(ny', nx')``
    row-major (like ``DistanceField.values``), ``window = (nx', ny')`` nodes ``spacing`` apart.

    Bilinear interpolation written as a tensor product of hat functions,
    ``S(w) = sum_ij V[j, i] hat(u - i) hat(v - j)``, ``hat(t) = max(0, 1 - |t|)``: exact on a
    uniform lattice for ``w`` inside the window, 0 far outside it.
    """
    import casadi as ca

    wx, wy = window
    u = (w[0] - origin[0]) / spacing[0]
    v = (w[1] - origin[1]) / spacing[1]
    hat_u = ca.vertcat(*[ca.fmax(0, 1 - ca.fabs(u - i)) for i in range(wx)])
    hat_v = ca.vertcat(*[ca.fmax(0, 1 - ca.fabs(v - j)) for j in range(wy)])
    return ca.dot(hat_v, ca.mtimes(ca.reshape(coef, wx, wy).T, hat_u))


def lattice_window(field: Any, window: tuple[int, int], spacing: tuple[float, float],
                   lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Origin ``(2,)`` and values ``(ny', nx')`` of the ``window`` of ``field``'s lattice that
    covers the box ``[lo, hi]`` (for :func:`window_objective`)."""
    wx, wy = window
    hx, hy = spacing
    i0 = min(max(math.floor((lo[0] - field.xs[0]) / hx), 0), field.xs.size - wx)
    j0 = min(max(math.floor((lo[1] - field.ys[0]) / hy), 0), field.ys.size - wy)
    if field.xs[i0 + wx - 1] < hi[0] or field.ys[j0 + wy - 1] < hi[1]:  # cannot happen
        raise RuntimeError("lattice window does not cover the waypoint box")
    return (np.array([field.xs[i0], field.ys[j0]]),
            np.asarray(field.values[j0:j0 + wy, i0:i0 + wx], dtype=float))


class RefinementNLP:
    """The parametric IPOPT NLP of one :class:`NLPStructure` (build once, solve many).

    Parameter vector (:meth:`parameters`): ``[state (3), others' predictions (H, a, 2),
    waypoint cells (k, 4), rollout cells (k', 4), window origin (2), window values (ny', nx')]``.
    """

    def __init__(self, structure: NLPStructure) -> None:
        import casadi as ca

        self.structure = s = structure
        H, m = s.horizon, s.n_agents
        kw, kr = s.n_waypoint_cells, s.n_rollout_cells
        wx, wy = s.window

        w = ca.SX.sym("w", 2)
        state = ca.SX.sym("state", 3)
        others = ca.SX.sym("others", 2 * m * H)  # (H, a, 2) row-major
        wp_cells = ca.SX.sym("waypoint_cells", 4 * kw)
        roll_cells = ca.SX.sym("rollout_cells", 4 * kr)
        origin = ca.SX.sym("origin", 2)
        coef = ca.SX.sym("window", wx * wy)  # (ny', nx') row-major, like DistanceField.values
        px, py, th = state[0], state[1], state[2]
        g: list[Any] = []
        lbg: list[float] = []
        ubg: list[float] = []
        for k in range(kw):  # the waypoint itself outside the obstacles
            g.append(smooth_cell_distance(w[0], w[1], wp_cells[4 * k:4 * k + 4]))
            lbg.append(0.0)
            ubg.append(math.inf)
        for j in range(H):
            px, py, th = lyapunov_step(px, py, th, w, dt=s.dt, linear_gain=s.linear_gain,
                                       angular_gain=s.angular_gain, v_max=s.v_max,
                                       omega_max=s.omega_max)
            for a in range(m):
                k0 = 2 * (j * m + a)
                g.append((px - others[k0]) ** 2 + (py - others[k0 + 1]) ** 2)
                lbg.append(s.barrier_margin**2)
                ubg.append(math.inf)
            for k in range(kr):
                g.append(smooth_cell_distance(px, py, roll_cells[4 * k:4 * k + 4]))
                lbg.append(0.0)
                ubg.append(math.inf)
            if s.workspace:
                g.extend([px, py])
                lbg.extend([float(WORKSPACE_LOW[0]), float(WORKSPACE_LOW[1])])
                ubg.extend([float(WORKSPACE_HIGH[0]), float(WORKSPACE_HIGH[1])])
        d = w - state[:2]
        g.append(ca.dot(d, d))
        lbg.append(s.r_min**2)
        ubg.append(s.r_max**2)

        # S on the window (the box bounds keep w inside it)
        objective = window_objective(w, origin, coef, s.window, s.spacing)

        data = ca.vertcat(state, others, wp_cells, roll_cells)
        self._n_data = data.numel()
        constraints = ca.Function("rollout_constraints", [w, data], [ca.vertcat(*g)])
        p = ca.vertcat(data, origin, coef)
        nlp = {"x": w, "p": p, "f": objective, "g": ca.vertcat(*g)}
        self._solver = ca.nlpsol("reference_refinement", "ipopt", nlp, s.ipopt.options())
        self._objective = ca.Function("S_window", [w, p], [objective])
        self._lbg = np.array(lbg)
        self._ubg = np.array(ubg)
        self._constraints = constraints

    # ----------------------------------------------------------------- parameters
    def _check(self, problem: WaypointProblem, active: ActiveSet) -> None:
        key = NLPStructure.of(problem, self.structure.ipopt, active)
        if key != self.structure:
            raise ValueError("problem does not have this NLP's structure; use get_refiner(problem)")

    def parameters(self, problem: WaypointProblem, active: ActiveSet | None = None) -> np.ndarray:
        """The parameter vector of ``problem`` (see the class docstring); ``active`` is
        ``screen(problem)`` if the caller already has it."""
        a = screen(problem) if active is None else active
        self._check(problem, a)
        origin, window = self._window(problem)
        traj = np.asarray(problem.others_trajectory, dtype=float)[:, a.agents]  # (H, a, 2)
        return np.concatenate([problem.state, traj.ravel(), a.waypoint_cells.ravel(),
                               a.rollout_cells.ravel(), origin, window.ravel()])

    def _window(self, problem: WaypointProblem) -> tuple[np.ndarray, np.ndarray]:
        """Origin and values of the lattice window that covers :meth:`box`."""
        lo, hi = self.box(problem)
        return lattice_window(problem.field, self.structure.window, self.structure.spacing,
                              lo, hi)

    def box(self, problem: WaypointProblem) -> tuple[np.ndarray, np.ndarray]:
        """``(lbx, ubx)``: the annulus' bounding square clipped to ``W`` (IPOPT stays inside)."""
        p0 = problem.state[:2]
        r = self.structure.r_max
        return (np.maximum(p0 - r, WORKSPACE_LOW).astype(float),
                np.minimum(p0 + r, WORKSPACE_HIGH).astype(float))

    # ----------------------------------------------------------------- solving
    def refine(self, problem: WaypointProblem, starts: np.ndarray,
               parameters: np.ndarray | None = None) -> list[Refinement]:
        """Run IPOPT from each row of ``starts`` ``(k, 2)``; exceptions are caught, recorded."""
        p = self.parameters(problem) if parameters is None else parameters
        lbx, ubx = self.box(problem)
        out = []
        for x0 in np.asarray(starts, dtype=float).reshape(-1, 2):
            try:
                res = self._solver(x0=np.clip(x0, lbx, ubx), p=p, lbx=lbx, ubx=ubx,
                                   lbg=self._lbg, ubg=self._ubg)
                st = self._solver.stats()
                x = np.asarray(res["x"], dtype=float).reshape(2)
                status = str(st.get("return_status", "unknown"))
                out.append(Refinement(
                    x=x if np.all(np.isfinite(x)) else None,
                    status=status,
                    iterations=int(st.get("iter_count", 0)),
                    success=bool(st.get("success", False)) and np.all(np.isfinite(x)),
                ))
            except Exception as exc:  # noqa: BLE001 - IPOPT/CasADi errors are data here
                out.append(Refinement(x=None, status=f"exception: {type(exc).__name__}: "
                                      f"{str(exc)[:120]}", iterations=0, success=False))
        return out

    def constraint_values(self, problem: WaypointProblem, w: Any) -> np.ndarray:
        """The smooth constraint vector ``g(w)`` (for tests / diagnostics)."""
        p = self.parameters(problem)
        return np.asarray(self._constraints(np.asarray(w, float), p[:self._n_data])).ravel()

    def objective(self, problem: WaypointProblem, w: Any) -> float:
        """The NLP's ``S(w)`` (for tests: equals :attr:`WaypointProblem.field` in the box)."""
        return float(self._objective(np.asarray(w, float), self.parameters(problem)))

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lbg, ubg)`` of :meth:`constraint_values`."""
        return self._lbg, self._ubg


_CACHE: dict[NLPStructure, RefinementNLP] = {}


def get_refiner(problem: WaypointProblem, ipopt: IpoptSettings | None = None,
                active: ActiveSet | None = None) -> RefinementNLP:
    """The process-wide :class:`RefinementNLP` for ``problem``'s structure (built on first use);
    ``active`` is ``screen(problem)`` if the caller already has it."""
    key = NLPStructure.of(problem, ipopt or IpoptSettings(), active)
    nlp = _CACHE.get(key)
    if nlp is None:
        nlp = _CACHE[key] = RefinementNLP(key)
    return nlp
