"""The paper's waypoint MPC in a control loop of your own: no Gymnasium, your simulator, 30 Hz.

A corridor (two walls of obstacle cells) leads to a goal cell; past its exit another robot, which
we move ourselves, patrols up and down across the way. Every 1/30 s (the model's step, 0.033 s)
the loop hands the MPC the robot's pose and the other robot's position and velocity, applies the
returned control to its own unicycle and moves the patrol. The MPC predicts the patrol at
constant velocity (``others_prediction="constant_velocity"``), so it waits for it to pass.

Run: ``python examples/waypoint_own_loop.py`` (``--realtime`` paces the loop at 30 Hz).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from nmpc_gap import MPCConfig, PercentileMPC, Scene, unicycle_step
from nmpc_gap.arena.unicycle import COLLISION_DISTANCE, DT

WALLS = tuple((row, col) for row in (1, 3) for col in range(2, 6))  # the corridor is row 2
CORRIDOR = Scene(obstacles=WALLS, goals=((2, 7),), agent=(-1.0, 0.0, 0.0))
PATROL_X, PATROL_SPEED, PATROL_Y = 1.0, 0.12, 0.95  # column 6's centre, m/s, turning points
PATROL_PHASE = 0.8  # it crosses the exit as the robot gets there: the robot waits


def patrol(t):
    """The other robot at time ``t``: position (2,) and velocity (2,), a triangle wave in y."""
    period = 4.0 * PATROL_Y / PATROL_SPEED
    phase = (t / period + PATROL_PHASE) % 1.0
    up = phase < 0.5
    y = -PATROL_Y + 4.0 * PATROL_Y * (phase if up else 1.0 - phase)
    return np.array([PATROL_X, y]), np.array([0.0, PATROL_SPEED if up else -PATROL_SPEED])


def main(steps=900, n_samples=300, seed=0, verbose=True, realtime=False):
    mpc = PercentileMPC(MPCConfig(n_samples=n_samples, others_prediction="constant_velocity"),
                        rng=seed)
    x = np.array(CORRIDOR.agent)
    times, fallbacks, closest, k = [], 0, np.inf, 0
    while k < steps and not CORRIDOR.in_goal(x[:2]):
        tick = time.perf_counter()
        other, velocity = patrol(k * DT)
        sol = mpc.solve(x, CORRIDOR, others=other[None], others_velocity=velocity[None])
        times.append(time.perf_counter() - tick)
        fallbacks += sol.fallback
        x = unicycle_step(x, sol.control)  # your robot (here: the model itself)
        k += 1
        closest = min(closest, float(np.linalg.norm(x[:2] - patrol(k * DT)[0])))
        if CORRIDOR.in_obstacle(x[:2]) or not CORRIDOR.in_workspace(x[:2]):
            break
        if realtime:
            time.sleep(max(0.0, DT - (time.perf_counter() - tick)))
    result = {
        "reached": bool(CORRIDOR.in_goal(x[:2])),
        "steps": k,
        "seconds": k * DT,
        "hit_wall": bool(CORRIDOR.in_obstacle(x[:2]) or not CORRIDOR.in_workspace(x[:2])),
        "closest_other": closest,
        "collided": bool(closest < COLLISION_DISTANCE),
        "fallbacks": int(fallbacks),
        "solve_ms": 1e3 * float(np.median(times)),
    }
    if verbose:
        print(f"waypoint MPC in an own 30 Hz loop: N_p = {n_samples}, median solve "
              f"{result['solve_ms']:.2f} ms, p95 {1e3 * np.percentile(times, 95):.2f} ms "
              f"(budget {1e3 * DT:.0f} ms)")
        print(f"  goal {'reached' if result['reached'] else 'not reached'} after {k} steps "
              f"({result['seconds']:.1f} s), closest approach to the patrol "
              f"{closest:.3f} m (collision below {COLLISION_DISTANCE} m), "
              f"fallbacks {result['fallbacks']}")
    return result


if __name__ == "__main__":
    main(realtime="--realtime" in sys.argv[1:])
