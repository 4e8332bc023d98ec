"""A unicycle in a narrow corridor with a kink (a second narrow family: a thin feasible tube).

The README's unicycle and control-sequence decision (:mod:`.doorway`, ``H = 8``, ``dz = 16``)
and cost (mean distance of the predicted positions to the goal, m). The corridor is two
segments: from ``(-0.3, 0)`` along ``+x`` to a kink at ``(k, 0)``, ``k ~ U(0.15, 0.30)``, then
1.5 m in the direction ``angle ~ +-U(0.7, 1.3)`` rad; every predicted position must lie within
``half_width ~ U(0.03, 0.06)`` m of the centre line (the union of the two segments). The start
is ``(0, U(-0.02, 0.02))`` with heading ``U(-0.2, 0.2)``; the goal is at the far end of the
second segment. Uniform control sequences rarely stay inside the tube, and the best plans cut
the inner corner.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.families.doorway import U_HIGH, U_LOW, to_goal, unicycle
from nmpc_gap.families.scenario import ScenarioFamily
from nmpc_gap.mpc.control_sequence import control_sequence_space
from nmpc_gap.mpc.sampling import SamplingMPC

__all__ = ["segment_distance", "in_corridor", "KinkedCorridor"]


def segment_distance(P: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points ``P`` (..., 2) to the segment ``a``-``b``."""
    ab = b - a
    t = np.clip(((P - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(P - (a + t[..., None] * ab), axis=-1)


def in_corridor(traj: np.ndarray, Z: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """``(n, H)``: half-width minus the distance of each predicted position to the centre
    line (>= 0 inside the corridor)."""
    P = traj[:, 1:, :2]
    a, k, b = params["start"], params["kink"], params["end"]
    d = np.minimum(segment_distance(P, a, k), segment_distance(P, k, b))
    return params["half_width"] - d


@dataclass(frozen=True)
class KinkedCorridor(ScenarioFamily):
    """The family: a drawn kink, width and start; the unicycle's step problem (module doc)."""

    horizon: int = 8
    kink_x: tuple[float, float] = (0.15, 0.30)
    angle: tuple[float, float] = (0.7, 1.3)
    half_width: tuple[float, float] = (0.03, 0.06)
    start_y: float = 0.02
    start_heading: float = 0.2
    length: float = 1.5
    infeasible_cost: float = 100.0

    name: ClassVar[str] = "unicycle-kinked-corridor"
    units: ClassVar[str] = "m"
    POSITIVE_INTS: ClassVar[tuple[str, ...]] = ("horizon",)
    POSITIVE_FLOATS: ClassVar[tuple[str, ...]] = ("length", "infeasible_cost")

    def controller(self, n_samples: int = 300, rng: Any = None) -> SamplingMPC:
        """The controller this family's certificates are for."""
        return SamplingMPC(
            unicycle, to_goal, control_sequence_space(U_LOW, U_HIGH, self.horizon),
            horizon=self.horizon, constraints=[in_corridor], n_samples=n_samples,
            infeasible_cost=self.infeasible_cost, rng=rng, nx=3, nu=2, identity=self.name,
        )

    def scenario(self, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
        """A drawn start state and the step's ``params`` (corridor, goal)."""
        kink = np.array([rng.uniform(*self.kink_x), 0.0])
        angle = rng.choice([-1.0, 1.0]) * rng.uniform(*self.angle)
        end = kink + self.length * np.array([np.cos(angle), np.sin(angle)])
        x0 = np.array([0.0, rng.uniform(-self.start_y, self.start_y),
                       rng.uniform(-self.start_heading, self.start_heading)])
        params = {"start": np.array([-0.3, 0.0]), "kink": kink, "end": end,
                  "half_width": rng.uniform(*self.half_width), "goal": end}
        return x0, params
