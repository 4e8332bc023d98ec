"""The default reference optimum of a family's problem, with no model but its cost (Theorem 3).

For a problem with ``.cost(Z) -> (n,)`` and ``.space`` (:mod:`nmpc_gap.mpc.family`),
:func:`family_reference`

1. evaluates ``n_samples`` (2000) uniform samples of the space (``best_sample_value``);
2. polishes the ``top_k`` (5) best distinct samples with :func:`scipy.optimize.minimize`: on a
   :class:`~nmpc_gap.Box`, L-BFGS-B within its bounds on forward differences of the cost
   (one vectorised cost call per gradient); on another continuous space (no ``size``),
   Nelder-Mead with points outside the space scored ``inf``, so the best iterate stays inside;
   finite spaces (``Permutations``, ``Finite``) are not polished; then a vectorised local
   search from the polished points (:func:`local_zoom`: shrinking boxes, one cost call per round),
   which resolves kinks where L-BFGS-B stops;
3. reports ``value`` = the lowest cost of every point evaluated (samples and every polish
   iterate), so a gap ``J(s*) - min(value, J(s*))`` is never negative.

:class:`SampledReference` is this search as a :class:`~nmpc_gap.calibration.references.Reference`
(its quality check: the best of ``n_points`` fresh uniform samples against the reference), and
:class:`FamilyMethodReference` a family's own ``reference(problem, rng)`` as one.
:func:`~nmpc_gap.calibration.structured_reference.default_reference` (a constrained
multistart) is now the package's default; this search is ``FamilyReferenceSettings``'s
(``--reference sampled``) and the fallback for a problem without structure.

Every cost is checked (:func:`checked_cost`): a wrong shape or a non-finite value raises, and
the environment is then recorded as failed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import numpy as np
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

from nmpc_gap.calibration.references import ReferenceResult, uniform_dense_check
from nmpc_gap.certify._validation import check_positive_float, check_positive_int

__all__ = ["FamilyReferenceSettings", "FamilyReference", "SampledReference",
           "FamilyMethodReference", "checked_problem", "checked_cost", "family_reference",
           "BestSoFar", "distinct_starts", "local_zoom", "DEFAULT_METHOD"]

DEFAULT_METHOD = (
    "best of n_samples uniform samples; scipy.optimize.minimize from the top_k distinct samples "
    "(L-BFGS-B within a Box's bounds on forward differences, Nelder-Mead with outside points "
    "at inf on other continuous spaces, none on finite spaces), then a shrinking-box local search; "
    "value = min of the cost over "
    "every evaluated point and the percentile solution"
)


@dataclass(frozen=True)
class FamilyReferenceSettings:
    """How :func:`family_reference` searches (the default reference of a family)."""

    n_samples: int = 2000
    """Uniform samples of the space (the paper's 2000)."""

    top_k: int = 5
    """Polished starts, the best distinct samples (0 = no polish)."""

    max_iter: int = 100
    """Iterations of each polish."""

    distinct_radius: float = 1e-3
    """Starts are at least this far apart, in coordinates scaled to a Box's widths."""

    step: float = 1e-6
    """Finite-difference step of L-BFGS-B, relative to a Box's widths."""

    local_rounds: int = 20
    """Rounds of the vectorised local search after the polish (0 = none)."""

    local_samples: int = 32
    """Points drawn around each polished start per round."""

    local_radius: float = 0.02
    """Initial half-width of the local search, relative to a Box's widths (absolute else)."""

    def __post_init__(self) -> None:
        check_positive_int("n_samples", self.n_samples)
        check_positive_int("top_k", self.top_k, minimum=0)
        check_positive_int("max_iter", self.max_iter)
        check_positive_float("distinct_radius", self.distinct_radius)
        check_positive_float("step", self.step)
        check_positive_int("local_rounds", self.local_rounds, minimum=0)
        check_positive_int("local_samples", self.local_samples)
        check_positive_float("local_radius", self.local_radius)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "family", **asdict(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FamilyReferenceSettings:
        return cls(**{k: v for k, v in data.items() if k != "kind"})


@dataclass(frozen=True, eq=False)
class FamilyReference:
    """Outcome of :func:`family_reference` (fields as in the arena's ``ReferenceResult``)."""

    value: float
    x: np.ndarray | None
    source: str
    best_sample_value: float
    polish_success: list[bool] = field(default_factory=list)
    polish_iterations: list[int] = field(default_factory=list)
    polish_values: list[float] = field(default_factory=list)
    n_evaluations: int = 0

    @property
    def search_value(self) -> float:
        return self.value


def checked_problem(problem: Any) -> Any:
    """``problem`` if it has a callable ``cost`` and a ``space`` with ``sample``/``dim``."""
    if not callable(getattr(problem, "cost", None)):
        raise TypeError(f"family.sample must return a problem with a method cost(Z), got "
                        f"{type(problem).__name__}")
    space = getattr(problem, "space", None)
    if not (callable(getattr(space, "sample", None)) and hasattr(space, "dim")):
        raise TypeError(f"family.sample's problem must have a .space with sample() and dim "
                        f"(e.g. Box), got {type(space).__name__}")
    return problem


def checked_cost(problem: Any, Z: np.ndarray) -> np.ndarray:
    """``problem.cost(Z)`` as a finite float array of shape ``(n,)``; else a ValueError."""
    n = Z.shape[0]
    J = np.asarray(problem.cost(Z), dtype=float)
    if J.shape != (n,):
        raise ValueError(f"problem.cost returned shape {J.shape} for {n} decisions; expected "
                         f"({n},)")
    if not np.isfinite(J).all():
        raise ValueError(f"problem.cost returned {int((~np.isfinite(J)).sum())} non-finite "
                         f"value(s) for {n} decisions")
    return J


class BestSoFar:
    """The lowest cost over every point evaluated."""

    def __init__(self, problem: Any) -> None:
        self.problem, self.value, self.x, self.n = problem, math.inf, None, 0

    def cost(self, Z: np.ndarray) -> np.ndarray:
        J = checked_cost(self.problem, Z)
        self.n += Z.shape[0]
        j = int(np.argmin(J))
        if J[j] < self.value:
            self.value, self.x = float(J[j]), np.array(Z[j], dtype=float)
        return J


def _scale(space: Any) -> tuple[np.ndarray | None, np.ndarray | None]:
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    if low is None or high is None:
        return None, None
    return np.asarray(low, dtype=float), np.asarray(high, dtype=float)


def distinct_starts(U: np.ndarray, J: np.ndarray, k: int, radius: float, width: np.ndarray | None
              ) -> list[int]:
    """Indices of up to ``k`` best samples pairwise at least ``radius`` apart (scaled)."""
    P = U / width if width is not None else U
    chosen: list[int] = []
    for i in np.argsort(J, kind="stable")[:256]:
        if len(chosen) == k:
            break
        if all(np.linalg.norm(P[i] - P[j]) >= radius for j in chosen):
            chosen.append(int(i))
    return chosen


def _lbfgsb(best: BestSoFar, z0: np.ndarray, low: np.ndarray, high: np.ndarray,
            s: FamilyReferenceSettings) -> Any:
    h = s.step * (high - low)
    eye = np.eye(z0.size)

    def fun(z: np.ndarray) -> tuple[float, np.ndarray]:
        step = np.where(z + h <= high, h, -h)  # forward, backward at the upper bound
        J = best.cost(np.vstack([z[None, :], z + step * eye]))
        return float(J[0]), (J[1:] - J[0]) / step

    return minimize(fun, z0, jac=True, method="L-BFGS-B", bounds=list(zip(low, high,
                                                                          strict=True)),
                    options={"maxiter": s.max_iter})


def _nelder_mead(best: BestSoFar, z0: np.ndarray, space: Any, s: FamilyReferenceSettings) -> Any:
    def fun(z: np.ndarray) -> float:
        if not bool(np.asarray(space.contains(z[None, :])).reshape(-1)[0]):
            return math.inf
        return float(best.cost(z[None, :])[0])

    return minimize(fun, z0, method="Nelder-Mead", options={"maxiter": s.max_iter})


def local_zoom(best: BestSoFar, C: np.ndarray, space: Any, low: np.ndarray | None,
          high: np.ndarray | None, rng: np.random.Generator, s: FamilyReferenceSettings) -> None:
    """Vectorised local search from each row of ``C``: every round draws ``local_samples``
    points in a box around each incumbent (one cost call for all), an incumbent moves to a
    strictly better point and its box halves after a round without one. It resolves the kinks
    of a cost (``|.|``, a max) where L-BFGS-B stops."""
    m, d = C.shape
    V = checked_cost(best.problem, C)
    width = (high - low) if low is not None else np.ones(d)
    rho = np.full(m, s.local_radius)
    rows = np.arange(m)
    for _ in range(s.local_rounds):
        P = C[:, None, :] + (rho[:, None, None] * width) * rng.uniform(
            -1.0, 1.0, (m, s.local_samples, d))
        P = P.reshape(-1, d)
        if low is not None:
            np.clip(P, low, high, out=P)
            J = best.cost(P)
        else:
            J = np.full(P.shape[0], np.inf)
            inside = np.asarray(space.contains(P), dtype=bool)
            if inside.any():
                J[inside] = best.cost(P[inside])
        J = J.reshape(m, s.local_samples)
        k = np.argmin(J, axis=1)
        better = J[rows, k] < V
        C[better] = P.reshape(m, s.local_samples, d)[rows[better], k[better]]
        V[better] = J[rows[better], k[better]]
        rho = np.where(better, rho, 0.5 * rho)


def family_reference(problem: Any, settings: FamilyReferenceSettings,
                     rng: np.random.Generator) -> FamilyReference:
    """The reference optimum of ``problem`` (module docstring)."""
    s = settings
    space = problem.space
    best = BestSoFar(problem)
    U = np.asarray(space.sample(s.n_samples, rng), dtype=float)
    JU = best.cost(U)
    best_sample = float(JU.min())
    low, high = _scale(space)
    continuous = not hasattr(space, "size")
    out: dict[str, list[Any]] = {"success": [], "iterations": [], "values": []}
    if continuous and s.top_k:
        sample_best = best.value
        ends: list[np.ndarray] = []
        for i in distinct_starts(U, JU, s.top_k, s.distinct_radius,
                           None if low is None else high - low):
            with threadpool_limits(limits=1, user_api="blas"):
                res = (_lbfgsb(best, U[i], low, high, s) if low is not None
                       else _nelder_mead(best, U[i], space, s))
            out["success"].append(bool(res.success))
            out["iterations"].append(int(res.nit))
            out["values"].append(float(res.fun) if math.isfinite(res.fun) else best.value)
            ends.append(np.clip(res.x, low, high) if low is not None else res.x)
        if ends and s.local_rounds:
            local_zoom(best, np.array(ends, dtype=float), space, low, high, rng, s)
        source = "polish" if best.value < sample_best else "samples"
    else:
        source = "samples"
    return FamilyReference(value=best.value, x=best.x, source=source,
                           best_sample_value=best_sample, polish_success=out["success"],
                           polish_iterations=out["iterations"], polish_values=out["values"],
                           n_evaluations=best.n)


@dataclass(frozen=True)
class SampledReference:
    """:func:`family_reference` as a :class:`~nmpc_gap.calibration.references.Reference`: the
    default of a family problem with ``.cost``/``.space`` only."""

    settings: FamilyReferenceSettings = field(default_factory=FamilyReferenceSettings)

    method: ClassVar[str] = DEFAULT_METHOD
    label: ClassVar[str] = "scipy polish"
    refinement_key: ClassVar[str] = "polish_success"
    """The record field listing the refinement runs of an environment."""
    improvement_key: ClassVar[str] = "improved_by_more_than_threshold_fraction"

    def optimum(self, problem: Any, rng: np.random.Generator) -> ReferenceResult:
        r = family_reference(checked_problem(problem), self.settings, rng)
        return ReferenceResult(value=r.value, x=r.x, source=r.source, figures=_figures(r))

    def dense_check(self, problem: Any, value: float, *, n_points: int,
                    rng: np.random.Generator) -> tuple[float, np.ndarray | None]:
        """The best cost of ``n_points`` uniform samples of the space, and its decision."""
        return uniform_dense_check(problem, value, n_points=n_points, rng=rng)

    def to_dict(self) -> dict[str, Any]:
        return self.settings.to_dict()

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SampledReference:
        return cls(FamilyReferenceSettings.from_dict(data))

    def summarize(self, ok: Sequence[dict[str, Any]], k: int) -> dict[str, Any]:
        """The polish runs of the ``k``-th ``N_p`` over the records ``ok``."""
        success = [v for r in ok for v in r["polish_success"][k]]
        iters = [i for r in ok for i in r["polish_iterations"][k]]
        return {"polish": {
            "runs": len(success),
            "converged": int(sum(success)),
            "iterations_mean": float(np.mean(iters)) if iters else 0.0,
            "iterations_max": int(max(iters)) if iters else 0,
        }}


@dataclass(frozen=True)
class FamilyMethodReference(SampledReference):
    """A family's own ``reference(problem, rng) -> value`` as a reference (its value only: no
    decision, no polish; the dense check is the uniform one). ``settings`` are recorded as
    given, unused."""

    family: Any = field(default=None, compare=False, hash=False, repr=False)

    method: ClassVar[str] = "family.reference(problem, rng)"
    label: ClassVar[str] = "family.reference"

    def optimum(self, problem: Any, rng: np.random.Generator) -> ReferenceResult:
        value = self.family.reference(problem, rng)
        if isinstance(value, ReferenceResult):
            return value
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"family.reference returned a non-finite value {value!r}")
        return ReferenceResult(value=value, x=None, source="family", figures=_figures(
            FamilyReference(value=value, x=None, source="family", best_sample_value=value)))


def _figures(r: FamilyReference) -> dict[str, Any]:
    return {"best_sample": r.best_sample_value, "polish_success": r.polish_success,
            "polish_iterations": r.polish_iterations, "polish_values": r.polish_values,
            "n_evaluations": r.n_evaluations}
