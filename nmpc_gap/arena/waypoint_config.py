"""Settings of the percentile waypoint MPC (eqs. NMPC-A/B): :class:`MPCConfig`."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from nmpc_gap.arena.unicycle import DT, U_HIGH
from nmpc_gap.certify._validation import (
    check_nonnegative_float,
    check_positive_float,
    check_positive_int,
)

__all__ = ["MPCConfig", "PREDICTIONS"]

PREDICTIONS = ("static", "constant_velocity")


@dataclass(frozen=True)
class MPCConfig:
    """Settings of the percentile waypoint MPC; defaults are the paper's values except
    ``line_of_sight`` (``MPCConfig(line_of_sight=False)`` is the paper's problem)."""

    n_samples: int = 300
    """N_p: waypoints sampled per control step (Theorem 1)."""

    horizon: int = 5
    """Rollout length in steps for constraints (a)-(d)."""

    dt: float = DT
    """Model time step, seconds (eq. unicycle_model)."""

    r_min: float = 0.05
    """Inner radius of the waypoint annulus, metres."""

    r_max: float = 0.2
    """Outer radius of the waypoint annulus, metres."""

    infeasible_cost: float = 100.0
    """Cost of a waypoint whose rollout violates h >= 0 (eq. NMPC-B)."""

    barrier_margin: float = 0.18
    """Agent separation margin in the barrier h, metres (eq. robotarium_barrier)."""

    linear_gain: float = 0.8
    """Gain of the Lyapunov controller's linear velocity."""

    angular_gain: float = 3.0
    """Gain of the Lyapunov controller's angular velocity."""

    others_prediction: str = "static"
    """How other agents move during the rollout: "static" (the paper) or "constant_velocity"."""

    fallback_turn_rate: float = 1.0
    """Angular velocity (rad/s) of the "stop and turn" fallback candidate, the one preferred on
    ties when no waypoint is feasible (see :mod:`nmpc_gap.arena.fallback`)."""

    line_of_sight: bool = True
    """A waypoint is feasible only if the straight segment from the robot to it enters no
    static obstacle (:mod:`nmpc_gap.arena.visibility`; not in the paper, which is ``False``)."""

    def __post_init__(self) -> None:
        if not isinstance(self.line_of_sight, (bool, np.bool_)):
            raise TypeError(f"line_of_sight must be True or False, got {self.line_of_sight!r}")
        object.__setattr__(self, "line_of_sight", bool(self.line_of_sight))
        check_positive_int("n_samples", self.n_samples)
        check_positive_int("horizon", self.horizon)
        for name in ("dt", "r_max", "infeasible_cost"):
            check_positive_float(name, getattr(self, name))
        for name in ("r_min", "barrier_margin", "linear_gain", "angular_gain"):
            check_nonnegative_float(name, getattr(self, name))
        if self.r_min > self.r_max:
            raise ValueError(f"r_min must be <= r_max, got r_min={self.r_min}, r_max={self.r_max}")
        if self.others_prediction not in PREDICTIONS:
            raise ValueError(
                f"others_prediction must be one of {PREDICTIONS}, got {self.others_prediction!r}"
            )
        if not (
            math.isfinite(self.fallback_turn_rate)
            and abs(self.fallback_turn_rate) <= float(U_HIGH[1])
        ):
            raise ValueError(
                f"fallback_turn_rate must be in [-pi, pi], got {self.fallback_turn_rate!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        """The settings as a dict. The paper's problem (``line_of_sight=False``) leaves the key
        out: that is the 0.1 form, so certificates made before the option still attach."""
        out = asdict(self)
        if not self.line_of_sight:
            del out["line_of_sight"]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> MPCConfig:
        """Inverse of :meth:`to_dict` (a dict without ``line_of_sight`` is the paper's problem)."""
        return cls(**{"line_of_sight": False, **data})
