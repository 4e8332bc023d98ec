"""An independent strong reference for a control-sequence step problem (Theorem 3's ``J*``).

:func:`constrained_reference` is a finite-difference, constrained multistart through the same
rollout the controller uses: ``n_samples`` uniform samples of the box; from the ``starts`` best
distinct ones (feasible first), SciPy's SLSQP on the raw cost with every per-step constraint
value ``h(traj, Z) >= 0`` as an inequality and the box as bounds, gradients and Jacobians by
forward differences (one batched rollout of ``dz + 1`` decisions per gradient). Unlike the
package's default family reference it sees the constraints (not their penalty), so it can slide
along the obstacle's boundary. Its value is the lowest *augmented* cost of every decision it
evaluated, so it is a cost some feasible decision attains (or ``infeasible_cost``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from nmpc_gap.calibration.references import ReferenceResult

__all__ = ["ConstrainedReference", "ReferenceTracker", "constrained_reference"]


class ReferenceTracker:
    """Raw cost and per-step constraints of a step problem, keeping the best feasible point."""

    def __init__(self, problem: Any, cost: Any = None, constraints: Any = None) -> None:
        self.problem = problem
        m = problem.model  # the controller's own callables unless given
        self.cost = cost if cost is not None else (lambda tr, Z: m.cost(problem.params, tr, Z))
        self.constraints = (list(constraints) if constraints is not None else
                            [lambda tr, Z, h=h: h(problem.params, tr, Z) for h in m.constraints])
        self.value, self.x, self.n = float(problem.infeasible_cost), None, 0
        self._key: bytes | None = None
        self._out: tuple[np.ndarray, np.ndarray] | None = None

    def evaluate(self, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(raw cost (n,), constraint values (n, m))`` of decisions ``Z`` (n, dz)."""
        traj = self.problem.rollout(Z)
        raw = np.asarray(self.cost(traj, Z), dtype=float)
        cons = [np.asarray(h(traj, Z), dtype=float).reshape(Z.shape[0], -1)
                for h in self.constraints]
        G = np.concatenate(cons, axis=1) if cons else np.zeros((Z.shape[0], 0))
        self.n += Z.shape[0]
        feasible = (G >= 0.0).all(axis=1)
        if feasible.any():
            j = int(np.argmin(np.where(feasible, raw, np.inf)))
            if raw[j] < self.value:
                self.value, self.x = float(raw[j]), np.array(Z[j])
        return raw, G

    def at(self, z: np.ndarray, step: np.ndarray) -> tuple[float, np.ndarray, np.ndarray,
                                                              np.ndarray]:
        """Cost, constraints and their forward-difference gradients at ``z`` (cached)."""
        key = z.tobytes()
        if key != self._key:
            P = np.vstack([z[None, :], z + np.diag(step)])
            raw, G = self.evaluate(P)
            self._key, self._out = key, (raw, G)
        raw, G = self._out  # type: ignore[misc]
        return (float(raw[0]), (raw[1:] - raw[0]) / step, G[0],
                ((G[1:] - G[0]) / step[:, None]).T)


@dataclass(frozen=True)
class _Settings:
    n_samples: int = 2000
    starts: int = 4
    max_iter: int = 60
    step: float = 1e-6


def constrained_reference(problem: Any, rng: np.random.Generator, *, n_samples: int = 2000,
                          starts: int = 4, max_iter: int = 60, step: float = 1e-6,
                          cost: Any = None, constraints: Any = None) -> ReferenceResult:
    """The reference optimum of a control-sequence ``problem`` over a Box (module docstring).

    ``problem`` needs ``rollout(Z)``, ``space`` (a Box) and ``infeasible_cost``; ``cost(traj,
    Z)`` and ``constraints`` (each ``h(traj, Z)``) default to the controller's own (a
    :class:`~nmpc_gap.mpc.problem.StepProblem`'s, with its ``params``)."""
    s = _Settings(n_samples, starts, max_iter, step)
    space = problem.space
    low, high = np.asarray(space.low, dtype=float), np.asarray(space.high, dtype=float)
    h = s.step * (high - low)
    best = ReferenceTracker(problem, cost, constraints)
    U = np.asarray(space.sample(s.n_samples, rng), dtype=float)
    raw, G = best.evaluate(U)
    sample_value = best.value
    viol = np.minimum(G, 0.0).sum(axis=1) if G.size else np.zeros(len(U))
    order = np.lexsort((raw, -viol))  # feasible (no violation) first, then by cost
    chosen: list[int] = []
    for i in order[:256]:
        if len(chosen) == s.starts:
            break
        if all(np.linalg.norm((U[i] - U[j]) / (high - low)) >= 1e-3 for j in chosen):
            chosen.append(int(i))
    statuses = []
    for i in chosen:
        def fun(z: np.ndarray) -> tuple[float, np.ndarray]:
            step = np.where(z + h <= high, h, -h)
            f, g, _, _ = best.at(z, step)
            return f, g

        def cons(z: np.ndarray) -> np.ndarray:
            return best.at(z, np.where(z + h <= high, h, -h))[2]

        def cons_jac(z: np.ndarray) -> np.ndarray:
            return best.at(z, np.where(z + h <= high, h, -h))[3]

        res = minimize(fun, U[i], jac=True, method="SLSQP",
                       bounds=list(zip(low, high, strict=True)),
                       constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                       options={"maxiter": s.max_iter, "ftol": 1e-9})
        best.evaluate(np.clip(res.x, low, high)[None, :])  # the end point, checked feasible
        statuses.append(int(res.status))
    value = best.value
    if not math.isfinite(value):
        value = float(problem.infeasible_cost)
    source = "slsqp" if value < sample_value else "samples"
    return ReferenceResult(value=value, x=best.x, source=source,
                           figures={"best_sample": sample_value, "n_evaluations": best.n,
                                    "slsqp_status": statuses})


@dataclass(frozen=True)
class ConstrainedReference:
    """:func:`constrained_reference` as a reference object of the reference protocol
    (:class:`~nmpc_gap.calibration.references.Reference`: ``optimum(problem, rng) ->
    ReferenceResult``), for ``calibrate(..., reference=...)``."""

    n_samples: int = 2000
    starts: int = 4
    max_iter: int = 60
    step: float = 1e-6

    def optimum(self, problem: Any, rng: np.random.Generator) -> ReferenceResult:
        return constrained_reference(problem, rng, n_samples=self.n_samples, starts=self.starts,
                                     max_iter=self.max_iter, step=self.step)
