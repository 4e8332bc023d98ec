"""Unicycle model and Lyapunov waypoint controller of the paper's robot example (Section IV-C).

The state is ``x = (p_x, p_y, theta)`` in ``X = W x [0, 2 pi)`` and the input ``u = (v, omega)``
in ``U = [-0.2, 0.2] x [-pi, pi]``. The model is eq. (unicycle_model), a forward-Euler step with
``Delta t = 0.033``::

    x_{k+1} = x_k + [[cos theta_k, 0], [sin theta_k, 0], [0, 1]] u_k Delta t

and the waypoint controller ``U(x, w)`` is the control-Lyapunov-function position controller of
the Robotarium simulator (``V = ||w - p||^2``)::

    d = ||w - p||,  phi = atan2(w_y - p_y, w_x - p_x)
    v = 0.8 d cos(phi - theta),  omega = 3 d sin(phi - theta)

clipped to ``U``. Everything is vectorised over leading axes: states ``(..., 3)``, controls
``(..., 2)``, waypoints ``(..., 2)``, with numpy broadcasting between them. NaN inputs are not
checked on these hot paths; they propagate.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from nmpc_gap.certify._validation import check_positive_int

__all__ = [
    "DT",
    "U_LOW",
    "U_HIGH",
    "ROBOT_RADIUS",
    "LINEAR_GAIN",
    "ANGULAR_GAIN",
    "wrap_angle",
    "clip_controls",
    "unicycle_step",
    "lyapunov_control",
    "lyapunov_rollout",
]

DT: float = 0.033
"""Time step ``Delta t`` of eq. (unicycle_model), seconds."""

U_LOW = np.array([-0.2, -np.pi])
"""Lower corner of the input box ``U`` (linear m/s, angular rad/s)."""
U_LOW.setflags(write=False)

U_HIGH = np.array([0.2, np.pi])
"""Upper corner of the input box ``U``."""
U_HIGH.setflags(write=False)

ROBOT_RADIUS: float = 0.055
"""Radius of a Robotarium GRITSbot, metres (for rendering and clearance reasoning)."""

LINEAR_GAIN: float = 0.8
"""Default linear-velocity gain of :func:`lyapunov_control` (Robotarium's default)."""

ANGULAR_GAIN: float = 3.0
"""Default angular-velocity gain of :func:`lyapunov_control` (Robotarium's default)."""

TWO_PI = 2.0 * math.pi


def wrap_angle(theta: Any) -> np.ndarray:
    """Angles wrapped to ``[0, 2 pi)`` (the state space's heading interval)."""
    t = np.mod(np.asarray(theta, dtype=float), TWO_PI)
    # np.mod can round a tiny negative angle up to exactly 2 pi
    return np.where(t >= TWO_PI, 0.0, t)


def _last_axis(name: str, value: Any, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != size:
        raise ValueError(f"{name} must have shape (..., {size}), got shape {arr.shape}")
    return arr


def _leading(name_a: str, a: np.ndarray, name_b: str, b: np.ndarray) -> tuple[int, ...]:
    try:
        return np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
    except ValueError:
        raise ValueError(
            f"{name_a} and {name_b} must have broadcastable leading shapes, got "
            f"{a.shape} and {b.shape}"
        ) from None


def _check_nonnegative(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and v >= 0):
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return v


def _check_dt(dt: Any) -> float:
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real):
        raise TypeError(f"dt must be a real number, got {dt!r}")
    v = float(dt)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"dt must be finite and > 0, got {dt!r}")
    return v


def clip_controls(controls: Any) -> np.ndarray:
    """Controls ``(..., 2)`` clipped to the input box ``U``."""
    u = _last_axis("controls", controls, 2)
    return np.clip(u, U_LOW, U_HIGH)


def unicycle_step(states: Any, controls: Any, dt: float = DT) -> np.ndarray:
    """One step of eq. (unicycle_model): ``x_{k+1} = f(x_k, u_k)``; heading wrapped to [0, 2 pi).

    Parameters
    ----------
    states : array_like (..., 3)
        ``(p_x, p_y, theta)``.
    controls : array_like (..., 2)
        ``(v, omega)``, used as given (not clipped; see :func:`clip_controls`).
    dt : float
        ``Delta t``, default :data:`DT`.

    Returns
    -------
    ndarray (..., 3)
        Next states; the leading shape is the broadcast of both inputs' leading shapes.
    """
    x = _last_axis("states", states, 3)
    u = _last_axis("controls", controls, 2)
    step = _check_dt(dt)
    lead = _leading("states", x, "controls", u)
    out = np.empty(lead + (3,))
    th = x[..., 2]
    v_dt = u[..., 0] * step
    out[..., 0] = x[..., 0] + v_dt * np.cos(th)
    out[..., 1] = x[..., 1] + v_dt * np.sin(th)
    out[..., 2] = wrap_angle(th + u[..., 1] * step)
    return out


def lyapunov_control(
    states: Any,
    waypoints: Any,
    *,
    linear_gain: float = LINEAR_GAIN,
    angular_gain: float = ANGULAR_GAIN,
) -> np.ndarray:
    """The waypoint controller ``U(x, w)`` (Robotarium's CLF unicycle position controller).

    ``v = k_v d cos(phi - theta)``, ``omega = k_w d sin(phi - theta)`` with ``d = ||w - p||`` and
    ``phi`` the bearing of ``w`` from ``p``, then clipped to ``U``. It drives backwards toward a
    waypoint behind the robot (``cos < 0``), and gives ``u = 0`` at the waypoint. ``V = d^2``
    never increases; when the waypoint ends up abeam of the robot (``phi - theta`` near
    ``+-pi/2``) both inputs vanish like ``d`` and the last centimetres are covered slowly
    (``d ~ t^-1/2``). In the MPC the waypoint is re-chosen every step, so this does not matter.

    Parameters
    ----------
    states : array_like (..., 3)
    waypoints : array_like (..., 2)
        Broadcast against ``states``' leading axes.
    linear_gain, angular_gain : float
        ``k_v`` and ``k_w`` (>= 0); defaults 0.8 and 3 as in the Robotarium simulator.

    Returns
    -------
    ndarray (..., 2)
        ``(v, omega)`` in ``U``.
    """
    x = _last_axis("states", states, 3)
    w = _last_axis("waypoints", waypoints, 2)
    kv = _check_nonnegative("linear_gain", linear_gain)
    kw = _check_nonnegative("angular_gain", angular_gain)
    lead = _leading("states", x, "waypoints", w)
    dx = w[..., 0] - x[..., 0]
    dy = w[..., 1] - x[..., 1]
    dist = np.hypot(dx, dy)
    err = np.arctan2(dy, dx) - x[..., 2]
    out = np.empty(lead + (2,))
    out[..., 0] = np.clip(kv * dist * np.cos(err), U_LOW[0], U_HIGH[0])
    out[..., 1] = np.clip(kw * dist * np.sin(err), U_LOW[1], U_HIGH[1])
    return out


def lyapunov_rollout(
    states: Any,
    waypoints: Any,
    n_steps: int = 5,
    *,
    dt: float = DT,
    linear_gain: float = LINEAR_GAIN,
    angular_gain: float = ANGULAR_GAIN,
) -> np.ndarray:
    """Closed-loop states ``x^1..x^n`` under ``u^{j-1} = U(x^{j-1}, w)`` (NMPC-A (a), (b), (d)).

    Parameters
    ----------
    states : array_like (..., 3)
        ``x^0``.
    waypoints : array_like (..., 2)
        The waypoint ``w`` held for the whole rollout, broadcast against ``states``.
    n_steps : int
        Horizon (the paper uses 5).

    Returns
    -------
    ndarray (..., n_steps, 3)
        The predicted states after each step (``x^0`` not included).
    """
    n = check_positive_int("n_steps", n_steps)
    x = _last_axis("states", states, 3)
    w = _last_axis("waypoints", waypoints, 2)
    lead = _leading("states", x, "waypoints", w)
    cur = np.broadcast_to(x, lead + (3,))
    out = np.empty(lead + (n, 3))
    for j in range(n):  # over the (short) horizon, vectorised over all rollouts
        u = lyapunov_control(cur, w, linear_gain=linear_gain, angular_gain=angular_gain)
        cur = unicycle_step(cur, u, dt)
        out[..., j, :] = cur
    return out
