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

One parametric ``nlpsol`` is built per *problem structure* (:class:`NLPStructure`: horizon,
number of other agents, obstacle slots, lattice shape, controller constants, IPOPT options) and
cached per process (:func:`get_refiner`); every problem's data (state, the others' predicted
positions, the nearest obstacle cells, the lattice values of ``S``) enters as the parameter vector,
so nothing is rebuilt per problem. ``S`` is ``casadi.interpolant(name, "linear", [xs, ys], 1)``:
the parametric variant whose coefficients are a second input, on the same lattice and value
ordering as :meth:`nmpc_gap.distance_field.DistanceField.casadi_function`.

Obstacle cells enter as smooth signed distances to the cell rectangle: with
``q = |p - c| - b`` (centre ``c``, half-size ``b``),
``sd = sqrt(max(q, 0)^2 + delta^2) - delta + min(max(q_x, q_y), 0)`` (``delta = 1e-5`` m),
which is C1 outside the cell and has a gradient pointing out of it inside. They apply to every
rollout position and to the waypoint itself (a waypoint inside an obstacle is infeasible, as in
:meth:`WaypointProblem.feasible`). Only cells within ``r_max`` of the robot can matter (the
waypoint is within ``r_max``, the rollout within ``H dt v_max`` = 3.3 cm); a disc of radius
0.2 m meets at most four of the 0.4 m x 0.48 m cells, and the structure has
:data:`OBSTACLE_SLOTS` = 6 (unused slots hold a far-away dummy cell; should more cells ever be
near, the nearest six are used — the model is only a guide).

The smooth model is only a guide: every refined point is re-scored with the numpy augmented cost
``J`` of :class:`nmpc_gap.mpc.WaypointProblem` (the controller's own), so a model error can only
make the reference weaker (measured by the dense check in :mod:`nmpc_gap.calibration.reference`),
never make a gap negative.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from nmpc_gap.arena import WORKSPACE_HIGH, WORKSPACE_LOW
from nmpc_gap.mpc import WaypointProblem
from nmpc_gap.unicycle import U_HIGH

__all__ = [
    "IpoptSettings",
    "NLPStructure",
    "Refinement",
    "RefinementNLP",
    "get_refiner",
    "clear_cache",
    "OBSTACLE_SLOTS",
]

OBSTACLE_SLOTS: int = 6
"""Obstacle cells per NLP (cells within ``r_max`` of the robot; at most 4 on the paper's grid)."""

_DUMMY_CELL = (100.0, 100.0, 0.1, 0.1)  # centre far outside W: the constraint is never active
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
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or \
                self.max_iter < 1:
            raise ValueError(f"max_iter must be an integer >= 1, got {self.max_iter!r}")
        if isinstance(self.acceptable_iter, bool) or not isinstance(self.acceptable_iter, int) \
                or self.acceptable_iter < 0:
            raise ValueError(f"acceptable_iter must be an integer >= 0, got "
                             f"{self.acceptable_iter!r}")
        for name in ("tol", "acceptable_tol", "acceptable_obj_change_tol", "mu_init",
                     "bound_push"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")
        if self.hessian not in ("exact", "limited-memory"):
            raise ValueError(f"hessian must be 'exact' or 'limited-memory', got {self.hessian!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def options(self) -> dict[str, Any]:
        """The ``nlpsol`` options dict."""
        return {
            "print_time": False,
            "error_on_fail": False,
            "calc_lam_p": False,  # 2700 parameters: their multipliers cost ~4 ms per solve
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
class NLPStructure:
    """Everything that fixes the symbolic NLP (the cache key); problem data are parameters."""

    horizon: int
    n_others: int
    lattice_x: tuple[float, ...]
    lattice_y: tuple[float, ...]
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
    def of(cls, problem: WaypointProblem, ipopt: IpoptSettings) -> NLPStructure:
        c = problem.config
        f = problem.field
        return cls(
            horizon=int(c.horizon),
            n_others=int(problem.others.shape[0]),
            lattice_x=tuple(float(v) for v in f.xs),
            lattice_y=tuple(float(v) for v in f.ys),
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


class RefinementNLP:
    """The parametric IPOPT NLP of one :class:`NLPStructure` (build once, solve many)."""

    def __init__(self, structure: NLPStructure) -> None:
        import casadi as ca

        self.structure = s = structure
        H, m, K = s.horizon, s.n_others, OBSTACLE_SLOTS
        xs = np.asarray(s.lattice_x)
        ys = np.asarray(s.lattice_y)
        self._n_coef = xs.size * ys.size

        # rollout and constraints in SX (fast), the S lookup as an MX interpolant call
        w = ca.SX.sym("w", 2)
        state = ca.SX.sym("state", 3)
        others = ca.SX.sym("others", 2 * m * H)  # (H, m, 2) row-major
        cells = ca.SX.sym("cells", 4 * K)  # (K, [cx, cy, hx, hy])
        px, py, th = state[0], state[1], state[2]
        g: list[Any] = []
        lbg: list[float] = []
        ubg: list[float] = []
        def outside(x: Any, y: Any, k: int) -> Any:
            cx, cy, hx, hy = (cells[4 * k + i] for i in range(4))
            qx = ca.fabs(x - cx) - hx
            qy = ca.fabs(y - cy) - hy
            out = ca.sqrt(ca.fmax(qx, 0) ** 2 + ca.fmax(qy, 0) ** 2 + _SD_DELTA**2)
            return out - _SD_DELTA + ca.fmin(ca.fmax(qx, qy), 0)

        for k in range(K):  # the waypoint itself outside the obstacles
            g.append(outside(w[0], w[1], k))
            lbg.append(0.0)
            ubg.append(math.inf)
        for j in range(H):
            c, sn = ca.cos(th), ca.sin(th)
            dx, dy = w[0] - px, w[1] - py
            v = ca.fmin(ca.fmax(s.linear_gain * (dx * c + dy * sn), -s.v_max), s.v_max)
            om = ca.fmin(ca.fmax(s.angular_gain * (dy * c - dx * sn), -s.omega_max),
                         s.omega_max)
            px = px + s.dt * v * c
            py = py + s.dt * v * sn
            th = th + s.dt * om
            for a in range(m):
                k0 = 2 * (j * m + a)
                g.append((px - others[k0]) ** 2 + (py - others[k0 + 1]) ** 2)
                lbg.append(s.barrier_margin**2)
                ubg.append(math.inf)
            for k in range(K):
                g.append(outside(px, py, k))
                lbg.append(0.0)
                ubg.append(math.inf)
            g.extend([px, py])
            lbg.extend([float(WORKSPACE_LOW[0]), float(WORKSPACE_LOW[1])])
            ubg.extend([float(WORKSPACE_HIGH[0]), float(WORKSPACE_HIGH[1])])
        d = w - state[:2]
        g.append(ca.dot(d, d))
        lbg.append(s.r_min**2)
        ubg.append(s.r_max**2)
        data = ca.vertcat(state, others, cells)
        constraints = ca.Function("rollout_constraints", [w, data], [ca.vertcat(*g)])

        lut = ca.interpolant("S_lattice", "linear", [xs, ys], 1)
        wm = ca.MX.sym("w", 2)
        dm = ca.MX.sym("data", data.numel())
        coef = ca.MX.sym("coef", self._n_coef)
        nlp = {"x": wm, "p": ca.vertcat(dm, coef), "f": lut(wm, coef), "g": constraints(wm, dm)}
        self._solver = ca.nlpsol("reference_refinement", "ipopt", nlp, s.ipopt.options())
        self._lbg = np.array(lbg)
        self._ubg = np.array(ubg)
        self._lbx = np.asarray(WORKSPACE_LOW, dtype=float)
        self._ubx = np.asarray(WORKSPACE_HIGH, dtype=float)
        self._constraints = constraints

    # ----------------------------------------------------------------- parameters
    def parameters(self, problem: WaypointProblem) -> np.ndarray:
        """The parameter vector of ``problem``: state, others (H, m, 2), cells, S lattice."""
        s = self.structure
        scene = problem.scene
        p0 = problem.state[:2]
        cells = np.tile(np.asarray(_DUMMY_CELL), (OBSTACLE_SLOTS, 1))
        if scene.obstacles:
            lows = np.array([scene.cell_bounds(r, c)[0] for r, c in scene.obstacles])
            highs = np.array([scene.cell_bounds(r, c)[1] for r, c in scene.obstacles])
            centre, half = 0.5 * (lows + highs), 0.5 * (highs - lows)
            dist = np.linalg.norm(np.maximum(np.abs(p0 - centre) - half, 0.0), axis=1)
            near = np.flatnonzero(dist <= s.r_max + 1e-6)
            near = near[np.argsort(dist[near], kind="stable")][:OBSTACLE_SLOTS]
            cells[: near.size, :2] = centre[near]
            cells[: near.size, 2:] = half[near]
        traj = np.asarray(problem.others_trajectory, dtype=float)  # (H, m, 2)
        return np.concatenate([problem.state, traj.ravel(), cells.ravel(),
                               problem.field.values.ravel(order="C")])

    # ----------------------------------------------------------------- solving
    def refine(self, problem: WaypointProblem, starts: np.ndarray,
               parameters: np.ndarray | None = None) -> list[Refinement]:
        """Run IPOPT from each row of ``starts`` ``(k, 2)``; exceptions are caught, recorded."""
        p = self.parameters(problem) if parameters is None else parameters
        out = []
        for x0 in np.asarray(starts, dtype=float).reshape(-1, 2):
            try:
                res = self._solver(x0=x0, p=p, lbx=self._lbx, ubx=self._ubx,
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
        n_data = p.size - self._n_coef
        return np.asarray(self._constraints(np.asarray(w, float), p[:n_data])).ravel()

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lbg, ubg)`` of :meth:`constraint_values`."""
        return self._lbg, self._ubg


_CACHE: dict[NLPStructure, RefinementNLP] = {}


def get_refiner(problem: WaypointProblem, ipopt: IpoptSettings | None = None) -> RefinementNLP:
    """The process-wide :class:`RefinementNLP` for ``problem``'s structure (built on first use)."""
    key = NLPStructure.of(problem, ipopt or IpoptSettings())
    nlp = _CACHE.get(key)
    if nlp is None:
        nlp = _CACHE[key] = RefinementNLP(key)
    return nlp


def clear_cache() -> None:
    """Forget the cached solvers (they are rebuilt on next use)."""
    _CACHE.clear()
