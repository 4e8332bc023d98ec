"""A kinematic bicycle tracking a moving goal with control-sequence sampling (MPPI-style).

The decision is the control sequence itself: ``Z = (a_0, delta_0, ..., a_{H-1}, delta_{H-1})``
drawn uniformly from ``U^H`` (``control_sequence_space``), scored by distance to the goal plus
effort, subject to staying on a road ``|y| <= 1``. The goal moves; its position and velocity
reach the cost as per-step data (``solve(x, params={...})``) without rebuilding the controller.

Run: ``python examples/bicycle_control_sequence.py``.
"""

from __future__ import annotations

import time

import numpy as np

from nmpc_gap import SamplingMPC, control_sequence_space, control_sequences
from nmpc_gap.families.bicycle import DT, U_HIGH, U_LOW, bicycle  # the model, shared

HORIZON = 8  # steps
ROAD = 1.0  # half-width of the road, m
AHEAD = DT * np.arange(1, HORIZON + 1)[:, None]  # (H, 1): time of each predicted step


def cost(traj, Z, params):
    """Mean distance to the goal's predicted positions, plus a small effort term."""
    goal = params["goal"] + AHEAD * params["velocity"]  # (H, 2), constant-velocity prediction
    distance = np.linalg.norm(traj[:, 1:, :2] - goal, axis=2).mean(axis=1)
    effort = (control_sequences(Z, HORIZON) ** 2).sum(axis=(1, 2))
    return distance + 0.01 * effort


def on_road(traj, Z):
    """``(n, H)`` margins: >= 0 while the predicted position stays on the road."""
    return ROAD - np.abs(traj[:, 1:, 1])


def goal_at(t):
    """The moving goal's position and velocity at time ``t``."""
    return np.array([1.5 + 0.6 * t, 0.6 * np.sin(0.5 * t)]), np.array([0.6, 0.3 * np.cos(0.5 * t)])


def main(steps=100, n_samples=300, seed=0, verbose=True):
    mpc = SamplingMPC(
        bicycle, cost, control_sequence_space(U_LOW, U_HIGH, HORIZON), horizon=HORIZON,
        constraints=[on_road], n_samples=n_samples, rng=seed, identity="bicycle-example",
    )
    x = np.zeros(4)
    times, errors, fallbacks, margin = [], [], 0, np.inf
    for k in range(steps):
        goal, velocity = goal_at(k * DT)
        t0 = time.perf_counter()
        sol = mpc.solve(x, params={"goal": goal, "velocity": velocity})
        times.append(time.perf_counter() - t0)
        fallbacks += sol.fallback
        x = bicycle(x[None, :], sol.control[None, :])[0]  # the plant is the model here
        errors.append(np.linalg.norm(x[:2] - goal_at((k + 1) * DT)[0]))
        margin = min(margin, ROAD - abs(x[1]))
    late = errors[steps // 2 :]
    result = {
        "start_error": float(np.linalg.norm(goal_at(0.0)[0])),
        "tracking_error": float(np.mean(late)),
        "max_tracking_error": float(np.max(late)),
        "road_margin": float(margin),
        "fallbacks": int(fallbacks),
        "solve_ms": 1e3 * float(np.median(times)),
    }
    if verbose:
        print(f"bicycle, control-sequence sampling: N_p = {n_samples}, H = {HORIZON}, {steps} "
              f"steps, median solve {result['solve_ms']:.2f} ms")
        print(f"  distance to the moving goal: {result['start_error']:.2f} m at the start, "
              f"{result['tracking_error']:.3f} m mean (max {result['max_tracking_error']:.3f}) "
              f"over the second half; closest to the road edge {result['road_margin']:.2f} m; "
              f"fallbacks {result['fallbacks']}")
    return result


if __name__ == "__main__":
    main()
