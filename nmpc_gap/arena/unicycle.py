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
from typing import Any

import numpy as np

from nmpc_gap.certify._validation import (
    check_nonnegative_float,
    check_positive_float,
    check_positive_int,
)

__all__ = [
    "DT",
    "U_LOW",
    "U_HIGH",
    "ROBOT_RADIUS",
    "COLLISION_DISTANCE",
    "LINEAR_GAIN",
    "ANGULAR_GAIN",
    "wrap_angle",
    "wrap_heading",
    "pose_step",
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

COLLISION_DISTANCE: float = 2.0 * ROBOT_RADIUS
"""Robots closer than two robot radii (0.11 m) have collided."""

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


def wrap_heading(theta: float) -> float:
    """:func:`wrap_angle` of one float (Python's ``%`` on floats is numpy's ``mod``: the same
    ``fmod`` and sign correction)."""
    t = theta % TWO_PI
    return 0.0 if t >= TWO_PI else t


def pose_step(x: float, y: float, heading: float, v: float, omega: float, dt: float
              ) -> tuple[float, float, float]:
    """:func:`unicycle_step` of one robot on Python floats (the environment's step, no array
    overhead): ``(x + v dt cos theta, y + v dt sin theta, wrap(theta + omega dt))``."""
    v_dt = v * dt
    return (x + v_dt * math.cos(heading), y + v_dt * math.sin(heading),
            wrap_heading(heading + omega * dt))


def unicycle_step(states: Any, controls: Any, dt: float = DT) -> np.ndarray:
    """One step of eq. (unicycle_model): ``x_{k+1} = f(x_k, u_k)``; heading wrapped to [0, 2 pi).

    Parameters
    ----------
    states : array_like (..., 3)
        ``(p_x, p_y, theta)``.
    controls : array_like (..., 2)
        ``(v, omega)``, used as given (not clipped to ``U``).
    dt : float
        ``Delta t``, default :data:`DT`.

    Returns
    -------
    ndarray (..., 3)
        Next states; the leading shape is the broadcast of both inputs' leading shapes.
    """
    x = _last_axis("states", states, 3)
    u = _last_axis("controls", controls, 2)
    step = check_positive_float("dt", dt)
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
    kv = check_nonnegative_float("linear_gain", linear_gain)
    kw = check_nonnegative_float("angular_gain", angular_gain)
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
    state: Any,
    waypoints: Any,
    horizon: int = 5,
    *,
    dt: float = DT,
    linear_gain: float = LINEAR_GAIN,
    angular_gain: float = ANGULAR_GAIN,
) -> np.ndarray:
    """Positions ``p^1..p^H`` of the closed loop ``x^j = f(x^{j-1}, U(x^{j-1}, w))`` (NMPC-A (a),
    (b), (d)) from one state ``x^0`` for each of ``n`` waypoints held over the horizon.

    This is the package's one numpy rollout: the waypoint MPC's constraints and its calibration
    evaluate it, and the numba kernel (:mod:`nmpc_gap.arena.numba_kernels`) repeats its
    floating-point operations in the same order (tested equal). The controller is written
    without ``atan2``: ``d cos(phi - theta) = dx cos(theta) + dy sin(theta)`` and
    ``d sin(phi - theta) = dy cos(theta) - dx sin(theta)``, and each step's ``v dt`` and
    ``omega dt`` are clipped to ``U dt``; it equals :func:`lyapunov_control` followed by
    :func:`unicycle_step` to rounding (tested). Headings are not wrapped (only their cosines
    and sines are used).

    Parameters
    ----------
    state : array_like (3,)
        ``x^0 = (p_x, p_y, theta)``.
    waypoints : array_like (n, 2)
        One waypoint ``w`` per rollout.
    horizon : int
        ``H``, the number of steps (the paper uses 5).
    dt, linear_gain, angular_gain : float
        ``Delta t`` and the controller's ``k_v``, ``k_w`` (see :func:`lyapunov_control`).

    Returns
    -------
    ndarray (H, n, 2)
        The predicted positions after each step (``x^0`` not included).
    """
    x0 = np.asarray(state, dtype=float)
    if x0.shape != (3,):
        raise ValueError(f"state must have shape (3,), got shape {x0.shape}")
    W = np.asarray(waypoints, dtype=float)
    if W.ndim != 2 or W.shape[1] != 2:
        raise ValueError(f"waypoints must have shape (n, 2), got shape {W.shape}")
    H = check_positive_int("horizon", horizon)
    dt = check_positive_float("dt", dt)
    kv = check_nonnegative_float("linear_gain", linear_gain)
    kw = check_nonnegative_float("angular_gain", angular_gain)
    return rollout_rows(x0, W, H, dt, kv, kw).transpose(0, 2, 1)


def rollout_rows(x0: np.ndarray, W: np.ndarray, horizon: int, dt: float, kv: float, kw: float,
                 *, coordinates_first: bool = False) -> np.ndarray:
    """:func:`lyapunov_rollout` (unchecked arguments) as ``(H, 2, n)``: ``[j, 0]`` the x row and
    ``[j, 1]`` the y row of step ``j + 1`` (``coordinates_first``: as ``(2, H, n)``, ``[0, j]``
    and ``[1, j]``).

    Per step ``dx = w_x - x``, ``dy = w_y - y``, ``v dt = clip((dx cos + dy sin) k_v dt)``,
    ``omega dt = clip((dy cos - dx sin) k_w dt)``, ``p += v dt (cos, sin)``, ``theta += omega
    dt``: a few in-place numpy calls per step on contiguous ``(n,)`` rows with scalar operands
    (numpy's fastest loops), the clip as ``np.maximum`` then ``np.minimum``.
    """
    wx, wy = W[:, 0], W[:, 1]
    n = wx.shape[0]
    vmax, wmax = float(U_HIGH[0]) * dt, float(U_HIGH[1]) * dt
    kv_dt, kw_dt = kv * dt, kw * dt
    if coordinates_first:
        out = np.empty((2, horizon, n))
        xs, ys = out
    else:
        out = np.empty((horizon, 2, n))
        xs, ys = out[:, 0], out[:, 1]
    px, py, th = float(x0[0]), float(x0[1]), float(x0[2])
    cos_t, sin_t = math.cos(th), math.sin(th)
    dx = wx - px
    dy = wy - py
    v = dx * cos_t
    tmp = dy * sin_t
    v += tmp
    om = np.multiply(dy, cos_t)
    np.multiply(dx, sin_t, out=tmp)
    om -= tmp
    v *= kv_dt  # v dt and omega dt: the step's displacement and turn
    om *= kw_dt
    np.maximum(v, -vmax, out=v)
    np.minimum(v, vmax, out=v)
    np.maximum(om, -wmax, out=om)
    np.minimum(om, wmax, out=om)
    x, y = xs[0], ys[0]
    np.multiply(v, cos_t, out=x)
    x += px
    np.multiply(v, sin_t, out=y)
    y += py
    heading = om + th
    C = np.empty(n)
    S = np.empty(n)
    for j in range(1, horizon):
        np.cos(heading, out=C)
        np.sin(heading, out=S)
        np.subtract(wx, x, out=dx)
        np.subtract(wy, y, out=dy)
        np.multiply(dx, C, out=v)
        np.multiply(dy, S, out=tmp)
        v += tmp
        np.multiply(dy, C, out=om)
        np.multiply(dx, S, out=tmp)
        om -= tmp
        v *= kv_dt
        om *= kw_dt
        np.maximum(v, -vmax, out=v)
        np.minimum(v, vmax, out=v)
        np.maximum(om, -wmax, out=om)
        np.minimum(om, wmax, out=om)
        nx_, ny_ = xs[j], ys[j]
        np.multiply(v, C, out=nx_)
        nx_ += x
        np.multiply(v, S, out=ny_)
        ny_ += y
        x, y = nx_, ny_
        heading += om
    return out
