"""The one generic vectorised rollout (constraints (a), (b), (d) of eq. NMPC-A for any model).

``x^0 = x_0`` for every sample and ``x^{j+1} = dynamics(x^j, policy(x^j, Z, j))`` for
``j = 0 .. horizon - 1``, all ``n`` samples at once: the only Python loop is over the horizon
steps. The default policy reads ``Z`` as the control sequence (MPPI-style):
``U_j = Z[:, j*nu:(j+1)*nu]`` with ``nu = dz / horizon``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from nmpc_gap.certify._validation import check_positive_int
from nmpc_gap.mpc.callables import UserFunction, check_output, is_output

__all__ = ["rollout", "rollout_bound", "whole_rollout_bound", "sequence_nu"]


def sequence_nu(dz: int, horizon: int, nu: int | None = None) -> int:
    """``nu = dz / horizon`` for the control-sequence policy; raise if it does not divide."""
    if dz % horizon or dz == 0:
        raise ValueError(
            f"with the default (control-sequence) policy the decision dimension must be "
            f"horizon * nu, got dimension {dz} for horizon {horizon}"
        )
    if nu is not None and dz != horizon * nu:
        raise ValueError(
            f"with the default (control-sequence) policy the decision dimension must be "
            f"horizon * nu = {horizon} * {nu} = {horizon * nu}, got {dz}"
        )
    return dz // horizon


def rollout_bound(
    dynamics: UserFunction,
    policy: UserFunction | None,
    x0: np.ndarray,
    Z: np.ndarray,
    horizon: int,
    params: Any = None,
    nu: int | None = None,
) -> np.ndarray:
    """:func:`rollout` of already bound callables and validated ``x0`` (nx,) and ``Z`` (n, dz).

    The hot path of :class:`~nmpc_gap.mpc.sampling.SamplingMPC`: every output's shape is
    checked (O(1)), nothing else is re-validated. The states passed to the callables and the
    returned trajectories are read-only views.
    """
    n, dz = Z.shape
    nx = x0.shape[0]
    # (H + 1, n, nx): each step's states are one contiguous block for the user's callables
    buf = np.empty((horizon + 1, n, nx))
    buf[0] = x0
    if policy is None:
        nu = sequence_nu(dz, horizon, nu)
    shape_x = (n, nx)
    for j in range(horizon):
        X = buf[j]
        X.setflags(write=False)  # an in-place update by a callable raises, never corrupts traj
        if policy is None:
            U = Z[:, j * nu : (j + 1) * nu]
        else:
            U = policy(params, X, Z, j)
            if nu is None:  # the first step's controls fix nu for the others
                shape = getattr(U, "shape", ())
                nu = shape[1] if len(shape) == 2 and shape[1] >= 1 else "nu"
            if not is_output(U, (n, nu)):
                U = check_output(U, (n, nu), policy.name, f" for {n} states at step {j}")
            nu = U.shape[1]
        try:
            out = dynamics(params, X, U)
        except ValueError as err:
            if "read-only" not in str(err):
                raise
            raise ValueError(f"{dynamics.name} wrote into its input X (read-only); return a new "
                             "array, e.g. X + dt * f(X, U)") from err
        if not is_output(out, shape_x):
            out = check_output(out, shape_x, dynamics.name,
                               f" for X of shape {shape_x} and U of shape {U.shape}")
        buf[j + 1] = out
    traj = buf.transpose(1, 0, 2)
    traj.setflags(write=False)
    return traj


def whole_rollout_bound(
    whole: UserFunction, x0: np.ndarray, Z: np.ndarray, horizon: int, params: Any = None
) -> np.ndarray:
    """A whole-horizon rollout ``whole(x0, Z) -> traj`` (e.g. a
    :class:`~nmpc_gap.mujoco.MujocoRollout`), its output checked to be ``(n, horizon + 1, nx)``.

    The backend seam beside the one-step ``dynamics``: the engine rolls all ``n`` sequences
    itself (in C, threaded); ``traj[:, 0]`` is ``x0``. Returned as a read-only view.
    """
    n = Z.shape[0]
    shape = (n, horizon + 1, x0.shape[0])
    traj = whole(params, x0, Z)
    if not is_output(traj, shape):
        traj = check_output(traj, shape, whole.name,
                            f" for x0 of shape {x0.shape} and Z of shape {Z.shape}")
    traj = traj.view()  # read-only for the cost and constraints; the engine's buffer stays its own
    traj.setflags(write=False)
    return traj


def rollout(
    dynamics: Callable[..., Any],
    policy: Callable[..., Any] | None,
    x0: Any,
    Z: Any,
    horizon: int,
    *,
    params: Any = None,
) -> np.ndarray:
    """Trajectories ``x_0 .. x_H`` of ``n`` decisions from one state, ``(n, horizon + 1, nx)``.

    Parameters
    ----------
    dynamics : callable
        ``dynamics(X, U) -> X_next``: ``X`` (n, nx), ``U`` (n, nu), one model step.
    policy : callable or None
        ``policy(X, Z, j) -> U`` (n, nu); None: ``Z`` is the control sequence,
        ``U_j = Z[:, j*nu:(j+1)*nu]``.
    x0 : array_like (nx,)
        The start state ``x_0`` shared by every sample.
    Z : array_like (n, dz)
        The decisions.
    horizon : int
        ``H``, the number of model steps.
    params : any, optional
        Passed as ``params=`` to a callable whose signature takes it.

    Examples
    --------
    >>> import numpy as np
    >>> from nmpc_gap.mpc import rollout
    >>> traj = rollout(lambda X, U: X + 0.1 * U, None, [0.0], np.ones((4, 3)), 3)
    >>> traj.shape, round(float(traj[0, -1, 0]), 3)
    ((4, 4, 1), 0.3)
    """
    h = check_positive_int("horizon", horizon)
    dyn = dynamics if isinstance(dynamics, UserFunction) else UserFunction("dynamics", dynamics)
    pol = policy
    if pol is not None and not isinstance(pol, UserFunction):
        pol = UserFunction("policy", pol)
    x = np.asarray(x0, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"x0 must be a state of shape (nx,), got shape {x.shape}")
    z = np.asarray(Z, dtype=float)
    if z.ndim != 2:
        raise ValueError(f"Z must be decisions of shape (n, dz), got shape {z.shape}")
    return rollout_bound(dyn, pol, x, z, h, params)
