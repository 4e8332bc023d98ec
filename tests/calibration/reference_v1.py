"""nmpc-gap 0.1.0's reference search (IPOPT from the best samples first, then the zoom), kept
verbatim to test :mod:`nmpc_gap.calibration.reference` against: its ``project`` and
``local_search`` must give bit-identical results, its reference value an upper bound
(to 1e-9) of the new one on the same environments."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from nmpc_gap.arena.waypoint import WaypointProblem
from nmpc_gap.calibration.nlp import IpoptSettings, Refinement, get_refiner, screen
from nmpc_gap.certify._validation import as_generator, check_positive_float, check_positive_int

__all__ = ["ReferenceSettings", "reference_optimum", "project", "local_search"]

W_INSET = 1e-6
"""Projections onto the waypoint set stay this far (m) inside ``W`` (see :func:`project`)."""


@dataclass(frozen=True)
class ReferenceSettings:
    """How :func:`reference_optimum` searches for ``J*`` (defaults: the package's reference)."""

    n_samples: int = 2000
    """Uniform samples of the waypoint set (the paper's 2000)."""

    rim_points: int = 1024
    """Waypoints of the polar grid on the outer rim ``r_max`` (0 = none)."""

    local_candidates: int = 8
    """Distinct candidates the exact-``J`` local search starts from (0 = no local search)."""

    distinct_radius: float = 0.01
    """Minimum distance (m) between the candidates chosen for local search."""

    local_rounds: int = 12
    """Rounds of the local search."""

    local_samples: int = 48
    """Points sampled around each candidate per round."""

    local_radius: float = 0.01
    """Initial radius (m) of the local-search disc (about the spacing of 2000 samples)."""

    top_k: int = 5
    """IPOPT refinements per problem, from the best distinct candidates (0 = none)."""

    ipopt: IpoptSettings = field(default_factory=IpoptSettings)
    """IPOPT options of the refinement."""

    def __post_init__(self) -> None:
        check_positive_int("n_samples", self.n_samples)
        for name in ("rim_points", "local_candidates", "top_k"):
            check_positive_int(name, getattr(self, name), minimum=0)
        check_positive_int("local_rounds", self.local_rounds)
        check_positive_int("local_samples", self.local_samples)
        for name in ("distinct_radius", "local_radius"):
            check_positive_float(name, getattr(self, name))
        if isinstance(self.ipopt, dict):
            object.__setattr__(self, "ipopt", IpoptSettings(**self.ipopt))
        if not isinstance(self.ipopt, IpoptSettings):
            raise TypeError(f"ipopt must be IpoptSettings, got {type(self.ipopt).__name__}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ReferenceSettings:
        d = dict(data)
        d["ipopt"] = IpoptSettings(**d.get("ipopt", {}))
        return cls(**d)


@dataclass(frozen=True, eq=False)
class ReferenceResult:
    """Outcome of :func:`reference_optimum` for one problem.

    Attributes
    ----------
    value : float
        The reference ``J*``: the minimum of the numpy ``J`` over every evaluated point.
    x : ndarray (2,)
        A waypoint attaining ``value``.
    source : str
        Which stage found ``x``: ``"samples"``, ``"rim"``, ``"local"``, ``"ipopt"`` or
        ``"candidates"`` (the extra candidates passed in).
    best_sample_value : float
        Best of the ``n_samples`` uniform samples alone (the paper's starting point).
    search_value : float
        ``value`` without the extra candidates (what the search itself found).
    refinements : tuple of Refinement
        One per IPOPT run (status, iterations, point).
    refined_values : ndarray (k,)
        ``J`` at each IPOPT point after projection onto the waypoint set (inf if unusable).
    n_evaluations : int
        Points at which ``J`` was evaluated.
    """

    value: float
    x: np.ndarray
    source: str
    best_sample_value: float
    search_value: float
    refinements: tuple[Refinement, ...]
    refined_values: np.ndarray
    n_evaluations: int

    @property
    def ipopt_failures(self) -> int:
        """IPOPT runs that did not report success (including exceptions)."""
        return sum(not r.success for r in self.refinements)

    @property
    def improvement(self) -> float:
        """How much the search improved on the best uniform sample (>= 0)."""
        return float(self.best_sample_value - self.search_value)


@dataclass(frozen=True)
class DenseCheck:
    """Outcome of :func:`dense_check`: does a dense uniform search beat the reference?"""

    n_points: int
    """Uniform samples evaluated."""
    best_value: float
    """Their minimum ``J`` (``inf`` if none had ``S`` below the reference)."""
    beaten_by: float
    """``max(0, reference - best_value)``: how much the dense search beat the reference."""


# ----------------------------------------------------------------------------- geometry helpers
def project(problem: WaypointProblem, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project ``points`` (n, 2) onto the waypoint set; return ``(projected, inside)``.

    Radial clamp to ``[r_min, r_max]`` around the robot, then a clip to ``W`` shrunk by
    :data:`W_INSET` (1e-6 m); a clipped point can fall inside ``r_min`` near a corner of ``W``,
    which ``inside`` (``space.contains``) reports.

    Why the inset: the reference is the optimum up to sets of zero area (no sampling controller
    can ever draw a point of a line), and on the boundary of ``W`` the cost need not be the limit
    of its values inside (e.g. an obstacle edge on ``W``'s boundary, which
    :meth:`Scene.in_obstacle` also counts as obstacle; the inset is a second guard). 1e-6 m
    inside changes ``J`` by at most ~1e-6 elsewhere.
    """
    sp = problem.space
    P = np.asarray(points, dtype=float).reshape(-1, 2)
    d = P - sp.center
    r = np.sqrt(np.einsum("ij,ij->i", d, d))
    rr = np.clip(r, sp.r_min, sp.r_max)
    scale = np.divide(rr, r, out=np.ones_like(r), where=r > 0)
    Q = sp.center + d * scale[:, None]
    if sp.bounds is not None:
        np.clip(Q, sp.bounds[0] + W_INSET, sp.bounds[1] - W_INSET, out=Q)
    return Q, sp.contains(Q)


def _checked(problem: WaypointProblem, points: np.ndarray) -> np.ndarray:
    """``problem.cost(points)``; a NaN or infinite cost raises (the environment then fails)."""
    J = np.asarray(problem.cost(points), dtype=float)
    if not np.isfinite(J).all():
        raise ValueError(f"the cost J returned {int((~np.isfinite(J)).sum())} non-finite "
                         f"value(s) for {J.size} waypoints")
    return J


def _projected_cost(problem: WaypointProblem, points: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """``(projected points, J there)``; points outside the waypoint set get ``inf``."""
    Q, inside = project(problem, points)
    J = np.full(Q.shape[0], np.inf)
    if inside.any():
        J[inside] = _checked(problem, Q[inside])
    return Q, J


def _cost(problem: WaypointProblem, points: np.ndarray) -> np.ndarray:
    """``J`` at projected points; points outside the waypoint set get ``inf``."""
    return _projected_cost(problem, points)[1]


def _rim(problem: WaypointProblem, n: int) -> np.ndarray:
    if n == 0:
        return np.empty((0, 2))
    sp = problem.space
    t = (2.0 * math.pi / n) * np.arange(n)
    P = sp.center + sp.r_max * np.column_stack([np.cos(t), np.sin(t)])
    Q, inside = project(problem, P)
    return Q[inside]


def _distinct(points: np.ndarray, values: np.ndarray, k: int, radius: float,
              pool: int = 256) -> np.ndarray:
    """Indices of up to ``k`` best points pairwise >= ``radius`` apart (greedy by value)."""
    if k == 0 or points.shape[0] == 0:
        return np.empty(0, dtype=np.intp)
    order = np.argsort(values, kind="stable")[:pool]
    P = points[order]
    chosen = [0]
    near = np.sum((P - P[0]) ** 2, axis=1) < radius**2
    while len(chosen) < k:
        free = np.flatnonzero(~near)
        if free.size == 0:
            break
        j = int(free[0])
        chosen.append(j)
        near |= np.sum((P - P[j]) ** 2, axis=1) < radius**2
    return order[np.array(chosen)]


def local_search(
    problem: WaypointProblem,
    centers: np.ndarray,
    values: np.ndarray,
    rng: np.random.Generator,
    *,
    radius: float,
    rounds: int,
    n_samples: int,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Vectorised exact-``J`` local search from each row of ``centers`` (M, 2).

    Every round draws ``n_samples`` points uniformly in a disc around each incumbent, projects
    them onto the waypoint set and evaluates all ``M * n_samples`` of them in one ``J`` call; an
    incumbent moves to a strictly better point, and its disc halves after a round without
    improvement. Returns ``(points, values, n_evaluations)``.
    """
    C = np.array(centers, dtype=float).reshape(-1, 2)
    V = np.array(values, dtype=float).reshape(-1)
    m = C.shape[0]
    if m == 0:
        return C, V, 0
    rho = np.full(m, float(radius))
    rows = np.arange(m)
    for _ in range(rounds):
        u = rng.random((m, n_samples, 2))
        rad = rho[:, None] * np.sqrt(u[..., 0])
        ang = (2.0 * math.pi) * u[..., 1]
        P = C[:, None, :] + rad[..., None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        Q, J = _projected_cost(problem, P.reshape(-1, 2))
        J = J.reshape(m, n_samples)
        k = np.argmin(J, axis=1)
        best = J[rows, k]
        better = best < V
        C[better] = Q.reshape(m, n_samples, 2)[rows[better], k[better]]
        V[better] = best[better]
        rho = np.where(better, rho, 0.5 * rho)
    return C, V, m * n_samples * rounds


# ----------------------------------------------------------------------------- the reference
def _refine(problem: WaypointProblem, s: ReferenceSettings, pool_X: np.ndarray,
            pool_J: np.ndarray) -> tuple[list[Refinement], np.ndarray, np.ndarray, np.ndarray]:
    """IPOPT from the ``top_k`` best distinct candidates: ``(refinements, J at each refined
    point (inf if unusable), the usable points projected onto the waypoint set, their J)``."""
    starts = pool_X[_distinct(pool_X, pool_J, s.top_k, s.distinct_radius)]
    active = screen(problem)  # once: it keys the structure and fills the parameters
    refiner = get_refiner(problem, s.ipopt, active)
    refinements = refiner.refine(problem, starts, refiner.parameters(problem, active))
    ok = np.array([r.x is not None for r in refinements])
    refined_values = np.full(len(refinements), np.inf)
    IX, IJ = np.empty((0, 2)), np.empty(0)
    if ok.any():
        IX, _ = project(problem, np.array([r.x for r in refinements if r.x is not None]))
        IJ = _cost(problem, IX)
        refined_values[ok] = IJ
    return refinements, refined_values, IX, IJ


def _best(points: list[np.ndarray], values: list[np.ndarray], sources: list[str],
          default: np.ndarray) -> tuple[float, np.ndarray, str]:
    """``(value, point, source)`` of the lowest value over the stages (first one on ties)."""
    best_val, best_x, best_src = math.inf, default, "samples"
    for P, V, src in zip(points, values, sources, strict=True):
        if V.size:
            j = int(np.argmin(V))
            if V[j] < best_val:
                best_val, best_x, best_src = float(V[j]), P[j], src
    return best_val, best_x, best_src


def reference_optimum(
    problem: WaypointProblem,
    *,
    settings: ReferenceSettings | None = None,
    rng: int | np.random.Generator | None = None,
    candidates: Any = None,
) -> ReferenceResult:
    """The reference optimum ``J*`` of one MPC problem (eq. NMPC-B), see the module docstring.

    Parameters
    ----------
    problem : WaypointProblem
        The problem; its ``cost`` is the ``J`` every value is measured with.
    settings : ReferenceSettings, optional
    rng : int, Generator or None
        Randomness of the uniform samples and of the local search.
    candidates : array_like (c, 2), optional
        Extra waypoints (e.g. percentile solutions) included in the final minimum; they do not
        steer the search, so ``search_value`` does not depend on them.

    Returns
    -------
    ReferenceResult
    """
    if not isinstance(problem, WaypointProblem):
        raise TypeError(f"problem must be a WaypointProblem, got {type(problem).__name__}")
    s = settings if settings is not None else ReferenceSettings()
    if not isinstance(s, ReferenceSettings):
        raise TypeError(f"settings must be ReferenceSettings, got {type(s).__name__}")
    g = as_generator(rng)

    U = problem.space.sample(s.n_samples, g)
    JU = _checked(problem, U)
    R = _rim(problem, s.rim_points)
    JR = _checked(problem, R) if R.shape[0] else np.empty(0)
    points = [U, R]
    values = [JU, JR]
    sources = ["samples", "rim"]
    best_sample = float(JU.min())
    n_eval = U.shape[0] + R.shape[0]
    refinements: list[Refinement] = []
    refined_values = np.empty(0)

    pool_X = np.concatenate([U, R])
    pool_J = np.concatenate([JU, JR])
    if pool_J.min() > 0.0:  # J = 0 is the exact minimum (S >= 0): nothing to refine
        if s.top_k:
            refinements, refined_values, IX, IJ = _refine(problem, s, pool_X, pool_J)
            if IX.shape[0]:
                n_eval += IX.shape[0]
                points.append(IX)
                values.append(IJ)
                sources.append("ipopt")
                pool_X = np.concatenate([pool_X, IX])
                pool_J = np.concatenate([pool_J, IJ])
        idx = _distinct(pool_X, pool_J, s.local_candidates, s.distinct_radius)
        if idx.size and pool_J.min() > 0.0:
            LX, LJ, n = local_search(problem, pool_X[idx], pool_J[idx], g,
                                     radius=s.local_radius, rounds=s.local_rounds,
                                     n_samples=s.local_samples)
            n_eval += n
            points.append(LX)
            values.append(LJ)
            sources.append("local")

    best_val, best_x, best_src = _best(points, values, sources, U[0])
    search_value = best_val
    if candidates is not None:
        CX = np.asarray(candidates, dtype=float).reshape(-1, 2)
        if CX.shape[0]:
            CJ = _cost(problem, CX)
            n_eval += CX.shape[0]
            j = int(np.argmin(CJ))
            if CJ[j] < best_val:
                best_val, best_x, best_src = float(CJ[j]), project(problem, CX[j:j + 1])[0][0], \
                    "candidates"
    if not math.isfinite(best_val):
        raise ValueError("reference_optimum: no finite cost was found (NaN or inf costs)")
    return ReferenceResult(
        value=best_val,
        x=np.array(best_x, dtype=float),
        source=best_src,
        best_sample_value=best_sample,
        search_value=search_value,
        refinements=tuple(refinements),
        refined_values=refined_values,
        n_evaluations=int(n_eval),
    )


def dense_check(
    problem: WaypointProblem,
    reference: float,
    *,
    n_points: int = 200_000,
    rng: int | np.random.Generator | None = None,
    chunk: int = 50_000,
) -> DenseCheck:
    """Best ``J`` of ``n_points`` uniform waypoints, compared with ``reference``.

    Exact and cheap: ``J(w) < reference`` needs ``w`` feasible with ``S(w) < reference``, so the
    rollout is evaluated only at points whose ``S`` is below ``reference`` (all of them when the
    reference is the infeasible cost).
    """
    n = check_positive_int("n_points", n_points)
    c = check_positive_int("chunk", chunk)
    ref = float(reference)
    if not math.isfinite(ref):
        raise ValueError(f"reference must be finite, got {reference!r}")
    g = as_generator(rng)
    best = math.inf
    done = 0
    while done < n:
        m = min(c, n - done)
        X = problem.space.sample(m, g)
        S = problem.field(X)
        mask = S < ref
        if mask.any():
            best = min(best, float(_checked(problem, X[mask]).min()))
        done += m
    return DenseCheck(n_points=n, best_value=best, beaten_by=max(0.0, ref - best))
