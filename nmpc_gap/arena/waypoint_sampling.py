"""The paper's waypoint MPC written against the generic contract: a :class:`SamplingMPC`.

:func:`waypoint_sampling_mpc` builds eqs. NMPC-A/B of one scene from the arena's public parts:

- decision ``Z`` = the waypoint ``w`` (n, 2), ``space(x)`` = the annulus
  ``r_min <= ||w - p|| <= r_max`` around the robot, clipped to ``W`` (the preset's space);
- ``policy`` = the Lyapunov controller :func:`~nmpc_gap.arena.unicycle.lyapunov_control`,
  ``dynamics`` = :func:`~nmpc_gap.arena.unicycle.unicycle_step`;
- ``constraints`` = the barrier :func:`~nmpc_gap.arena.scene.barrier` ``h >= 0`` at steps
  ``1..H`` against the others' predicted positions, ``w`` outside the static obstacles and,
  with ``config.line_of_sight`` (the default), the segment from the robot to ``w`` clear of them
  (:func:`~nmpc_gap.arena.visibility.sight_blocked`);
- ``cost`` = ``S(w)`` (:func:`~nmpc_gap.arena.distance_field.distance_field`), ties broken toward
  the nearest goal-cell centre, fallback = the preset's safest constant control.

With the same ``rng`` it draws the same samples as :class:`~nmpc_gap.arena.waypoint.PercentileMPC`
(same space, same generator use) and picks the same waypoint with the same cost and feasibility
(tested on random scenes and states); the controls agree to rounding (``U(x, w)`` in its
``atan2`` form). Two differences: on a fallback ``sol.decision`` is the safest sample (the
preset reports the robot's position), and :meth:`~SamplingMPC.configuration` is the generic one
(a certificate of the preset does not attach to it). The preset stays the fast path (a fused
numba kernel when installed); this form is the starting point for changing a part:
:func:`waypoint_parts` gives the keyword arguments, replace one (your ``dynamics``, an extra
constraint) and pass them to :class:`SamplingMPC`.

Per-step data: ``solve(x, params={"others": (m, 2), "others_velocity": (m, 2)})``, the
uncontrolled agents' current positions (and velocities for
``others_prediction="constant_velocity"``); default: the scene's others, at rest.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from nmpc_gap.arena.distance_field import distance_field
from nmpc_gap.arena.fallback import fallback_controls, safest_control
from nmpc_gap.arena.scene import Scene, barrier
from nmpc_gap.arena.unicycle import U_HIGH, U_LOW
from nmpc_gap.arena.visibility import sight_blocked
from nmpc_gap.arena.waypoint_config import MPCConfig
from nmpc_gap.arena.waypoint_problem import check_positions
from nmpc_gap.certify.spaces import Annulus
from nmpc_gap.mpc.sampling import SamplingMPC

__all__ = ["waypoint_parts", "waypoint_sampling_mpc"]


def _others(params: Any, m_default: np.ndarray) -> np.ndarray:
    if params is not None and not isinstance(params, Mapping):
        raise TypeError(f"params must be a dict with keys 'others' (and 'others_velocity'), got "
                        f"{type(params).__name__}")
    o = m_default if params is None else params.get("others", m_default)
    return check_positions("params['others']", o)


def waypoint_sampling_mpc(
    scene: Scene,
    config: MPCConfig | None = None,
    *,
    others: Any = None,
    rng: Any = None,
    identity: Any = None,
) -> SamplingMPC:
    """The arena's waypoint MPC of ``scene`` as a :class:`SamplingMPC` (module docstring):
    ``SamplingMPC(**waypoint_parts(scene, config, others=others), rng=rng)``.

    Parameters
    ----------
    scene : Scene
        Obstacles, goals and workspace (its agents' poses are only the default ``others``).
    config : MPCConfig, optional
        The preset's settings (paper defaults).
    others : array_like (m, 2) or (m, 3), optional
        Default positions of the uncontrolled agents (else the scene's); a step's
        ``params={"others": ...}`` replaces them.
    rng : int, Generator or None
        Default randomness of :meth:`SamplingMPC.solve`.
    identity : JSON-able, optional
        The problem's identity in :meth:`SamplingMPC.configuration`; default: the preset's
        name and ``config``.

    Examples
    --------
    >>> from nmpc_gap import sample_scene, waypoint_sampling_mpc
    >>> scene = sample_scene(0)
    >>> mpc = waypoint_sampling_mpc(scene, rng=0)
    >>> sol = mpc.solve(scene.agent, params={"others": scene.other_positions})
    >>> sol.decision.shape, sol.control.shape
    ((2,), (2,))
    """
    parts = waypoint_parts(scene, config, others=others)
    if identity is not None:
        parts["identity"] = identity
    return SamplingMPC(**parts, rng=rng)


def waypoint_parts(scene: Scene, config: MPCConfig | None = None, *,
                   others: Any = None) -> dict[str, Any]:
    """The keyword arguments of :class:`SamplingMPC` that make the arena's waypoint MPC of
    ``scene``: ``dynamics``, ``cost``, ``space``, ``constraints`` (the barrier, the waypoint's
    free-space test), ``policy``, ``fallback``, ``tie_break``, ``params`` and the sizes. Replace
    one and pass the rest to change a single part, e.g. ``SamplingMPC(**{**parts, "dynamics":
    my_dynamics})``.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    c = MPCConfig() if config is None else config
    if not isinstance(c, MPCConfig):
        raise TypeError(f"config must be an MPCConfig, got {type(c).__name__}")
    default_others = _others(None, scene.other_positions if others is None else others)
    field = distance_field(scene)
    if scene.is_grid:  # the preset's tie-break: the nearest goal cell's (or region's) centre
        centres = np.array([scene.cell_center(r, k) for r, k in scene.goals]).reshape(-1, 2)
    else:
        centres = np.array([g.centre for g in scene.goal_regions], dtype=float).reshape(-1, 2)
    dt = c.dt
    steps = dt * np.arange(1, c.horizon + 1)
    constant_velocity = c.others_prediction == "constant_velocity"
    controls = fallback_controls(c.fallback_turn_rate)
    low, high = scene.workspace_low, scene.workspace_high

    def predicted(params: Any) -> np.ndarray:
        """The others at steps 1..H, ``(H, m, 2)`` (or ``(m, 2)`` at rest)."""
        o = _others(params, default_others)
        vel = None if params is None else params.get("others_velocity")
        if not constant_velocity or vel is None:
            return o
        v = np.asarray(vel, dtype=float)
        if v.shape != o.shape:
            raise ValueError(f"params['others_velocity'] must have shape {o.shape}, got {v.shape}")
        if not v.any():
            return o
        return o + steps[:, None, None] * v

    (x_lo, y_lo), (x_hi, y_hi) = low.tolist(), high.tolist()

    def space(x: np.ndarray) -> Annulus:
        if x.shape != (3,) or not (x_lo <= x[0] <= x_hi and y_lo <= x[1] <= y_hi):
            raise ValueError(f"x must be a pose (x, y, heading) in the workspace W, got "
                             f"{x.tolist()}")
        return Annulus.unchecked(x, c.r_min, c.r_max, low, high)

    kv, kw = c.linear_gain, c.angular_gain
    trig: list[Any] = [None, None, None]  # the last read-only state the policy saw, cos, sin
    v_lo, v_hi, w_lo, w_hi = float(U_LOW[0]), float(U_HIGH[0]), float(U_LOW[1]), float(U_HIGH[1])

    def policy(X: np.ndarray, Z: np.ndarray, j: int) -> np.ndarray:
        """``U(x, w)`` (:func:`lyapunov_control`) in :func:`lyapunov_rollout`'s form, without
        ``atan2``: ``v = k_v (dx cos + dy sin)``, ``omega = k_w (dy cos - dx sin)``, clipped."""
        C, S = np.cos(X[:, 2]), np.sin(X[:, 2])
        if not X.flags.writeable:  # a rollout's state (read-only): dynamics reuses cos, sin
            trig[:] = X, C, S
        dx, dy = Z[:, 0] - X[:, 0], Z[:, 1] - X[:, 1]
        U = np.empty((X.shape[0], 2))
        v, om = U[:, 0], U[:, 1]
        np.multiply(dx, C, out=v)
        v += dy * S
        v *= kv
        np.multiply(dy, C, out=om)
        om -= dx * S
        om *= kw
        np.minimum(np.maximum(v, v_lo, out=v), v_hi, out=v)
        np.minimum(np.maximum(om, w_lo, out=om), w_hi, out=om)
        return U

    def dynamics(X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """:func:`unicycle_step` (eq. unicycle_model) with the heading left unwrapped."""
        if X is trig[0]:
            C, S = trig[1], trig[2]
        else:
            C, S = np.cos(X[:, 2]), np.sin(X[:, 2])
        out = np.empty_like(X)
        v_dt = U[:, 0] * dt
        np.multiply(v_dt, C, out=out[:, 0])
        out[:, 0] += X[:, 0]
        np.multiply(v_dt, S, out=out[:, 1])
        out[:, 1] += X[:, 1]
        np.multiply(U[:, 1], dt, out=out[:, 2])
        out[:, 2] += X[:, 2]
        return out

    def safe(traj: np.ndarray, Z: np.ndarray, params: Any) -> np.ndarray:
        """``(n, H)``: the barrier ``h`` at steps 1..H."""
        return barrier(traj[:, 1:, :2], scene, predicted(params), c.barrier_margin)

    def free(traj: np.ndarray, Z: np.ndarray) -> np.ndarray:
        """``(n,)``: 0 where the waypoint is outside the static obstacles, else -1."""
        return np.where(scene.in_obstacle(Z), -1.0, 0.0)

    def visible(traj: np.ndarray, Z: np.ndarray) -> np.ndarray:
        """``(n,)``: 0 where the segment from the robot to the waypoint enters no obstacle."""
        if Z.shape[0] == 0:
            return np.zeros(0)
        return np.where(sight_blocked(scene, traj[0, 0, :2], Z), -1.0, 0.0)

    def cost(traj: np.ndarray, Z: np.ndarray) -> np.ndarray:
        return field(Z)

    def tie_break(Z: np.ndarray) -> np.ndarray:
        d = Z[:, None, :] - centres[None, :, :]
        return np.min(np.einsum("nkj,nkj->nk", d, d), axis=1)

    def fallback(x: np.ndarray, params: Any) -> np.ndarray:
        o = predicted(params)
        traj = np.broadcast_to(o, (c.horizon, *o.shape[-2:])) if o.ndim == 2 else o
        best, _ = safest_control(scene, x, traj, controls, dt=c.dt, margin=c.barrier_margin)
        return controls[best].copy()

    return {
        "dynamics": dynamics, "cost": cost, "space": space, "horizon": c.horizon,
        "constraints": (safe, free, visible) if c.line_of_sight else (safe, free),
        "policy": policy, "n_samples": c.n_samples,
        "infeasible_cost": c.infeasible_cost, "nx": 3, "nu": 2,
        "params": {"others": default_others}, "fallback": fallback, "tie_break": tie_break,
        "identity": {"preset": "nmpc_gap.arena.waypoint", "mpc": c.to_dict()},
    }
