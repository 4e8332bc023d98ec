"""The waypoint MPC's fallback: the safest constant control when no sampled waypoint is feasible.

Standing still ("stop and turn") cannot drive the robot into an obstacle or out of ``W``, but it
lets an uncontrolled robot, which ignores the controlled one, drive into it although backing away
would have kept the distance. So the fallback scores a small fixed set of constant controls
(:func:`fallback_controls`) held over the MPC's horizon:

1. roll each out with the one unicycle model (:func:`~nmpc_gap.arena.unicycle.unicycle_step`)
   from the current state, all candidates at once;
2. drop the candidates that enter a static obstacle or leave ``W`` at any step (the checks of
   :meth:`~nmpc_gap.arena.waypoint.WaypointProblem.feasible`; stop-and-turn never moves, so it
   stays admissible from a free position);
3. among the rest, pick the one whose smallest barrier ``h`` (:func:`~nmpc_gap.arena.scene.barrier`
   with the MPC's margin, against the others' predicted positions at each step) is largest.

Exact ties go to stop-and-turn, then to the smaller ``|v|``, then to the earlier candidate in
:func:`fallback_controls`' order: without other robots (``h`` is constant) or with every motion
blocked, the fallback is stop-and-turn as before. Nothing is random.
"""

from __future__ import annotations

import math

import numpy as np

from nmpc_gap.arena.scene import Scene, barrier
from nmpc_gap.arena.unicycle import U_HIGH, unicycle_step

__all__ = ["FALLBACK_SPEEDS", "FALLBACK_TURN_RATES", "fallback_controls", "safest_control"]

FALLBACK_SPEEDS: tuple[float, ...] = (0.0, -0.1, 0.1, -0.2, 0.2)
"""Linear speeds ``v`` (m/s) of the candidates: stop, half and full speed, both directions."""

FALLBACK_TURN_RATES: tuple[float, ...] = (0.0, -0.5 * math.pi, 0.5 * math.pi, -math.pi, math.pi)
"""Angular speeds ``omega`` (rad/s) of the candidates besides the configured stop-and-turn rate."""


def fallback_controls(turn_rate: float = 1.0) -> np.ndarray:
    """The candidate constant controls ``(k, 2)``, all in ``U``.

    Row 0 is stop-and-turn ``(0, turn_rate)``; then every ``(v, omega)`` of
    :data:`FALLBACK_SPEEDS` x :data:`FALLBACK_TURN_RATES` (26 rows by default).
    """
    rate = float(turn_rate)
    if not (math.isfinite(rate) and abs(rate) <= float(U_HIGH[1])):
        raise ValueError(f"turn_rate must be in [-pi, pi], got {turn_rate!r}")
    grid = [(v, w) for v in FALLBACK_SPEEDS for w in FALLBACK_TURN_RATES]
    return np.array([(0.0, rate), *grid])


def safest_control(
    scene: Scene,
    state: np.ndarray,
    others_trajectory: np.ndarray,
    controls: np.ndarray,
    *,
    dt: float,
    margin: float,
) -> tuple[int, np.ndarray]:
    """Index of the safest of ``controls`` (see the module docstring) and every candidate's score.

    Parameters
    ----------
    scene : Scene
        Obstacles and workspace.
    state : ndarray (3,)
        Current pose ``x_k``.
    others_trajectory : ndarray (H, m, 2)
        The others' predicted positions at steps ``1..H``; ``H`` is the horizon.
    controls : ndarray (k, 2)
        Candidates; row 0 is stop-and-turn (preferred on ties).
    dt, margin : float
        The model's time step and the barrier's margin.

    Returns
    -------
    index : int
        The chosen row of ``controls`` (0 when no candidate is admissible).
    score : ndarray (k,)
        Smallest barrier value over the horizon, ``-inf`` for candidates that enter an obstacle
        or leave ``W``.
    """
    U = np.asarray(controls, dtype=float)
    O = np.asarray(others_trajectory, dtype=float)
    horizon = O.shape[0]
    x = np.broadcast_to(np.asarray(state, dtype=float), (U.shape[0], 3))
    P = np.empty((U.shape[0], horizon, 2))
    for j in range(horizon):  # loop over the horizon only; candidates are vectorised
        x = unicycle_step(x, U, dt)
        P[:, j] = x[:, :2]
    blocked = np.any(scene.in_obstacle(P) | ~scene.in_workspace(P), axis=1)
    h = barrier(P, scene, O, margin)  # (k, H): step j against the others at step j
    score = np.where(blocked, -np.inf, np.min(h, axis=1))
    if not np.any(np.isfinite(score)):
        return 0, score
    # lexsort: last key first -> best score, then stop-and-turn, then smaller |v|, then order
    order = np.lexsort((np.arange(U.shape[0]), np.abs(U[:, 0]), np.arange(U.shape[0]) != 0,
                        -score))
    return int(order[0]), score
