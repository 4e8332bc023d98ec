"""An independent, stronger check of the reference ``J*`` and the gate on its result (Theorem 3).

Theorem 3's bound is only as good as the reference: a reference that stops short of the
optimum understates every gap. :func:`strong_check` searches again, on a random subset of the
environments, with a method that shares neither the starts nor the solver of
:func:`~nmpc_gap.calibration.structured_reference.default_reference`, and with power in 16+
dimensions (uniform sampling has none there):

* a problem with structure (``structure(Z)``, ``bounds()``): a larger multistart from other
  starts: of ``n_samples`` uniform samples (a fresh stream), the ``n_starts`` best distinct by
  the merit ``f + merit_weight * violation``, the best of each of ``n_clusters`` k-means
  clusters of the predicted trajectories, and ``n_random`` uniform random points (not
  samples); each start optionally first through a quadratic-penalty continuation
  ``f(z) + mu * sum(min(0, g(z) - margin)^2)``, ``mu`` in ``penalties``, by L-BFGS-B (a
  different solver, which crosses infeasible regions smoothly; off by default, it costs
  about 20x more), then SLSQP on ``g >= margin``, both with central differences (one
  vectorised ``structure`` call of ``2 dz + 1`` points per gradient and Jacobian); every end
  re-scored by the problem's own ``cost``;
* a bare problem (``.cost``/``.space``): the sampling + polish search of
  :mod:`.family_reference` with a larger budget (``fallback``).

The value returned is always the problem's own ``cost`` at a point, so the caller may put it
into the gap (``min`` over the references, :func:`corrected_reference`). :func:`is_beaten`
says whether the check beat a reference by more than the tolerance ``abs_tol + rel_tol *
|J*|``, in the family's cost units (the issue uses 1 mm, ``abs_tol = 1e-3`` for costs in m).
:func:`check_gate` refuses a certificate whose share of beaten checks may exceed the target:
its one-sided Clopper-Pearson upper limit at ``confidence`` is above ``target_share``.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

from nmpc_gap.calibration.family_reference import (
    BestSoFar,
    FamilyReferenceSettings,
    distinct_starts,
    family_reference,
)
from nmpc_gap.calibration.structured_reference import (
    StructureEvaluator,
    cluster_starts,
    has_structure,
    slsqp_from,
)
from nmpc_gap.certify._validation import (
    as_generator,
    check_nonnegative_float,
    check_positive_float,
    check_positive_int,
    check_probability,
)
from nmpc_gap.certify.binomial import clopper_pearson_upper

__all__ = ["StrongCheckSettings", "GateResult", "strong_check", "is_beaten",
           "corrected_reference", "check_gate", "minimum_checks", "STRONG_METHOD"]

STRONG_METHOD = "large-multistart-slsqp"


@dataclass(frozen=True)
class StrongCheckSettings:
    """How :func:`strong_check` searches and what counts as beating the reference."""

    n_samples: int = 20_000
    n_starts: int = 16
    """Best distinct samples by merit."""
    n_clusters: int = 16
    """Best sample of each k-means cluster of the predicted trajectories."""
    n_random: int = 16
    """Uniform random starting points (drawn apart from the samples)."""
    merit_weight: float = 20.0
    penalties: tuple[float, ...] = ()
    """Penalty weights ``mu`` of the L-BFGS-B continuation before SLSQP (empty: none)."""
    max_iter: int = 100
    fd_step: float = 1e-6
    """Central-difference step, relative to the box's widths."""
    feasibility_margin: float = 1e-6
    """The penalty pushes ``g >= margin`` so the ends are feasible (constraint units)."""
    distinct_radius: float = 1e-3
    abs_tol: float = 1e-3
    """Beaten by more than ``abs_tol + rel_tol * |J*|`` (cost units; 1 mm for costs in m)."""
    rel_tol: float = 0.0
    ftol: float = 1e-10
    fraction: float = 0.1
    """Share of the environments checked (the caller draws the subset)."""
    fallback: FamilyReferenceSettings = field(default_factory=lambda: FamilyReferenceSettings(
        n_samples=20_000, top_k=20, max_iter=200, local_rounds=40))
    """The search of a problem without structure."""

    def __post_init__(self) -> None:
        check_positive_int("n_samples", self.n_samples)
        check_positive_int("n_starts", self.n_starts)
        check_positive_int("n_random", self.n_random, minimum=0)
        check_positive_int("n_clusters", self.n_clusters, minimum=0)
        check_positive_int("max_iter", self.max_iter)
        for key in ("merit_weight", "fd_step", "distinct_radius"):
            check_positive_float(key, getattr(self, key))
        for key in ("feasibility_margin", "abs_tol", "rel_tol"):
            check_nonnegative_float(key, getattr(self, key))
        check_probability("fraction", self.fraction)
        if any(not (math.isfinite(p) and p > 0) for p in self.penalties):
            raise ValueError(f"penalties must be positive finite weights, got {self.penalties!r}")
        object.__setattr__(self, "penalties", tuple(float(p) for p in self.penalties))

    def tolerance(self, reference_value: float) -> float:
        return self.abs_tol + self.rel_tol * abs(float(reference_value))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["penalties"] = list(self.penalties)
        d["fallback"] = self.fallback.to_dict()
        return {"kind": "strong-check", **d}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StrongCheckSettings:
        d = {k: v for k, v in data.items() if k != "kind"}
        if "penalties" in d:
            d["penalties"] = tuple(d["penalties"])
        if "fallback" in d:
            d["fallback"] = FamilyReferenceSettings.from_dict(d["fallback"])
        return cls(**d)


def _penalised(problem: Any, h: np.ndarray, margin: float, ev: StructureEvaluator):
    """``fun(z, mu) -> (value, gradient)`` of the penalty function, one call per gradient."""

    def fun(z: np.ndarray, mu: float) -> tuple[float, np.ndarray]:
        d = z.size
        E = np.eye(d) * h
        f, G = ev(np.vstack([z[None, :], z + E, z - E]))
        P = f + mu * (np.minimum(0.0, G - margin) ** 2).sum(axis=1)
        return float(P[0]), (P[1:d + 1] - P[d + 1:]) / (2 * h)

    return fun


def strong_check(problem: Any, reference_value: float, rng: Any,
                 settings: StrongCheckSettings | None = None
                 ) -> tuple[float, np.ndarray | None, dict[str, Any]]:
    """``(best value, x, figures)``: the lowest ``problem.cost`` this independent search found
    (module docstring); ``figures`` has the method, starts, evaluations, time, solver statuses,
    and ``beaten_by = max(0, reference_value - best)`` and ``beaten`` (:func:`is_beaten`)."""
    s = StrongCheckSettings() if settings is None else settings
    g = as_generator(rng)
    t0 = time.perf_counter()
    if not has_structure(problem):
        ref = family_reference(problem, s.fallback, g)
        value, x = ref.value, ref.x
        figures: dict[str, Any] = {"method": "sampling+polish (larger budget)",
                                   "starts": len(ref.polish_success),
                                   "evaluations": ref.n_evaluations,
                                   "statuses": {"success": int(sum(ref.polish_success))}}
    else:
        value, x, figures = _penalty_multistart(problem, g, s)
    figures["time"] = time.perf_counter() - t0
    figures["reference"] = float(reference_value)
    figures["best"] = value
    figures["beaten_by"] = max(0.0, float(reference_value) - value)
    figures["beaten"] = is_beaten(reference_value, value, s)
    return value, x, figures


def _penalty_multistart(problem: Any, g: np.random.Generator, s: StrongCheckSettings
                        ) -> tuple[float, np.ndarray | None, dict[str, Any]]:
    low, high = problem.bounds()
    width = high - low
    best = BestSoFar(problem)
    U = np.asarray(problem.space.sample(s.n_samples, g), dtype=float)
    best.cost(U)
    ev = StructureEvaluator(problem, low, high, s)
    f, G = ev(U)
    merit = f + s.merit_weight * np.maximum(0.0, -G).sum(axis=1)
    idx = distinct_starts(U, merit, s.n_starts, s.distinct_radius, width)
    idx += [i for i in cluster_starts(problem, U, merit, s.n_clusters, g) if i not in idx]
    starts = np.vstack([U[idx], low + width * g.random((s.n_random, U.shape[1]))])
    fun = _penalised(problem, s.fd_step * width, s.feasibility_margin, ev)
    statuses: dict[str, int] = {}
    bounds = list(zip(low, high, strict=True))
    ends = []
    for z0 in starts:
        z = z0.copy()
        for mu in s.penalties:
            with threadpool_limits(limits=1, user_api="blas"):
                res = minimize(fun, z, args=(mu,), jac=True, method="L-BFGS-B", bounds=bounds,
                               options={"maxiter": s.max_iter})
            z = np.clip(res.x, low, high)
        res = slsqp_from(ev, z, low, high, G.shape[1], s)
        statuses[str(res.message)] = statuses.get(str(res.message), 0) + 1
        ends.append(np.clip(res.x, low, high))
    best.cost(np.array(ends))  # the problem's own cost of every end, one call
    figures = {"method": STRONG_METHOD + ("" if not s.penalties else "+penalty-lbfgsb"),
               "starts": len(starts), "evaluations": ev.n + best.n, "statuses": statuses}
    return best.value, best.x, figures


def is_beaten(reference_value: float, check_value: float,
              settings: StrongCheckSettings | None = None, *, abs_tol: float | None = None,
              rel_tol: float | None = None) -> bool:
    """Whether ``check_value < reference_value - (abs_tol + rel_tol * |reference_value|)``
    (tolerances from ``settings`` unless given)."""
    s = StrongCheckSettings() if settings is None else settings
    a = s.abs_tol if abs_tol is None else check_nonnegative_float("abs_tol", abs_tol)
    r = s.rel_tol if rel_tol is None else check_nonnegative_float("rel_tol", rel_tol)
    return float(check_value) < float(reference_value) - (a + r * abs(float(reference_value)))


def corrected_reference(reference_value: float, *check_values: float) -> float:
    """The reference the gap must use: the lowest of every value found (the check corrects)."""
    return min([float(reference_value), *map(float, check_values)])


def minimum_checks(target_share: float, confidence: float) -> int:
    """The fewest checks with none beaten whose upper limit is at most ``target_share``:
    ``ceil(log(1 - confidence) / log(1 - target_share))``."""
    t = check_probability("target_share", target_share, low_open=True, high_open=True)
    c = check_probability("confidence", confidence, low_open=True, high_open=True)
    return math.ceil(math.log1p(-c) / math.log1p(-t))


@dataclass(frozen=True)
class GateResult:
    """The gate's verdict on a certificate's strong check."""

    refused: bool
    share: float | None
    """Beaten share ``n_beaten / n_checked`` (None without checks)."""
    upper_limit: float
    """One-sided Clopper-Pearson upper limit of the beaten share at ``confidence``."""
    message: str
    n_checked: int = 0
    n_beaten: int = 0
    target_share: float = 0.0
    confidence: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def check_gate(n_checked: int, n_beaten: int, target_share: float, confidence: float
               ) -> GateResult:
    """Refuse unless the beaten share's Clopper-Pearson upper limit at ``confidence`` is at
    most ``target_share`` (no checks: refused); the message names the share and the remedy."""
    n = check_positive_int("n_checked", n_checked, minimum=0)
    k = check_positive_int("n_beaten", n_beaten, minimum=0)
    if k > n:
        raise ValueError(f"n_beaten must be <= n_checked, got {k} of {n}")
    t = check_probability("target_share", target_share, low_open=True, high_open=True)
    c = check_probability("confidence", confidence, low_open=True, high_open=True)
    need = minimum_checks(t, c)
    if n == 0:
        return GateResult(True, None, 1.0, "refused: the reference was not checked (0 strong "
                          f"checks); check at least {need} environments", 0, 0, t, c)
    upper = float(clopper_pearson_upper(k, n, c))
    share = k / n
    head = (f"the strong check beat the reference in {k} of {n} checked environments "
            f"(share {share:.3f}, {100 * c:g} % upper limit {upper:.3f}, target {t:g})")
    if upper <= t:
        return GateResult(False, share, upper, f"accepted: {head}", n, k, t, c)
    if k == 0 or share <= t:
        remedy = (f"too few checks to show the share is at most {t:g}: check more "
                  f"environments (at least {need} with none beaten)")
    else:
        remedy = ("the reference stops short of the optimum: give a stronger reference "
                  "(--reference, or a family's own reference) or a stronger budget, and "
                  "recalibrate")
    return GateResult(True, share, upper, f"refused: {head}; {remedy}", n, k, t, c)

