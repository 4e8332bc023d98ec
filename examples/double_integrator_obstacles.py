"""A double integrator steered around circular obstacles by a sampled waypoint (as in the paper).

The decision is a waypoint ``w`` in a box around the robot (a state-dependent ``space(x)``), a
PD ``policy`` tracks it over the horizon, the constraint keeps every predicted position clear
of the circles (given per step in ``params``, so they may move) and the cost is the predicted
distance to the goal: eq. NMPC-A with the paper's Lyapunov controller swapped for a PD law.

Run: ``python examples/double_integrator_obstacles.py``.
"""

from __future__ import annotations

import time

import numpy as np

from nmpc_gap import SamplingMPC
from nmpc_gap.families.double_integrator import (  # the model, shared
    MARGIN,  # noqa: F401 - the clearance kept from each circle (tests read it here)
    around,
    clearance,
    double_integrator,
    pd_to_waypoint,
)

HORIZON = 10  # steps
GOAL = np.array([4.0, 0.0])
OBSTACLES = {"centres": np.array([[1.5, 0.1], [2.6, -0.5], [3.0, 0.7]]),
             "radii": np.array([0.45, 0.35, 0.35])}


def cost(traj, Z):
    """Predicted distance to the goal at the end of the horizon, plus a little on the way."""
    d = np.linalg.norm(traj[:, 1:, :2] - GOAL, axis=2)
    return d[:, -1] + 0.1 * d.mean(axis=1)


def main(steps=120, n_samples=300, seed=0, verbose=True):
    mpc = SamplingMPC(
        double_integrator, cost, around, horizon=HORIZON, constraints=[clearance],
        policy=pd_to_waypoint, n_samples=n_samples, rng=seed, nx=4, nu=2,
        params=OBSTACLES, identity="double-integrator-example",
    )
    x = np.array([0.0, 0.0, 0.0, 0.0])
    times, fallbacks, closest = [], 0, np.inf
    while len(times) < steps and np.linalg.norm(x[:2] - GOAL) >= 0.05:
        t0 = time.perf_counter()
        sol = mpc.solve(x)  # or mpc.solve(x, params={...}) with this step's obstacles
        times.append(time.perf_counter() - t0)
        fallbacks += sol.fallback
        x = double_integrator(x[None, :], sol.control[None, :])[0]
        gap = np.linalg.norm(x[:2] - OBSTACLES["centres"], axis=1) - OBSTACLES["radii"]
        closest = min(closest, float(gap.min()))
    result = {
        "reached": bool(np.linalg.norm(x[:2] - GOAL) < 0.05),
        "steps": len(times),
        "distance": float(np.linalg.norm(x[:2] - GOAL)),
        "closest_obstacle": closest,
        "fallbacks": int(fallbacks),
        "solve_ms": 1e3 * float(np.median(times)),
    }
    if verbose:
        print(f"double integrator, waypoint + PD policy: N_p = {n_samples}, H = {HORIZON}, "
              f"median solve {result['solve_ms']:.2f} ms")
        reached = "reached" if result["reached"] else "not reached"
        print(f"  goal {reached} after {result['steps']} steps (distance "
              f"{result['distance']:.3f} m), closest approach to an obstacle {closest:.3f} m, "
              f"fallbacks {result['fallbacks']}")
    return result


if __name__ == "__main__":
    main()
