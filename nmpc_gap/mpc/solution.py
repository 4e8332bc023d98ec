"""The record of one sampling-MPC step."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nmpc_gap.certify.percentile import PercentileResult

__all__ = ["MPCSolution"]


@dataclass(frozen=True, eq=False)
class MPCSolution:
    """One control step of :class:`PercentileMPC`.

    Attributes
    ----------
    waypoint : ndarray (2,)
        Chosen waypoint ``w*_k`` (the robot's own position for a fallback).
    control : ndarray (2,)
        Input ``(v, omega)`` to apply, inside ``U``.
    cost : float
        ``J(w*)`` (``infeasible_cost`` when no sample was feasible).
    feasible : bool
        Whether ``w*`` satisfies the rollout constraints.
    fallback : bool
        True when no sampled waypoint was feasible and "stop and turn" was returned.
    result : PercentileResult
        The sampled waypoints and their costs (``I_1``).
    gap_bound, epsilon, confidence : float or None
        From an attached calibration certificate: ``J(w*) - J* <= gap_bound`` with probability
        ``1 - epsilon`` at the certificate's ``confidence`` (Theorem 3); None without one.
    """

    waypoint: np.ndarray
    control: np.ndarray
    cost: float
    feasible: bool
    fallback: bool
    result: PercentileResult
    gap_bound: float | None = None
    epsilon: float | None = None
    confidence: float | None = None
