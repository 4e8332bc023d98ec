"""The default reference optimum ``J*`` of a family problem (Theorem 3), constrained when it can.

A problem with structure (a :class:`~nmpc_gap.mpc.problem.StepProblem`: ``structure(Z)`` gives
the raw objective and every per-step constraint value, ``bounds()`` the decision box) is solved
as the smooth constrained problem ``min f(z) s.t. g(z) >= 0, low <= z <= high`` instead of the
flat-penalty augmented cost (eq. NMPC-B), which a gradient method cannot see across:

1. ``n_samples`` uniform samples, scored by objective and constraints in one call;
2. diverse starts: the best distinct feasible samples, the best infeasible ones by the merit
   ``f + merit_weight * sum(max(0, -g))`` (they may lie across a narrow passage), the best
   sample of each k-means cluster of the predicted trajectories (one per region / homotopy
   class, :func:`scipy.cluster.vq.kmeans2`) and a few random feasible samples;
3. :func:`scipy.optimize.minimize` with SLSQP from each start on ``g(z) >= feasibility_margin``
   with central-difference Jacobians: the ``2 dz`` perturbed points of objective and
   constraints in ONE vectorised ``structure`` call per point (cached, so the gradient and
   the constraints' Jacobian share it, as the value and the constraints share one call);
4. each end, clipped to the box, is re-scored by the problem's own ``cost`` (a point that is
   not feasible is pulled back along the segment to its start, one vectorised call), and the
   best few get the shrinking-box local search of :mod:`.family_reference`;
5. ``value`` = the lowest ``problem.cost`` of a feasible point found (samples included).

A problem without structure (a bare ``.cost``/``.space``) gets
:func:`~nmpc_gap.calibration.family_reference.family_reference` (sampling + polish); the
result's ``source`` and ``figures["method"]`` say which was used.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.cluster.vq import kmeans2
from scipy.optimize import minimize
from threadpoolctl import threadpool_limits

from nmpc_gap.calibration.family_reference import (
    BestSoFar,
    FamilyReferenceSettings,
    checked_cost,
    distinct_starts,
    family_reference,
    local_zoom,
)
from nmpc_gap.calibration.references import ReferenceResult
from nmpc_gap.certify._validation import (
    as_generator,
    check_nonnegative_float,
    check_positive_float,
    check_positive_int,
)

__all__ = ["StructuredReferenceSettings", "default_reference",
           "has_structure", "STRUCTURED_METHOD", "SAMPLING_METHOD"]

STRUCTURED_METHOD = "constrained-multistart-slsqp"
SAMPLING_METHOD = "sampling+polish"


@dataclass(frozen=True)
class StructuredReferenceSettings:
    """How :func:`default_reference` searches."""

    n_samples: int = 4000
    """Uniform samples (scored by objective and constraints)."""
    n_best: int = 8
    """Starts: best distinct feasible samples."""
    n_merit: int = 6
    """Starts: best infeasible samples by the merit ``f + merit_weight * violation``."""
    n_clusters: int = 10
    """Starts: best sample (by merit) of each k-means cluster of predicted trajectories."""
    n_random: int = 6
    """Starts: random feasible samples."""
    merit_weight: float = 10.0
    """Cost units per unit of summed constraint violation, for choosing starts."""
    max_iter: int = 100
    """SLSQP iterations per start."""
    ftol: float = 1e-10
    """SLSQP's ``ftol``."""
    fd_step: float = 1e-6
    """Central-difference step, relative to the box's widths."""
    feasibility_margin: float = 1e-7
    """SLSQP solves ``g >= feasibility_margin`` so its ends are feasible (constraint units)."""
    distinct_radius: float = 1e-3
    """Starts are at least this far apart, in coordinates scaled to the box's widths."""
    local_top: int = 3
    """Best ends given the shrinking-box local search (0 = none)."""
    local_rounds: int = 10
    local_samples: int = 32
    local_radius: float = 0.005
    fallback: FamilyReferenceSettings = field(default_factory=FamilyReferenceSettings)
    """Settings of the sampling + polish default for problems without structure."""

    def __post_init__(self) -> None:
        check_positive_int("n_samples", self.n_samples)
        for key in ("n_best", "n_merit", "n_clusters", "n_random", "local_top",
                    "local_rounds"):
            check_positive_int(key, getattr(self, key), minimum=0)
        check_positive_int("max_iter", self.max_iter)
        check_positive_int("local_samples", self.local_samples)
        for key in ("merit_weight", "ftol", "fd_step", "distinct_radius", "local_radius"):
            check_positive_float(key, getattr(self, key))
        check_nonnegative_float("feasibility_margin", self.feasibility_margin)
        if not isinstance(self.fallback, FamilyReferenceSettings):
            raise TypeError(f"fallback must be FamilyReferenceSettings, got "
                            f"{type(self.fallback).__name__}")

    @property
    def n_starts(self) -> int:
        return self.n_best + self.n_merit + self.n_clusters + self.n_random

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["fallback"] = self.fallback.to_dict()
        return {"kind": "structured", **d}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StructuredReferenceSettings:
        d = {k: v for k, v in data.items() if k != "kind"}
        if "fallback" in d:
            d["fallback"] = FamilyReferenceSettings.from_dict(d["fallback"])
        return cls(**d)


def has_structure(problem: Any) -> bool:
    """Whether ``problem`` exposes ``structure(Z)`` and a box ``bounds()`` (a StepProblem)."""
    return callable(getattr(problem, "structure", None)) and callable(
        getattr(problem, "bounds", None)) and problem.bounds() is not None


class StructureEvaluator:
    """``structure(Z)`` with counts, and a cache of one central-difference batch per point."""

    def __init__(self, problem: Any, low: np.ndarray, high: np.ndarray, s: Any) -> None:
        self.problem, self.n, self.calls = problem, 0, 0
        self.h = s.fd_step * (high - low)
        self.margin = s.feasibility_margin
        self._key: bytes | None = None
        self._val: tuple[float, np.ndarray] | None = None
        self._gkey: bytes | None = None
        self._grad: tuple[np.ndarray, np.ndarray] | None = None

    def __call__(self, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        f, G = self.problem.structure(Z)
        self.n += Z.shape[0]
        self.calls += 1
        return np.asarray(f, dtype=float), np.asarray(G, dtype=float)

    def value(self, z: np.ndarray) -> tuple[float, np.ndarray]:
        """``(f, g - feasibility_margin)`` at ``z`` (cached: SLSQP asks for both)."""
        key = z.tobytes()
        if key != self._key:
            f, G = self(z[None, :])
            self._key, self._val = key, (float(f[0]), G[0] - self.margin)
        assert self._val is not None
        return self._val

    def gradient(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(grad f, Jacobian of g)`` at ``z``: central differences from ONE call on the
        ``2 dz`` perturbed points (cached)."""
        key = z.tobytes()
        if key != self._gkey:
            d = z.size
            E = np.eye(d) * self.h
            f, G = self(np.vstack([z + E, z - E]))
            df = (f[:d] - f[d:]) / (2 * self.h)
            dG = ((G[:d] - G[d:]) / (2 * self.h)[:, None]).T
            self._gkey, self._grad = key, (df, dG)
        assert self._grad is not None
        return self._grad


def _violation(G: np.ndarray) -> np.ndarray:
    return np.maximum(0.0, -G).sum(axis=1) if G.shape[1] else np.zeros(G.shape[0])


def cluster_starts(problem: Any, U: np.ndarray, merit: np.ndarray, k: int,
                    rng: np.random.Generator) -> list[int]:
    """The best-merit sample of each of ``k`` k-means clusters of the predicted trajectories
    of the better half of the samples (scaled per coordinate)."""
    if k == 0:
        return []
    pool = np.argsort(merit, kind="stable")[: max(4 * k, U.shape[0] // 2)]
    rollout = getattr(problem, "rollout", None)
    P = np.asarray(rollout(U[pool]), dtype=float).reshape(len(pool), -1) if callable(
        rollout) else U[pool]
    sd = P.std(axis=0)
    P = (P - P.mean(axis=0)) / np.where(sd > 0, sd, 1.0)
    seed = int(rng.integers(2**31))
    _, labels = kmeans2(P, min(k, len(pool)), minit="++", seed=seed)
    out = []
    for c in np.unique(labels):
        members = pool[labels == c]
        out.append(int(members[np.argmin(merit[members])]))
    return out


def _starts(problem: Any, U: np.ndarray, f: np.ndarray, G: np.ndarray, width: np.ndarray,
            rng: np.random.Generator, s: StructuredReferenceSettings
            ) -> tuple[list[int], dict[str, int]]:
    feasible = G.min(axis=1) >= 0.0 if G.shape[1] else np.ones(len(f), dtype=bool)
    merit = f + s.merit_weight * _violation(G)
    feas_idx = np.flatnonzero(feasible)
    chosen: list[int] = []
    kinds: dict[str, int] = {}

    def add(kind: str, candidates: list[int]) -> None:
        P = U / width
        for i in candidates:
            if all(np.linalg.norm(P[i] - P[j]) >= s.distinct_radius for j in chosen):
                chosen.append(int(i))
                kinds[kind] = kinds.get(kind, 0) + 1

    if feas_idx.size:
        best = distinct_starts(U[feas_idx], f[feas_idx], s.n_best, s.distinct_radius, width)
        add("best", [int(feas_idx[i]) for i in best])
    infeas = np.flatnonzero(~feasible)
    if infeas.size and s.n_merit:
        order = infeas[np.argsort(merit[infeas], kind="stable")]
        add("merit", [int(i) for i in order[: 4 * s.n_merit]][: s.n_merit])
    add("cluster", cluster_starts(problem, U, merit, s.n_clusters, rng))
    if feas_idx.size and s.n_random:
        add("random", [int(i) for i in rng.choice(feas_idx, min(s.n_random, feas_idx.size),
                                                   replace=False)])
    return chosen, kinds


def slsqp_from(ev: StructureEvaluator, z0: np.ndarray, low: np.ndarray, high: np.ndarray, m: int,
           s: StructuredReferenceSettings) -> Any:
    cons = [] if m == 0 else [{"type": "ineq", "fun": lambda z: ev.value(z)[1],
                               "jac": lambda z: ev.gradient(z)[1]}]
    with threadpool_limits(limits=1, user_api="blas"):
        return minimize(lambda z: ev.value(z)[0], z0, jac=lambda z: ev.gradient(z)[0],
                        method="SLSQP",
                        bounds=list(zip(low, high, strict=True)), constraints=cons,
                        options={"maxiter": s.max_iter, "ftol": s.ftol})


def _confirmed(best: BestSoFar, problem: Any, x: np.ndarray, z0: np.ndarray,
               start_feasible: bool) -> tuple[float, bool]:
    """``(problem.cost, repaired)`` of end ``x``; an infeasible end is pulled back toward a
    feasible start (the feasible point of 16 on the segment closest to ``x``)."""
    J = float(best.cost(x[None, :])[0])
    margin = problem.margin(x[None, :])[0]
    if margin >= 0.0 or not start_feasible:
        return J, False
    t = np.linspace(0.0, 1.0, 17)[1:]
    P = x[None, :] + t[:, None] * (z0 - x)[None, :]
    best.cost(P)  # recorded in best if lower (the problem's cost is the ground truth)
    return J, True


def default_reference(problem: Any, rng: Any = None, *,
                      settings: StructuredReferenceSettings | None = None) -> ReferenceResult:
    """The reference optimum of ``problem`` (module docstring): constrained multistart SLSQP if
    the problem has structure, else sampling + polish."""
    s = StructuredReferenceSettings() if settings is None else settings
    g = as_generator(rng)
    t0 = time.perf_counter()
    if not has_structure(problem):
        ref = family_reference(problem, s.fallback, g)
        return ReferenceResult(ref.value, ref.x, f"{SAMPLING_METHOD}:{ref.source}", {
            "method": SAMPLING_METHOD, "starts": len(ref.polish_success),
            "evaluations": ref.n_evaluations, "time": time.perf_counter() - t0,
            "statuses": {"success": int(sum(ref.polish_success)),
                         "other": len(ref.polish_success) - int(sum(ref.polish_success))},
            "best_sample": ref.best_sample_value})
    low, high = problem.bounds()
    width = high - low
    ev = StructureEvaluator(problem, low, high, s)
    best = BestSoFar(problem)
    U = np.asarray(problem.space.sample(s.n_samples, g), dtype=float)
    f, G = ev(U)
    feasible = G.min(axis=1) >= 0.0 if G.shape[1] else np.ones(len(f), dtype=bool)
    if feasible.any():  # confirm the best feasible sample with the problem's own cost
        i = int(np.flatnonzero(feasible)[np.argmin(f[feasible])])
        best.cost(U[i:i + 1])
    best_sample = best.value
    starts, kinds = _starts(problem, U, f, G, width, g, s)
    statuses: dict[str, int] = {}
    ends: list[tuple[float, np.ndarray]] = []
    repaired = 0
    for i in starts:
        res = slsqp_from(ev, U[i].copy(), low, high, G.shape[1], s)
        statuses[str(res.message)] = statuses.get(str(res.message), 0) + 1
        x = np.clip(res.x, low, high)
        J, rep = _confirmed(best, problem, x, U[i], bool(feasible[i]))
        repaired += rep
        if not rep and J < getattr(problem, "infeasible_cost", math.inf):
            ends.append((J, x))
    slsqp_value = best.value
    if ends and s.local_top and s.local_rounds:
        ends.sort(key=lambda e: e[0])
        C = np.array([x for _, x in ends[: s.local_top]])
        local_zoom(best, C, problem.space, low, high, g,
              FamilyReferenceSettings(local_rounds=s.local_rounds,
                                      local_samples=s.local_samples,
                                      local_radius=s.local_radius))
    if best.x is None:  # nothing feasible: the lowest cost of the samples (all infeasible)
        J = checked_cost(problem, U[:1])
        best.value, best.x = float(J[0]), U[0].copy()
    source = ("samples" if best.value >= best_sample else
              "slsqp" if best.value >= slsqp_value else "slsqp+local")
    figures = {
        "method": STRUCTURED_METHOD, "starts": len(starts), "start_kinds": kinds,
        "evaluations": ev.n + best.n, "structure_calls": ev.calls,
        "time": time.perf_counter() - t0, "statuses": statuses, "repaired": repaired,
        "best_sample": best_sample if math.isfinite(best_sample) else None,
        "feasible_samples": int(feasible.sum()), "n_constraints": int(G.shape[1]),
    }
    return ReferenceResult(best.value, best.x, f"{STRUCTURED_METHOD}:{source}", figures)
