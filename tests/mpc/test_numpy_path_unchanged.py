"""The numpy path of the waypoint MPC gives the numbers it gave before it was made faster.

``data/numpy_path_digests.json`` was written by ``python tests/mpc/test_numpy_path_unchanged.py``
with the code before the numpy path's speed-up (commit af63cb6): SHA-256 digests of whole MPC
steps with ``kernel="numpy"`` (the line-of-sight rule, constant-velocity others, a longer
horizon and a wider annulus: the cases the paper-problem regression of
``test_waypoint_regression.py`` does not cover) and of the functions that path calls
(``Scene.in_obstacle`` / ``in_goal`` / ``in_workspace``, ``barrier``, ``probe_indices``,
``DistanceField``, ``lyapunov_rollout``, ``Annulus.sample``) on points on and beside cell lines
and the workspace's edges, on several grid shapes. Every digest must be reproduced bit for bit
(values, dtype and shape).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from nmpc_gap import MPCConfig, PercentileMPC, sample_scene
from nmpc_gap.arena import grid
from nmpc_gap.arena.distance_field import distance_field
from nmpc_gap.arena.scene import Scene, barrier
from nmpc_gap.arena.unicycle import lyapunov_rollout
from nmpc_gap.certify.spaces import Annulus

DATA = Path(__file__).parent / "data" / "numpy_path_digests.json"
CONFIGS = {
    "line_of_sight": {},
    "line_of_sight_cv": {"others_prediction": "constant_velocity"},
    "paper_long": {"line_of_sight": False, "horizon": 9, "r_min": 0.0, "r_max": 0.45},
}


def digest(a) -> str:
    a = np.asarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def steps():
    """``(scene, state, others, velocity, seed)`` of the recorded MPC steps."""
    g = np.random.default_rng(515)
    k = 0
    for s in range(24):
        scene = sample_scene(3000 + s, n_others=s % 4)
        n = 0
        while n < 4:
            p = g.uniform([-1.6, -1.2], [1.6, 1.2])
            if s % 3 == 0:  # hug the workspace's edge
                p = np.clip(p * 1.1, [-1.6, -1.2], [1.6, 1.2])
            if scene.in_obstacle(p[None])[0]:
                continue
            others = scene.other_positions.copy()
            if len(others) and n % 2 == 0:  # an agent near the robot: the barrier is active
                others[0] = p + g.uniform(-0.25, 0.25, 2)
            vel = g.uniform(-0.2, 0.2, others.shape)
            yield scene, np.array([*p, g.uniform(-np.pi, np.pi)]), others, vel, k
            n += 1
            k += 1


def edge_points(shape, g, n=300) -> np.ndarray:
    """Points on cell lines and W's edges, beside them by less and more than the tolerance,
    outside W and far away, and random ones."""
    w, h = grid.cell_size(shape)
    P = g.uniform([-1.8, -1.4], [1.8, 1.4], (n, 2))
    k = n // 6
    P[:k, 0] = -1.6 + np.round((P[:k, 0] + 1.6) / w) * w
    P[k:2 * k, 1] = -1.2 + np.round((P[k:2 * k, 1] + 1.2) / h) * h
    P[2 * k:3 * k] = [-1.6, -1.2] + np.round((P[2 * k:3 * k] + [1.6, 1.2]) / [w, h]) * [w, h]
    P[:3 * k] += g.choice([0.0, 5e-10, -5e-10, 2e-9, -2e-9, 1e-15], (3 * k, 2))
    P[3 * k:3 * k + 8] = [[-1.6, -1.2], [1.6, 1.2], [-1.6, 1.2], [1.6, -1.2], [0.0, 1.2],
                          [1.6, 0.0], [40.0, -3.0], [-1e3, 1e3]]
    return P


def record() -> dict:
    out: dict = {}
    for name, kw in CONFIGS.items():
        mpc = PercentileMPC(MPCConfig(**kw), kernel="numpy")
        rows = []
        for scene, state, others, vel, k in steps():
            sol = mpc.solve(state, scene, others, rng=k, others_velocity=vel)
            rows.append([digest(sol.result.samples), digest(sol.result.costs),
                         int(sol.result.index), digest(sol.control), bool(sol.feasible)])
        out[name] = rows
    g = np.random.default_rng(77)
    units = {}
    for shape in ((5, 8), (3, 7), (6, 5)):
        for s in range(3):
            cells = g.permutation(shape[0] * shape[1])
            n_obs = int(g.integers(1, cells.size - 1))
            scene = Scene(obstacles=[divmod(int(c), shape[1]) for c in cells[:n_obs]],
                          goals=[divmod(int(cells[n_obs]), shape[1])], agent=(0.0, 0.0, 0.0),
                          grid_shape=shape)
            P = edge_points(shape, g)
            O = g.uniform([-1.6, -1.2], [1.6, 1.2], (3, 2))
            R = P[:240].reshape(4, 60, 2)
            key = f"{shape[0]}x{shape[1]}-{s}"
            units[key] = [
                digest(scene.in_obstacle(P)), digest(scene.in_obstacle(R)),
                digest(scene.in_obstacle(P[5])), digest(scene.in_goal(P)),
                digest(scene.in_workspace(P)), digest(scene.in_workspace(R)),
                *map(digest, grid.probe_indices(R, shape)),
                digest(barrier(P, scene, O)), digest(barrier(P, scene, np.empty((0, 2)))),
                digest(barrier(R, scene, g.uniform(-1, 1, (4, 1, 2, 2)), 0.1)),
                digest(barrier(P[3], scene, O)),
            ]
    for k in range(4):
        scene = sample_scene(k)
        f = distance_field(scene)
        P = edge_points((5, 8), g)
        x0 = np.array([*g.uniform(-1.5, 1.5, 2), g.uniform(-7, 7)])
        units[f"field-{k}"] = [digest(f(P)), digest(f(P.reshape(10, 30, 2))), digest(f(P[2])),
                               digest(lyapunov_rollout(x0, P[:50], 6, dt=0.05)),
                               digest(lyapunov_rollout(x0, P[:1], 1))]
    for k in range(12):
        c = g.uniform([-1.7, -1.3], [1.7, 1.3])
        lo, hi = np.array([-1.6, -1.2]), np.array([1.6, 1.2])
        units[f"annulus-{k}"] = [digest(Annulus(c, 0.05, 0.3, (lo, hi)).sample(300, k)),
                                 digest(Annulus(c, 0.0, 0.2).sample(77, k))]
    out["units"] = units
    return out


@pytest.fixture(scope="module")
def now() -> dict:
    return record()


@pytest.mark.parametrize("name", [*CONFIGS, "units"])
def test_numpy_path_reproduces_the_recorded_digests(name, now):
    recorded = json.loads(DATA.read_text())
    assert now[name] == recorded[name]


if __name__ == "__main__":  # re-record (only from the code the digests describe)
    DATA.write_text(json.dumps(record(), indent=0))
