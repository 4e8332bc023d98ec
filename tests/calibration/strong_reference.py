"""An independent strong reference for the tests (issue 24's procedure), written apart from
:mod:`nmpc_gap.calibration.structured_reference`: 20 000 uniform samples, then SLSQP on the
explicit per-step constraint margins (computed here from ``problem.rollout`` and the model's
constraint callables, not through ``StepProblem.structure``) with forward-difference Jacobians,
from ``n_starts`` starts (the best feasible samples and the least-violating ones), each end
re-scored with the problem's own ``cost`` so the value is that of a feasible point.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

__all__ = ["strong_optimum"]


def _objective_and_margins(problem, Z):
    traj = problem.rollout(Z)
    m = problem.model
    f = np.asarray(m.cost(problem.params, traj, Z), dtype=float)
    cols = []
    for h in m.constraints:
        v = np.asarray(h(problem.params, traj, Z), dtype=float)
        cols.append(v.reshape(Z.shape[0], -1))
    G = np.hstack(cols) if cols else np.zeros((Z.shape[0], 0))
    return f, G


def strong_optimum(problem, rng, *, n_samples=20_000, n_starts=12, max_iter=200):
    """``(value, x)``: the lowest ``problem.cost`` over the samples and the SLSQP ends."""
    low, high = (np.asarray(problem.space.low, float), np.asarray(problem.space.high, float))
    U = problem.space.sample(n_samples, rng)
    J = problem.cost(U)
    value, x = float(J.min()), U[int(np.argmin(J))]
    f, G = _objective_and_margins(problem, U)
    viol = np.maximum(0.0, -G).sum(axis=1)
    feas = np.flatnonzero(viol == 0.0)
    starts = list(feas[np.argsort(f[feas])][: n_starts // 2 + 1])
    infeas = np.flatnonzero(viol > 0.0)
    starts += list(infeas[np.argsort(f[infeas] + 20.0 * viol[infeas])][: n_starts - len(starts)])
    h = 1e-7 * (high - low)
    cache = {}

    def at(z):
        k = z.tobytes()
        if k not in cache:
            cache.clear()
            P = np.vstack([z, z + np.diag(h)])
            fz, Gz = _objective_and_margins(problem, P)
            cache[k] = (fz[0], (fz[1:] - fz[0]) / h, Gz[0] - 1e-8,
                        ((Gz[1:] - Gz[0]) / h[:, None]).T)
        return cache[k]

    cons = [{"type": "ineq", "fun": lambda z: at(z)[2], "jac": lambda z: at(z)[3]}]
    for i in starts:
        res = minimize(lambda z: at(z)[0], U[i], jac=lambda z: at(z)[1], method="SLSQP",
                       bounds=list(zip(low, high, strict=True)), constraints=cons,
                       options={"maxiter": max_iter, "ftol": 1e-12})
        z = np.clip(res.x, low, high)
        Jz = float(problem.cost(z[None])[0])  # the problem's own cost: feasible or 100
        if Jz < value:
            value, x = Jz, z
    return value, x
