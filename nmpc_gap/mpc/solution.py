"""The record of one sampling-MPC step."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from nmpc_gap.certify.percentile import PercentileResult

if TYPE_CHECKING:
    from nmpc_gap.mpc.certificate import CalibrationCertificate

__all__ = ["MPCSolution"]


@dataclass(frozen=True, eq=False)
class MPCSolution:
    """One control step of :class:`SamplingMPC` or of its arena preset :class:`PercentileMPC`.

    Attributes
    ----------
    waypoint : ndarray (dz,)
        The chosen decision ``Z*`` (also :attr:`decision`): for the arena preset the waypoint
        ``w*_k`` (the robot's own position for a fallback), for control-sequence sampling the
        sequence ``u_0 .. u_{H-1}``.
    control : ndarray (nu,)
        Input to apply, ``u_0`` of the decision (for the preset ``(v, omega)`` inside ``U``).
    cost : float
        ``J(w*)`` (``infeasible_cost`` when no sample was feasible).
    feasible : bool
        Whether ``w*`` satisfies the rollout constraints.
    fallback : bool
        True when no sampled waypoint was feasible and the controller's fallback action was
        returned instead (for the waypoint MPC: the safest of a fixed set of constant controls,
        "stop and turn" on ties; :mod:`nmpc_gap.arena.fallback`).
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

    @property
    def decision(self) -> np.ndarray:
        """The chosen decision ``Z*``: the same array as :attr:`waypoint`."""
        return self.waypoint

    @classmethod
    def of_step(cls, decision: np.ndarray, control: np.ndarray, cost: float, feasible: bool,
                result: PercentileResult,
                certificate: CalibrationCertificate | None) -> MPCSolution:
        """A step's record: a fallback when not ``feasible``; the bound, ``epsilon`` and
        ``confidence`` of ``certificate`` when one is attached."""
        cert = certificate
        fields = {
            "waypoint": decision,
            "control": control,
            "cost": cost,
            "feasible": feasible,
            "fallback": not feasible,
            "result": result,
            "gap_bound": None if cert is None else cert.bound,
            "epsilon": None if cert is None else cert.epsilon,
            "confidence": None if cert is None else cert.confidence,
        }
        if cls is not MPCSolution:  # a subclass may check its fields in __post_init__
            return cls(**fields)
        # the hot path of every MPC step: the frozen dataclass filled in one dict update
        # (the instance cls(**fields) would be, without nine object.__setattr__ calls)
        sol = object.__new__(cls)
        sol.__dict__.update(fields)
        return sol
