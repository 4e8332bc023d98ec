"""The paper's robot world (Section "NMPC"): the workspace grid (:mod:`.grid`), scenes and their
distribution with the barrier ``h`` (:mod:`.scene`), the distance-to-goal field S(w)
(:mod:`.distance_field`), the unicycle, its Lyapunov controller and the one numpy rollout
(:mod:`.unicycle`), the waypoint MPC preset (:mod:`.waypoint`, accelerated by
:mod:`.numba_kernels`; as a generic ``SamplingMPC``: :mod:`.waypoint_sampling`), episode records
(:mod:`.episodes`), drawing (:mod:`.drawing`) and episode animation (:mod:`.animation`). Running
the MPC in the Gymnasium environment is :mod:`nmpc_gap.envs.simulation`, one layer up.

Gymnasium is never imported here; matplotlib only inside the functions that draw.
"""

from __future__ import annotations

from nmpc_gap.arena.distance_field import DistanceField, distance_field
from nmpc_gap.arena.geometry import Circle, Point, Rectangle
from nmpc_gap.arena.scene import Scene, SceneDistribution, barrier, sample_scene
from nmpc_gap.arena.shape_scenes import ShapeSceneDistribution
from nmpc_gap.arena.unicycle import lyapunov_control, unicycle_step
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC, WaypointProblem
from nmpc_gap.arena.waypoint_sampling import waypoint_parts, waypoint_sampling_mpc

__all__ = [
    "Scene",
    "SceneDistribution",
    "ShapeSceneDistribution",
    "Rectangle",
    "Circle",
    "Point",
    "sample_scene",
    "barrier",
    "DistanceField",
    "distance_field",
    "unicycle_step",
    "lyapunov_control",
    "MPCConfig",
    "WaypointProblem",
    "PercentileMPC",
    "waypoint_sampling_mpc",
    "waypoint_parts",
]
