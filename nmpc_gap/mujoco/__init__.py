"""MuJoCo as the robot. Needs the ``mujoco`` extra (``pip install "nmpc-gap[mujoco]"``);
``import nmpc_gap`` does not import this package.

* :class:`MujocoRollout` (:mod:`.rollout`): whole-horizon rollouts of many control sequences
  in MuJoCo's threaded C rollout, for ``SamplingMPC(rollout=...)``;
* :class:`ArmObstacleFamily` (:mod:`.arm`): the shipped, certified MuJoCo family (a planar
  two-link arm reaching around an obstacle, ``arm_obstacle.xml``);
* :func:`constrained_reference` (:mod:`.reference`): its finite-difference constrained
  multistart reference;
* :func:`run_closed_loop` (:mod:`.closed_loop`): the controller driving ``mj_step`` itself,
  with a GIF by ``mujoco.Renderer`` where a GL context exists.
"""

from __future__ import annotations

from nmpc_gap.mujoco.arm import ArmObstacleFamily, arm_xml
from nmpc_gap.mujoco.reference import constrained_reference
from nmpc_gap.mujoco.rollout import FULLPHYSICS, MujocoRollout, load_model, state_slices

__all__ = ["MujocoRollout", "load_model", "state_slices", "FULLPHYSICS", "ArmObstacleFamily",
           "arm_xml", "constrained_reference"]
