"""MuJoCo as the robot: whole-horizon rollouts for :class:`~nmpc_gap.SamplingMPC`
(:class:`MujocoRollout`), a shipped, certified MuJoCo family (:class:`ArmObstacleFamily`) and
its closed loop in MuJoCo (:mod:`.closed_loop`). Needs the ``mujoco`` extra
(``pip install "nmpc-gap[mujoco]"``); ``import nmpc_gap`` does not import it.
"""

from __future__ import annotations

from nmpc_gap.mujoco.rollout import FULLPHYSICS, MujocoRollout, load_model, state_slices

__all__ = ["MujocoRollout", "load_model", "state_slices", "FULLPHYSICS"]
