"""One MPC step as a vectorised optimisation problem (eq. NMPC-B for any model).

:class:`StepModel` holds the user's callables, bound once per controller; :class:`StepProblem`
is the step at state ``x`` with that step's ``params``: its :attr:`~StepProblem.space` and its
augmented cost

    ``J(Z) = cost(traj(Z), Z)`` if every constraint ``h(traj(Z), Z) >= 0``, else
    ``infeasible_cost``,

where ``traj(Z)`` is the rollout ``x_0 .. x_H`` of :func:`~nmpc_gap.mpc.rollouts.rollout`. So
``percentile_minimize(problem.cost, problem.space, N_p)`` is the step (Theorem 1 applies to it
as to any cost). Non-finite values of the cost raise (the core's ``check_costs``), and so do
NaN constraint values; a NaN state from the dynamics reaches one of the two.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nmpc_gap.certify._validation import check_costs
from nmpc_gap.certify.spaces import Space
from nmpc_gap.mpc.callables import UserFunction, check_output, is_output
from nmpc_gap.mpc.rollouts import rollout_bound, sequence_nu, whole_rollout_bound

__all__ = ["StepModel", "StepProblem"]


class StepModel:
    """The callables and settings shared by every step of one controller (validated once)."""

    __slots__ = ("dynamics", "cost", "constraints", "policy", "space", "space_fn", "tie_break",
                 "horizon", "infeasible_cost", "nx", "nu", "nan_policy", "takes_params",
                 "whole")

    def __init__(
        self,
        dynamics: Any,
        cost: Any,
        space: Any,
        *,
        horizon: int,
        constraints: Any = (),
        policy: Any = None,
        tie_break: Any = None,
        infeasible_cost: float = 100.0,
        nx: int | None = None,
        nu: int | None = None,
        nan_policy: str = "raise",
        rollout: Any = None,
    ) -> None:
        if (dynamics is None) == (rollout is None):
            raise TypeError("give exactly one of dynamics(X, U) (one model step) and "
                            "rollout(x0, Z) (the whole horizon, e.g. MujocoRollout)")
        if rollout is not None and policy is not None:
            raise TypeError("rollout(x0, Z) reads Z as the control sequence; it takes no policy")
        self.whole = None if rollout is None else UserFunction("rollout", rollout)
        self.dynamics = None if dynamics is None else UserFunction("dynamics", dynamics)
        self.cost = UserFunction("cost", cost)
        if callable(constraints):
            constraints = (constraints,)
        try:
            items = list(constraints)
        except TypeError:
            raise TypeError("constraints must be a sequence of callables h(traj, Z), got "
                            f"{type(constraints).__name__}") from None
        self.constraints = tuple(UserFunction(f"constraints[{i}]", h) for i, h in enumerate(items))
        self.policy = None if policy is None else UserFunction("policy", policy)
        self.tie_break = None if tie_break is None else UserFunction("tie_break", tie_break)
        self.horizon, self.infeasible_cost, self.nan_policy = horizon, infeasible_cost, nan_policy
        self.nx, self.nu = nx, nu
        if isinstance(space, Space):
            self.space, self.space_fn = space, None
            self.check_space(space)
        elif callable(space):
            self.space, self.space_fn = None, UserFunction("space", space)
        else:
            raise TypeError(f"space must be a Space (e.g. Box) or a callable space(x) -> Space, "
                            f"got {type(space).__name__}")
        fns = (self.dynamics, self.whole, self.cost, self.policy, self.tie_break, self.space_fn,
               *self.constraints)
        self.takes_params = any(f is not None and f.takes_params for f in fns)
        """Whether any callable takes ``params`` (else passing params is a mistake)."""

    def check_space(self, space: Any) -> Space:
        """``space`` if it is a decision space fitting the policy; else an error."""
        if not (hasattr(space, "sample") and hasattr(space, "dim")):
            raise TypeError(f"space(x) must return a Space (e.g. Box), got {type(space).__name__}")
        if self.policy is None:
            nu = sequence_nu(space.dim, self.horizon, self.nu)
            if self.nu is None and self.space_fn is None:
                self.nu = nu
        return space

    def state(self, x: Any) -> np.ndarray:
        """``x`` as a finite float state of shape (nx,) (a copy); else an error naming ``x``."""
        if (type(x) is np.ndarray and x.dtype == np.float64 and x.ndim == 1
                and (self.nx is None or x.shape[0] == self.nx)
                and math.isfinite(np.add.reduce(x))):
            return x.copy()  # the hot path: a finite sum proves every entry finite
        try:
            arr = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"x must be a real state vector, got {type(x).__name__}") from None
        if arr.ndim != 1 or (self.nx is not None and arr.shape[0] != self.nx):
            want = "(nx,)" if self.nx is None else f"({self.nx},)"
            raise ValueError(f"x must be a state of shape {want}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"x must be finite, got {arr.tolist()}")
        return arr.copy() if arr is x else arr


class StepProblem:
    """The step at state ``x``: :attr:`space` and the augmented :meth:`cost` (eq. NMPC-B).

    Attributes
    ----------
    x : ndarray (nx,)
        The state ``x_0`` every rollout starts from.
    params : any
        The step's data, passed to the callables that take ``params``.
    space : Space
        The decision space of ``Z`` at this step.
    horizon : int
    infeasible_cost : float
    """

    __slots__ = ("model", "x", "params", "space", "horizon", "infeasible_cost", "_last")

    def __init__(self, model: StepModel, x: np.ndarray, params: Any = None) -> None:
        self.model = model
        self.x = x
        self.params = params
        self.horizon = model.horizon
        self.infeasible_cost = model.infeasible_cost
        if model.space_fn is None:
            self.space = model.space
        else:
            self.space = model.check_space(model.space_fn(params, x))
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def _decisions(self, Z: Any) -> np.ndarray:
        if type(Z) is np.ndarray and Z.ndim == 2:
            return Z
        arr = np.asarray(Z, dtype=float)
        if arr.ndim != 2:
            raise ValueError(f"Z must be decisions of shape (n, dz), got shape {arr.shape}")
        return arr

    def rollout(self, Z: Any) -> np.ndarray:
        """Trajectories ``x_0 .. x_H`` of decisions ``Z`` (n, dz), ``(n, horizon + 1, nx)``."""
        m = self.model
        if m.whole is not None:
            return whole_rollout_bound(m.whole, self.x, self._decisions(Z), self.horizon,
                                       self.params)
        return rollout_bound(m.dynamics, m.policy, self.x, self._decisions(Z), self.horizon,
                             self.params, m.nu)

    def trajectory(self, z: Any) -> np.ndarray:
        """The predicted trajectory of one decision ``z`` (dz,), ``(horizon + 1, nx)``."""
        return self.rollout(np.asarray(z, dtype=float)[None, :])[0]

    def evaluate(self, Z: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(cost, margin)`` of decisions ``Z``: the user's cost and the smallest constraint
        value of each rollout (``+inf`` without constraints), both ``(n,)``."""
        Z = self._decisions(Z)
        n = Z.shape[0]
        traj = self.rollout(Z)
        m = self.model
        raw = self._user_cost(traj, Z)
        margin = np.full(n, np.inf) if not m.constraints else None
        for h in m.constraints:
            v = self._constraint(h, traj, Z)
            margin = v if margin is None else np.minimum(margin, v)
        return raw, margin

    def _user_cost(self, traj: np.ndarray, Z: np.ndarray) -> np.ndarray:
        """The user's cost of the rollouts ``traj`` of ``Z``, checked: shape ``(n,)``, and
        non-finite values as ``nan_policy`` says."""
        m, n = self.model, Z.shape[0]
        raw = m.cost(self.params, traj, Z)
        if not is_output(raw, (n,)):
            raw = check_output(raw, (n,), m.cost.name,
                               f" for traj of shape {traj.shape} and Z of shape {Z.shape}")
        return check_costs(raw, n, nan_policy=m.nan_policy, name=m.cost.name)

    def _constraint(self, h: UserFunction, traj: np.ndarray, Z: np.ndarray) -> np.ndarray:
        n, H = Z.shape[0], self.horizon
        v = h(self.params, traj, Z)
        shape = getattr(v, "shape", None)
        if shape == (n, H):
            v = check_output(v, (n, H), h.name).min(axis=1)
        else:
            v = check_output(v, (n,), h.name, expected=f"({n},) or ({n}, {H}) (one per step)")
        if math.isnan(np.add.reduce(v)) and np.isnan(v).any():
            raise ValueError(f"{h.name} returned {int(np.isnan(v).sum())} NaN value(s) for {n} "
                             "samples (a NaN state from dynamics propagates here)")
        return v

    # --------------------------------------------- structure (for constrained references)
    def structure(self, Z: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(objective, constraint_values)`` of decisions ``Z`` (n, dz) from one rollout: the
        user's cost ``(n,)`` without the flat infeasibility penalty, and every constraint value
        ``(n, m)`` (a per-step constraint gives ``horizon`` columns, a per-rollout one 1, in the
        order of ``constraints``; ``m = 0`` without constraints). ``>= 0`` is feasible, and the
        row minimum is :meth:`margin`. Non-finite values raise as in :meth:`cost`."""
        Z = self._decisions(Z)
        n = Z.shape[0]
        traj = self.rollout(Z)
        raw = self._user_cost(traj, Z)
        cols = [self._constraint_columns(h, traj, Z) for h in self.model.constraints]
        G = np.concatenate(cols, axis=1) if cols else np.empty((n, 0))
        return raw, G

    def objective(self, Z: Any) -> np.ndarray:
        """The user's cost of decisions ``Z`` (n,), feasible or not (no flat penalty)."""
        return self.structure(Z)[0]

    def constraint_values(self, Z: Any) -> np.ndarray:
        """Every constraint value of decisions ``Z``, ``(n, m)``, ``>= 0`` feasible (see
        :meth:`structure`); ``constraint_values(Z).min(axis=1)`` is :meth:`margin`."""
        return self.structure(Z)[1]

    def bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(low, high)`` of the decision space if it is a box (has ``low``/``high``), else
        None."""
        low, high = getattr(self.space, "low", None), getattr(self.space, "high", None)
        if low is None or high is None:
            return None
        return np.array(low, dtype=float), np.array(high, dtype=float)

    def _constraint_columns(self, h: UserFunction, traj: np.ndarray, Z: np.ndarray
                            ) -> np.ndarray:
        n, H = Z.shape[0], self.horizon
        v = h(self.params, traj, Z)
        if getattr(v, "shape", None) == (n, H):
            v = check_output(v, (n, H), h.name)
        else:
            v = check_output(v, (n,), h.name, expected=f"({n},) or ({n}, {H}) (one per step)")
            v = v[:, None]
        if np.isnan(v).any():
            raise ValueError(f"{h.name} returned {int(np.isnan(v).sum())} NaN value(s) for {n} "
                             "samples (a NaN state from dynamics propagates here)")
        return np.asarray(v, dtype=float)

    def cost(self, Z: Any) -> np.ndarray:
        """Augmented cost ``J(Z)`` (n,): the cost where every constraint is >= 0, else
        ``infeasible_cost`` (eq. NMPC-B)."""
        Z = self._decisions(Z)
        raw, margin = self.evaluate(Z)
        self._last = (Z, margin)
        if not self.model.constraints:
            return raw
        return np.where(margin >= 0.0, raw, self.infeasible_cost)

    def margin(self, Z: Any) -> np.ndarray:
        """Smallest constraint value of each decision's rollout, ``(n,)`` (>= 0: feasible).

        Free for the decisions of the last :meth:`cost` call (kept), one rollout otherwise.
        """
        last = self._last
        if last is not None and last[0] is Z:
            return last[1]
        return self.evaluate(Z)[1]

    def feasible(self, Z: Any) -> np.ndarray:
        """``(n,)`` bool: every constraint ``>= 0`` along the rollout of each decision."""
        return self.margin(Z) >= 0.0

    @property
    def tie_break(self) -> Any:
        """Score among exactly tied costs for ``percentile_minimize`` (None: the first)."""
        return None if self.model.tie_break is None else self._tie_break

    def _tie_break(self, Z: np.ndarray) -> np.ndarray:
        return self.model.tie_break(self.params, Z)

    def control(self, z: Any) -> np.ndarray:
        """The first control ``u_0`` of decision ``z`` (dz,) at ``x``, ``(nu,)``."""
        z = np.asarray(z, dtype=float)
        m = self.model
        if m.policy is None:
            nu = sequence_nu(z.shape[0], self.horizon, m.nu)
            return z[:nu].copy()
        nu = m.nu if m.nu is not None else "nu"
        u = m.policy(self.params, self.x[None, :], z[None, :], 0)
        shape = getattr(u, "shape", ())
        if nu == "nu" and len(shape) == 2 and shape[0] == 1:
            nu = shape[1]
        return check_output(u, (1, nu), m.policy.name, " for 1 state at step 0")[0].copy()
