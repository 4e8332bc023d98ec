"""A planar quadrotor flying around a circle to a goal: which decision to sample (README,
"Choosing the decision"), and a family module to certify from the command line.

State ``(x, z, theta, vx, vz, omega)``, control the two rotor thrusts ``(T1, T2)``. Two ways to
pose its sampling MPC: ``decision="sequence"`` samples the thrust sequence itself (MPPI-style,
``dz = 2 H``); ``decision="waypoint"`` samples a waypoint (``dz = 2``) that a cascaded feedback
law (position PD -> tilt -> attitude PD) tracks over the horizon. The quadrotor is open-loop
unstable, so random thrust sequences tumble it; the waypoint controller flies at once.

Run ``python examples/quadrotor.py``; certify it with ``cp examples/quadrotor.py quad.py`` and
``nmpc-gap calibrate --family quad:QuadObstacle --samples 100`` (R = 459).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from nmpc_gap import SamplingMPC, control_sequence_space
from nmpc_gap.certify.spaces import Box
from nmpc_gap.families.scenario import ScenarioFamily

DT, MASS, ARM, INERTIA, G = 0.05, 0.5, 0.15, 0.005, 9.81  # s, kg, m, kg m^2, m/s^2
T_MAX = MASS * G  # N per rotor: hover is half of it
MARGIN = 0.05  # m kept from the circle and the floor


def quadrotor(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """One semi-implicit Euler step of the planar quadrotor, thrusts clipped to [0, T_MAX]."""
    T = np.clip(U, 0.0, T_MAX)
    th = X[:, 2]
    acc = np.stack([-(T[:, 0] + T[:, 1]) * np.sin(th) / MASS,
                    (T[:, 0] + T[:, 1]) * np.cos(th) / MASS - G,
                    ARM * (T[:, 1] - T[:, 0]) / INERTIA], axis=1)
    v = X[:, 3:] + DT * acc
    return np.concatenate([X[:, :3] + DT * v, v], axis=1)


def track(X: np.ndarray, Z: np.ndarray, j: int) -> np.ndarray:
    """Thrusts flying toward the waypoint ``Z`` (n, 2): position PD, then tilt, then attitude."""
    a = np.clip(3.0 * (Z - X[:, :2]) - 2.5 * X[:, 3:5], -4.0, 4.0)
    tilt = np.clip(-np.arctan2(a[:, 0], G + a[:, 1]), -0.6, 0.6)
    thrust = MASS * (G + a[:, 1]) / np.cos(X[:, 2])
    torque = INERTIA * (150.0 * (tilt - X[:, 2]) - 25.0 * X[:, 5]) / ARM
    return np.clip(np.stack([thrust - torque, thrust + torque], axis=1) / 2.0, 0.0, T_MAX)


def around(x: np.ndarray) -> Box:
    """Waypoints within 1 m of the quadrotor."""
    return Box(x[:2] - 1.0, x[:2] + 1.0)


def clearance(traj: np.ndarray, Z: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """``(n, H)``: clearance of every predicted position from the circle and the floor z = 0."""
    p = traj[:, 1:, :2]
    circle = np.linalg.norm(p - params["centre"], axis=2) - params["radius"]
    return np.minimum(circle, p[:, :, 1]) - MARGIN


def to_goal(traj: np.ndarray, Z: np.ndarray, params: dict[str, Any]) -> np.ndarray:
    """Predicted distance to the goal at the horizon's end, plus a little on the way (m)."""
    d = np.linalg.norm(traj[:, 1:, :2] - params["goal"], axis=2)
    return d[:, -1] + 0.1 * d.mean(axis=1)


@dataclass(frozen=True)
class QuadObstacle(ScenarioFamily):
    """Hover at (0, 1) m with a small drift; the goal 2-3 m ahead; a circle of radius 0.2-0.35 m
    between, offset up to 0.3 m vertically. ``decision`` picks the parameterisation."""

    horizon: int = 15
    n_obstacles: int = 1
    infeasible_cost: float = 100.0
    decision: str = "waypoint"

    name: ClassVar[str] = "planar-quadrotor-circle"
    units: ClassVar[str] = "m"

    def controller(self, n_samples: int = 300, rng: Any = None) -> SamplingMPC:
        """The controller this family's certificates are for."""
        common = dict(horizon=self.horizon, constraints=[clearance], n_samples=n_samples,
                      infeasible_cost=self.infeasible_cost, rng=rng, nx=6, nu=2,
                      identity=[self.name, self.decision])
        if self.decision == "sequence":
            space = control_sequence_space([0.0, 0.0], [T_MAX, T_MAX], self.horizon)
            return SamplingMPC(quadrotor, to_goal, space, **common)
        return SamplingMPC(quadrotor, to_goal, around, policy=track, **common)

    def scenario(self, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
        """A drawn start state and the step's ``params`` (goal, circle)."""
        dist = rng.uniform(2.0, 3.0)
        x0 = np.array([0.0, 1.0, 0.0, *rng.uniform(-0.2, 0.2, 2), 0.0])
        return x0, {"goal": np.array([dist, 1.0]), "radius": rng.uniform(0.2, 0.35),
                    "centre": np.array([rng.uniform(0.35, 0.65) * dist, rng.uniform(-0.3, 0.3)
                                        + 1.0])}


def main(steps=100, n_samples=300, seed=0, decision="waypoint", horizon=15, verbose=True):
    """Fly one drawn scenario in closed loop; what happened (tilt, floor, infeasible steps)."""
    family = QuadObstacle(horizon=horizon, decision=decision)
    x, params = family.scenario(np.random.default_rng(seed))
    mpc = family.controller(n_samples, rng=seed)
    tilt, low, no_feasible, hit, flown = 0.0, np.inf, 0, False, 0
    for k in range(steps):
        sol, flown = mpc.solve(x, params=params), k + 1
        no_feasible += sol.fallback
        x = quadrotor(x[None], sol.control[None])[0]
        tilt, low = max(tilt, abs(float(x[2]))), min(low, float(x[1]))
        gap = np.linalg.norm(x[:2] - params["centre"]) - params["radius"]
        hit |= bool(min(gap, x[1]) < 0.0)  # inside the circle or below the floor
        if np.linalg.norm(x[:2] - params["goal"]) < 0.1:
            break
    out = {"reached": bool(np.linalg.norm(x[:2] - params["goal"]) < 0.1), "steps": flown,
           "max_tilt_deg": float(np.degrees(tilt)), "lowest_z": low, "collided": hit,
           "steps_without_feasible_sample": int(no_feasible)}
    if verbose:
        print(f"quadrotor, {decision}, H = {horizon}, N_p = {n_samples}: {out}")
    return out


if __name__ == "__main__":
    for decision, horizon in (("waypoint", 15), ("sequence", 10), ("sequence", 25)):
        main(decision=decision, horizon=horizon)
