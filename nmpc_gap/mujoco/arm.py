"""The shipped MuJoCo family: a planar two-link arm reaching around an obstacle (Theorem 3).

The model is ``arm_obstacle.xml`` (package data): two 0.25 m links in a horizontal plane,
torque motors with ``ctrlrange`` [-1, 1], a fingertip site with a ``framepos`` sensor, and a
cylinder obstacle (radius :data:`OBSTACLE_RADIUS`) and a target as mocap bodies placed by the
closed loop. The controller is :class:`~nmpc_gap.SamplingMPC` over a
:class:`~nmpc_gap.mujoco.MujocoRollout` (each control held for ``steps_per_control`` MuJoCo
steps of 0.01 s); the decision is the control sequence, uniform in the ``actuator_ctrlrange``
box. The cost is the fingertip's distance to the target at the end of the horizon plus half its
mean over the horizon (metres); the constraint keeps both links at least ``margin`` clear of the
obstacle at every predicted state (forward kinematics of the rollout's ``qpos``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.certify._validation import check_positive_float, check_positive_int
from nmpc_gap.mpc.control_sequence import control_sequence_space
from nmpc_gap.mpc.problem import StepProblem
from nmpc_gap.mpc.sampling import SamplingMPC
from nmpc_gap.mujoco.rollout import MujocoRollout

__all__ = ["ARM_XML", "LINK", "LINK_RADIUS", "OBSTACLE_RADIUS", "arm_xml", "fingertip",
           "links", "ArmObstacleFamily"]

ARM_XML = "arm_obstacle.xml"
LINK, LINK_RADIUS, OBSTACLE_RADIUS = 0.25, 0.02, 0.05  # m, as in arm_obstacle.xml
QPOS = slice(1, 3)  # after time in the full physics state
_ROLLOUTS: dict[tuple[int, int], MujocoRollout] = {}


def arm_xml() -> str:
    """The shipped model's XML text."""
    return resources.files("nmpc_gap.mujoco").joinpath(ARM_XML).read_text()


def links(traj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Elbow and fingertip positions ``(..., 2)`` of full physics states ``traj``."""
    q1, q2 = traj[..., QPOS.start], traj[..., QPOS.start] + traj[..., QPOS.start + 1]
    elbow = LINK * np.stack([np.cos(q1), np.sin(q1)], axis=-1)
    tip = elbow + LINK * np.stack([np.cos(q2), np.sin(q2)], axis=-1)
    return elbow, tip


def fingertip(traj: np.ndarray) -> np.ndarray:
    """Fingertip positions ``(..., 2)`` of full physics states ``traj``."""
    return links(traj)[1]


def _segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance of point ``c`` (2,) to the segments ``a``-``b`` (..., 2)."""
    ab, ac = b - a, c - a
    t = np.clip((ab * ac).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * ab - c, axis=-1)


def to_target(traj: np.ndarray, Z: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """Fingertip distance to the target at the end, plus half its mean over the horizon (m)."""
    d = np.linalg.norm(fingertip(traj[:, 1:]) - params["target"], axis=-1)
    return d[:, -1] + 0.5 * d.mean(axis=1)


def clear_of_obstacle(traj: np.ndarray, Z: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """``(n, H)``: smallest link distance to the obstacle's surface minus ``params["margin"]``."""
    elbow, tip = links(traj[:, 1:])
    c = params["obstacle"]
    d = np.minimum(_segment_distance(np.zeros_like(elbow), elbow, c),
                   _segment_distance(elbow, tip, c))
    return d - (OBSTACLE_RADIUS + LINK_RADIUS + params["margin"])


@dataclass(frozen=True)
class ArmObstacleFamily:
    """The family: a drawn arm pose, target and obstacle between them; the MuJoCo step problem.

    Scenario: joint angles ``q1 ~ U(-pi, pi)``, ``q2 ~ U(-2, 2)`` rad, joint velocities
    ``~ U(-0.5, 0.5)`` rad/s; the target ``U(0.2, 0.45)`` m from the base at ``1 .. 2.2`` rad
    (either side) from the fingertip's bearing; the obstacle centre ``U(0.28, 0.45)`` m from
    the base at a bearing between the two, redrawn until the start arm is ``2 * margin`` and the
    target ``OBSTACLE_RADIUS + 0.05`` m clear of it.
    ``nthread`` (threads of the rollout) is not part of the identity: it changes no result;
    nor are ``reference_samples`` / ``reference_starts``, the effort of :meth:`reference`
    (they change the reference, not the problem or the controller a certificate is for).
    """

    horizon: int = 8
    steps_per_control: int = 5
    margin: float = 0.02
    infeasible_cost: float = 100.0
    nthread: int = field(default=1, compare=False)
    reference_samples: int = 2000
    reference_starts: int = 4

    name: ClassVar[str] = "mujoco-arm-obstacle"
    units: ClassVar[str] = "m"

    def __post_init__(self) -> None:
        check_positive_int("horizon", self.horizon)
        check_positive_int("steps_per_control", self.steps_per_control)
        check_positive_float("margin", self.margin)
        check_positive_float("infeasible_cost", self.infeasible_cost)
        check_positive_int("nthread", self.nthread, minimum=0)
        check_positive_int("reference_samples", self.reference_samples)
        check_positive_int("reference_starts", self.reference_starts, minimum=0)

    def rollout(self) -> MujocoRollout:
        """The rollout of the shipped model (one per process and setting, reused)."""
        key = (self.steps_per_control, self.nthread)
        if key not in _ROLLOUTS:
            _ROLLOUTS[key] = MujocoRollout(arm_xml(), nthread=self.nthread,
                                           steps_per_control=self.steps_per_control)
        return _ROLLOUTS[key]

    def controller(self, n_samples: int = 300, rng: Any = None) -> SamplingMPC:
        """The controller this family's certificates are for."""
        r = self.rollout()
        return SamplingMPC(
            rollout=r, cost=to_target,
            space=control_sequence_space(*r.control_bounds(), self.horizon),
            horizon=self.horizon, constraints=[clear_of_obstacle], n_samples=n_samples,
            infeasible_cost=self.infeasible_cost, rng=rng, nx=r.nstate, nu=r.nu,
            params={"margin": self.margin}, identity=self.name,
        )

    def identity(self) -> dict[str, Any]:
        return {"horizon": self.horizon, "steps_per_control": self.steps_per_control,
                "margin": self.margin, "infeasible_cost": self.infeasible_cost,
                "model_sha256": _model_hash()}

    def configuration(self) -> dict[str, Any]:
        return {"horizon": self.horizon, "infeasible_cost": self.infeasible_cost}

    def scenario(self, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
        """A drawn start state (full physics) and the step's ``params`` (target, obstacle)."""
        r = self.rollout()
        while True:
            q = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(-2.0, 2.0)])
            v = rng.uniform(-0.5, 0.5, 2)
            x0 = np.zeros(r.nstate)
            x0[r.slices["qpos"]], x0[r.slices["qvel"]] = q, v
            elbow, tip = links(x0)
            bearing = math.atan2(tip[1], tip[0])
            turn = rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 2.2)
            target_r = rng.uniform(0.2, 0.45)
            target = target_r * np.array([math.cos(bearing + turn), math.sin(bearing + turn)])
            b = bearing + turn * rng.uniform(0.3, 0.7)
            obstacle = rng.uniform(0.28, 0.45) * np.array([math.cos(b), math.sin(b)])
            clear = min(float(_segment_distance(np.zeros(2), elbow, obstacle)),
                        float(_segment_distance(elbow, tip, obstacle)))
            if (clear >= OBSTACLE_RADIUS + LINK_RADIUS + 2 * self.margin
                    and np.linalg.norm(target - obstacle) >= OBSTACLE_RADIUS + 0.05):
                return x0, {"target": target, "obstacle": obstacle}

    def sample(self, rng: np.random.Generator) -> StepProblem:
        x0, params = self.scenario(rng)
        return self.controller().problem(x0, params=params)

    def reference(self, problem: StepProblem, rng: np.random.Generator) -> float:
        """The constrained multistart reference
        (:func:`~nmpc_gap.mujoco.reference.constrained_reference`)."""
        from nmpc_gap.mujoco.reference import constrained_reference

        p = problem.params
        return constrained_reference(
            problem, rng, n_samples=self.reference_samples, starts=self.reference_starts,
            cost=lambda tr, Z: to_target(tr, Z, p),
            constraints=[lambda tr, Z: clear_of_obstacle(tr, Z, p)]).value


_HASH: list[str] = []


def _model_hash() -> str:
    if not _HASH:
        import hashlib

        _HASH.append(hashlib.sha256(arm_xml().encode()).hexdigest())
    return _HASH[0]
