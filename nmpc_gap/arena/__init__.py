"""The paper's robot world (Section "NMPC"): scenes and their distribution (:mod:`.scene`), the
distance-to-goal field S(w) (:mod:`.distance_field`), the unicycle and its Lyapunov controller
(:mod:`.unicycle`), the waypoint MPC preset (:mod:`.waypoint`, accelerated by :mod:`._numba`),
closed-loop simulation (:mod:`.simulation`) and episode animation (:mod:`.animation`).

Gymnasium and matplotlib are imported only inside the functions that need them.
"""

from __future__ import annotations

from nmpc_gap.arena.distance_field import DistanceField, distance_field
from nmpc_gap.arena.scene import Scene, SceneDistribution, barrier, sample_scene
from nmpc_gap.arena.unicycle import lyapunov_control, unicycle_step
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC, WaypointProblem

__all__ = [
    "Scene",
    "SceneDistribution",
    "sample_scene",
    "barrier",
    "DistanceField",
    "distance_field",
    "unicycle_step",
    "lyapunov_control",
    "MPCConfig",
    "WaypointProblem",
    "PercentileMPC",
]
