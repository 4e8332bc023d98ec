"""Reference optimum ``J*`` of one MPC problem (paper Section IV-C) and its quality check.

The paper measures the optimality gap of a percentile solution against "gradient descent on the
best out of 2000 uniformly chosen samples". An underestimated ``J*`` (a reference that is too
high) makes every gap, hence the certificate of Theorem 3, optimistic, so
:func:`reference_optimum` goes beyond that single start. On the augmented cost ``J`` of
:class:`nmpc_gap.arena.waypoint.WaypointProblem` (the numpy function the controller itself
minimises) it

1. draws ``n_samples`` (2000) uniform samples of the waypoint set ``Annulus(p, r_min, r_max) ∩ W``
   (the paper's reference starts here; ``best_sample_value`` records their best);
2. adds a polar grid of ``rim_points`` waypoints on the outer rim ``||w - p|| = r_max`` (clipped to
   ``W``), where the minimum of the shortest-path cost ``S`` over a disc lies unless a goal or a
   constraint is inside it;
3. runs a vectorised exact-``J`` local search ("zoom") from the best ``local_candidates``
   distinct samples and rim points (at least ``distinct_radius`` apart): each round samples
   ``local_samples`` points in a disc around every incumbent, projects them onto the waypoint
   set and keeps strict improvements; a disc halves after a round without improvement, so the
   search resolves the kinks of the piecewise-bilinear ``S`` (where IPOPT cycles) and the
   boundary of the feasible set;
4. polishes the local-search results with ``polish_rounds`` more rounds from the radius
   ``polish_radius`` (1 mm), down to ~1e-9 m where a disc keeps halving;
5. refines with IPOPT, on the smooth NLP of :mod:`nmpc_gap.calibration.nlp` (one cached
   parametric ``nlpsol`` per structure and process), only the candidates that can still win:
   the (up to ``top_k``) best distinct polished points whose disc is still at least
   ``refine_radius`` wide, i.e. that were still descending; a disc that collapsed marks a local
   minimum the exact search has resolved to about its width. IPOPT's points are projected onto
   the waypoint set and re-scored with ``J``; they and the descending candidates then get
   ``follow_rounds`` zoom rounds whose discs also double after an improvement, which follows a
   slow descent along a constraint boundary (where a shrinking disc crawls). Without local
   search (``local_candidates = 0``) IPOPT starts from the ``top_k`` best distinct samples and
   rim points, as the paper's reference does;
6. reports ``value`` = the minimum of ``J`` over every point evaluated (and over optional extra
   candidates, e.g. the percentile solutions, so that a gap ``J(s*) - value`` is never negative).

Searching with the exact ``J`` first and refining only the candidates that can still win gives
the same or a lower ``J*`` than refining the best raw samples with IPOPT first (the order of
nmpc-gap <= 0.1.0), at about a third of the cost: an IPOPT run costs a fixed ~0.6 ms plus
~0.1 ms per iteration, far more than a zoom round over every candidate. Measured side by side
on the same validation environments (seed 0): lower in 16 % of them (by up to 34 um), higher
by more than 1e-9 in one of 9 000 (by 1.8e-8 m, a kink IPOPT's smooth model found first).

If a point with ``J = 0`` is found (a goal cell is reachable inside the annulus) the search stops:
``S >= 0``, so 0 is the exact minimum.

:func:`dense_check` evaluates ``J`` on ``n_points`` (200 000) fresh uniform samples and reports
by how much, if at all, the best of them beats a reference value. It evaluates ``S`` everywhere
and the rollout only where ``S`` is below the reference (``J < value`` needs a feasible point with
``S < value``), so it is exact and cheap.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from nmpc_gap.arena.waypoint import WaypointProblem
from nmpc_gap.calibration.nlp import IpoptSettings, Refinement, get_refiner, screen
from nmpc_gap.certify._validation import as_generator, check_positive_float, check_positive_int

__all__ = [
    "ArenaSearchResult",
    "ReferenceSettings",
    "DenseCheck",
    "reference_optimum",
    "dense_check",
    "project",
    "local_search",
    "W_INSET",
]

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
    """Most IPOPT refinements per problem, from the best distinct polished local-search results
    that are still descending (see ``refine_radius``; without local search: from the best
    distinct samples and rim points); 0 = none."""

    polish_rounds: int = 20
    """Zoom rounds of the polish of the local-search results and of the IPOPT points (0 = none;
    no polish without local search)."""

    polish_radius: float = 1e-3
    """Initial radius (m) of the polish discs."""

    refine_radius: float = 1e-6
    """IPOPT refines only polished candidates whose disc is still at least this wide (m), i.e.
    still descending; a disc that collapsed below it marks a local minimum resolved by the
    exact search (with local search; without it IPOPT starts from the best samples)."""

    follow_rounds: int = 48
    """Rounds of the last zoom, from the candidates still descending and IPOPT's points, whose
    discs double (up to 16 times ``polish_radius``) after an improvement and halve after a
    round without one: it follows a slow descent along a constraint boundary (0 = none)."""

    ipopt: IpoptSettings = field(default_factory=IpoptSettings)
    """IPOPT options of the refinement."""

    def __post_init__(self) -> None:
        check_positive_int("n_samples", self.n_samples)
        for name in ("rim_points", "local_candidates", "top_k", "polish_rounds",
                     "follow_rounds"):
            check_positive_int(name, getattr(self, name), minimum=0)
        check_positive_int("local_rounds", self.local_rounds)
        check_positive_int("local_samples", self.local_samples)
        for name in ("distinct_radius", "local_radius", "polish_radius", "refine_radius"):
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
class ArenaSearchResult:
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
def _disc_inside(problem: WaypointProblem) -> bool:
    """The disc ``||w - p|| <= r_max`` lies inside ``W`` shrunk by :data:`W_INSET` (with 1e-9 m
    to spare), so the clip of :func:`project` moves no point."""
    sp = problem.space
    if sp.bounds is None:
        return True
    lo, hi = sp.bounds
    r = sp.r_max + 1e-9
    c = sp.center
    return bool(c[0] - r >= lo[0] + W_INSET and c[1] - r >= lo[1] + W_INSET
                and c[0] + r <= hi[0] - W_INSET and c[1] + r <= hi[1] - W_INSET)


def project(problem: WaypointProblem, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project ``points`` (n, 2) onto the waypoint set; return ``(projected, inside)``.

    Radial clamp to ``[r_min, r_max]`` around the robot, then a clip to ``W`` shrunk by
    :data:`W_INSET` (1e-6 m); a clipped point can fall inside ``r_min`` near a corner of ``W``,
    which ``inside`` (``space.contains``) reports. ``space.contains`` is asked only about the
    points the clip moved (and points at the centre or not finite): a point only clamped
    radially lies in the annulus and in ``W`` by construction (to rounding, far inside
    ``contains``' tolerance).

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
    good = r > 0.0
    good &= r < math.inf
    rr = np.maximum(r, sp.r_min)
    np.minimum(rr, sp.r_max, out=rr)
    if good.all():
        rr /= r
        d *= rr[:, None]
    else:  # a point at the centre stays there (scale 1)
        d *= np.divide(rr, r, out=np.ones_like(r), where=r > 0)[:, None]
    d += sp.center
    Q = d
    ask = ~good
    if sp.bounds is not None and not _disc_inside(problem):
        C = np.clip(Q, sp.bounds[0] + W_INSET, sp.bounds[1] - W_INSET)
        ask |= np.any(C != Q, axis=1)
        Q = C
    inside = np.ones(Q.shape[0], dtype=bool)
    if ask.any():
        inside[ask] = sp.contains(Q[ask])
    return Q, inside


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
    if inside.all():
        return Q, _checked(problem, Q)
    J = np.full(Q.shape[0], np.inf)
    if inside.any():
        J[inside] = _checked(problem, Q[inside])
    return Q, J


def _cost(problem: WaypointProblem, points: np.ndarray) -> np.ndarray:
    """``J`` at projected points; points outside the waypoint set get ``inf``."""
    return _projected_cost(problem, points)[1]


@functools.lru_cache(maxsize=8)
def _unit_circle(n: int) -> np.ndarray:
    """``n`` points of the unit circle at angles ``2 pi k / n`` (read-only, cached)."""
    t = (2.0 * math.pi / n) * np.arange(n)
    out = np.column_stack([np.cos(t), np.sin(t)])
    out.setflags(write=False)
    return out


def _rim(problem: WaypointProblem, n: int) -> np.ndarray:
    if n == 0:
        return np.empty((0, 2))
    sp = problem.space
    P = sp.center + sp.r_max * _unit_circle(n)
    Q, inside = project(problem, P)
    return Q[inside]


def _distinct(points: np.ndarray, values: np.ndarray, k: int, radius: float,
              pool: int = 256) -> np.ndarray:
    """Indices of up to ``k`` best points pairwise >= ``radius`` apart (greedy by value; among
    equal values the first index)."""
    if k == 0 or points.shape[0] == 0:
        return np.empty(0, dtype=np.intp)
    if values.size > pool and not np.isnan(values).any():
        # the ``pool`` best in stable order, without sorting them all
        kth = np.partition(values, pool - 1)[pool - 1]
        cand = np.flatnonzero(values <= kth)
        order = cand[np.argsort(values[cand], kind="stable")][:pool]
    else:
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
    C, V, _, n = _zoom(problem, centers, values, rng, radius, rounds, n_samples)
    return C, V, n


def _zoom(problem: WaypointProblem, centers: np.ndarray, values: np.ndarray,
          rng: np.random.Generator, radius: float | np.ndarray, rounds: int, n_samples: int,
          grow: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """:func:`local_search` (a disc also grows by ``grow`` after an improvement, up to 16 times
    its start), returning each incumbent's final disc radius too."""
    C = np.array(centers, dtype=float).reshape(-1, 2)
    V = np.array(values, dtype=float).reshape(-1)
    m = C.shape[0]
    rho = np.array(np.broadcast_to(np.asarray(radius, dtype=float), (m,)))
    cap = 16.0 * rho  # a growing disc stays within 16 times its start
    if m == 0:
        return C, V, rho, 0
    rows = np.arange(m)
    P = np.empty((m, n_samples, 2))
    for _ in range(rounds):
        u = rng.random((m, n_samples, 2))
        rad = np.sqrt(u[..., 0])
        rad *= rho[:, None]
        ang = u[..., 1] * (2.0 * math.pi)
        for j, trig in ((0, np.cos), (1, np.sin)):  # P = C + rad (cos, sin)(ang)
            t = trig(ang)
            t *= rad
            np.add(t, C[:, None, j], out=P[..., j])
        Q, J = _projected_cost(problem, P.reshape(-1, 2))
        J = J.reshape(m, n_samples)
        k = np.argmin(J, axis=1)
        best = J[rows, k]
        better = best < V
        if better.any():
            C[better] = Q.reshape(m, n_samples, 2)[rows[better], k[better]]
            V[better] = best[better]
        rho = np.where(better, np.minimum(grow * rho, cap) if grow != 1.0 else rho, 0.5 * rho)
    return C, V, rho, m * n_samples * rounds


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


class _Stages:
    """The points and ``J`` values of every stage of one search, in order."""

    def __init__(self) -> None:
        self.points: list[np.ndarray] = []
        self.values: list[np.ndarray] = []
        self.sources: list[str] = []
        self.n_eval = 0

    def add(self, X: np.ndarray, J: np.ndarray, source: str, n_eval: int | None = None) -> None:
        self.points.append(X)
        self.values.append(J)
        self.sources.append(source)
        self.n_eval += X.shape[0] if n_eval is None else n_eval

    @property
    def minimum(self) -> float:
        return min((float(V.min()) for V in self.values if V.size), default=math.inf)


def _search(problem: WaypointProblem, s: ReferenceSettings, g: np.random.Generator,
            st: _Stages, pool_X: np.ndarray, pool_J: np.ndarray
            ) -> tuple[list[Refinement], np.ndarray]:
    """Stages 3-5 of the module docstring; ``(refinements, their J values)``."""
    idx = _distinct(pool_X, pool_J, s.local_candidates, s.distinct_radius)
    if idx.size == 0:  # no local search: IPOPT from the best distinct samples and rim points
        if not s.top_k:
            return [], np.empty(0)
        refinements, refined_values, IX, IJ = _refine(problem, s, pool_X, pool_J)
        st.add(IX, IJ, "ipopt")
        return refinements, refined_values
    LX, LJ, n = local_search(problem, pool_X[idx], pool_J[idx], g, radius=s.local_radius,
                             rounds=s.local_rounds, n_samples=s.local_samples)
    st.add(LX, LJ, "local", n)
    rho = np.full(LX.shape[0], math.inf)  # without a polish every candidate may be refined
    if s.polish_rounds and st.minimum > 0.0:
        LX, LJ, rho, n = _zoom(problem, LX, LJ, g, s.polish_radius, s.polish_rounds,
                               s.local_samples)
        st.add(LX, LJ, "local", n)
    descending = rho >= s.refine_radius
    if not (descending.any() and st.minimum > 0.0):
        return [], np.empty(0)
    refinements: list[Refinement] = []
    refined_values = np.empty(0)
    if s.top_k:
        refinements, refined_values, IX, IJ = _refine(problem, s, LX[descending],
                                                      LJ[descending])
        st.add(IX, IJ, "ipopt")
        LX, LJ = np.concatenate([LX[descending], IX]), np.concatenate([LJ[descending], IJ])
    else:
        LX, LJ = LX[descending], LJ[descending]
    if s.follow_rounds and st.minimum > 0.0:  # follow the descent: discs grow on success
        LX, LJ, _, n = _zoom(problem, LX, LJ, g, s.polish_radius, s.follow_rounds,
                             s.local_samples, grow=2.0)
        st.add(LX, LJ, "local", n)
    return refinements, refined_values


def reference_optimum(
    problem: WaypointProblem,
    *,
    settings: ReferenceSettings | None = None,
    rng: int | np.random.Generator | None = None,
    candidates: Any = None,
) -> ArenaSearchResult:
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
    ArenaSearchResult
    """
    if not isinstance(problem, WaypointProblem):
        raise TypeError(f"problem must be a WaypointProblem, got {type(problem).__name__}")
    s = settings if settings is not None else ReferenceSettings()
    if not isinstance(s, ReferenceSettings):
        raise TypeError(f"settings must be ReferenceSettings, got {type(s).__name__}")
    g = as_generator(rng)

    st = _Stages()
    U = problem.space.sample(s.n_samples, g)
    JU = _checked(problem, U)
    st.add(U, JU, "samples")
    R = _rim(problem, s.rim_points)
    st.add(R, _checked(problem, R) if R.shape[0] else np.empty(0), "rim")
    best_sample = float(JU.min())
    refinements: list[Refinement] = []
    refined_values = np.empty(0)
    if st.minimum > 0.0:  # J = 0 is the exact minimum (S >= 0): nothing to refine
        refinements, refined_values = _search(problem, s, g, st, np.concatenate(st.points),
                                              np.concatenate(st.values))

    best_val, best_x, best_src = _best(st.points, st.values, st.sources, U[0])
    search_value = best_val
    n_eval = st.n_eval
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
    return ArenaSearchResult(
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

