"""The shipped MuJoCo family in closed loop: a planar arm reaching around an obstacle.

``SamplingMPC(rollout=MujocoRollout(...))`` plans over 300 sampled control sequences per step;
MuJoCo's ``mj_step`` is the robot (0.01 s), the controller runs every 5 steps (20 Hz). Prints
each episode's outcome (reached, contacts, mean distance, solve time) and, where a GL context
exists (try ``MUJOCO_GL=egl``), writes a GIF of the first episode.

    MUJOCO_GL=egl python examples/mujoco_arm_closed_loop.py --episodes 3 --gif arm.gif
"""

from __future__ import annotations

import argparse

import numpy as np

from nmpc_gap.mujoco import ArmObstacleFamily
from nmpc_gap.mujoco.closed_loop import gl_available, render_gif, run_closed_loop


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gif", default=None, help="GIF path for the first episode")
    args = ap.parse_args()
    family = ArmObstacleFamily(nthread=2)
    model = family.rollout().model
    for ep in range(args.episodes):
        x0, params = family.scenario(np.random.default_rng([args.seed, ep]))
        mpc = family.controller(300, rng=np.random.default_rng([args.seed, ep, 1]))
        res = run_closed_loop(lambda x, p, mpc=mpc: mpc.solve(x, params=p).control, model, x0,
                              params,
                              steps_per_control=family.steps_per_control,
                              record_frames=args.gif is not None and ep == 0)
        print(f"episode {ep}: reached={res.reached} contacts={res.max_contacts} "
              f"steps={len(res.distances)} final distance={res.distances[-1]:.3f} m "
              f"solve={1e3 * np.median(res.solve_seconds):.1f} ms (median)")
        if args.gif and ep == 0:
            ok, why = gl_available()
            if ok:
                print("GIF:", render_gif(model, x0, params, res.frames_qpos, args.gif))
            else:
                print("GIF skipped:", why)


if __name__ == "__main__":
    main()
