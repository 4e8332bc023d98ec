"""The numpy path of the waypoint MPC gives the numbers it gave before it was made faster.

``data/numpy_path_reference.npz`` holds what the code before the numpy path's speed-up (commit
af63cb6) returned: whole MPC steps with ``kernel="numpy"`` (the line-of-sight rule,
constant-velocity others, a longer horizon and a wider annulus: the cases the paper-problem
regression of ``test_waypoint_regression.py`` does not cover) and the functions that path calls
(``Scene.in_obstacle`` / ``in_goal`` / ``in_workspace``, ``barrier``, ``probe_indices``,
``DistanceField``, ``lyapunov_rollout``, ``Annulus.sample``) on points on and beside cell lines
and the workspace's edges, on several grid shapes. It was first recorded as SHA-256 digests and
re-recorded as values (``python tests/mpc/test_numpy_path_unchanged.py``) by code that
reproduced every digest. The comparison (see ``tests/golden.py``):

- dtypes and shapes exactly; booleans and integers (the predicates, ``probe_indices``, the
  chosen index, feasibility) exactly: the predicates compare coordinates after a subtraction and
  a division, correctly rounded on every IEEE CPU;
- the functions' floats within ``UNIT_RTOL = UNIT_ATOL = 1e-12`` (m): a few operations each
  (``sin``/``cos``/``sqrt`` of the annulus and the rollout, whose numpy SIMD kernels differ by a
  few ulp between CPUs; a field value is a sum of lattice-edge lengths, ~1e-14 relative);
- the MPC steps' samples, costs and controls within ``STEP_RTOL = STEP_ATOL = 1e-9``: a cost is a
  rollout over the horizon (up to 9 unicycle steps of ``sin``/``cos``), field and barrier look-ups
  and weighted sums, so an ulp-level change of a pose can grow by the weights and the field's
  slope to ~1e-12; 1e-9 keeps three orders of margin and is far below any change of the problem;
- a chosen index that differs only at a near tie (the recorded costs at both indices differ by
  no more than the tolerance) is counted, at most ``MAX_NEAR_TIES`` per configuration, and its
  control is not compared.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from nmpc_gap import MPCConfig, PercentileMPC, sample_scene
from nmpc_gap.arena import grid
from nmpc_gap.arena.distance_field import distance_field
from nmpc_gap.arena.scene import Scene, barrier
from nmpc_gap.arena.unicycle import lyapunov_rollout
from nmpc_gap.certify.spaces import Annulus

if __name__ == "__main__":  # run as a script: golden.py sits in tests/
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from golden import assert_close, assert_steps_close  # noqa: E402

pytestmark = pytest.mark.golden

DATA = Path(__file__).parent / "data" / "numpy_path_reference.npz"
UNIT_RTOL = UNIT_ATOL = 1e-12
STEP_RTOL = STEP_ATOL = 1e-9
MAX_NEAR_TIES = 2
CONFIGS = {
    "line_of_sight": {},
    "line_of_sight_cv": {"others_prediction": "constant_velocity"},
    "paper_long": {"line_of_sight": False, "horizon": 9, "r_min": 0.0, "r_max": 0.45},
}


def value(a) -> np.ndarray:
    """What is recorded of an output: a copy of its value."""
    return np.array(a, copy=True)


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
        rows: dict[str, list] = {k: [] for k in ("samples", "costs", "index", "control",
                                                 "feasible")}
        for scene, state, others, vel, k in steps():
            sol = mpc.solve(state, scene, others, rng=k, others_velocity=vel)
            rows["samples"].append(sol.result.samples)
            rows["costs"].append(sol.result.costs)
            rows["index"].append(int(sol.result.index))
            rows["control"].append(sol.control)
            rows["feasible"].append(bool(sol.feasible))
        out.update({f"{name}/{k}": np.array(v) for k, v in rows.items()})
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
                value(scene.in_obstacle(P)), value(scene.in_obstacle(R)),
                value(scene.in_obstacle(P[5])), value(scene.in_goal(P)),
                value(scene.in_workspace(P)), value(scene.in_workspace(R)),
                *map(value, grid.probe_indices(R, shape)),
                value(barrier(P, scene, O)), value(barrier(P, scene, np.empty((0, 2)))),
                value(barrier(R, scene, g.uniform(-1, 1, (4, 1, 2, 2)), 0.1)),
                value(barrier(P[3], scene, O)),
            ]
    for k in range(4):
        scene = sample_scene(k)
        f = distance_field(scene)
        P = edge_points((5, 8), g)
        x0 = np.array([*g.uniform(-1.5, 1.5, 2), g.uniform(-7, 7)])
        units[f"field-{k}"] = [value(f(P)), value(f(P.reshape(10, 30, 2))), value(f(P[2])),
                               value(lyapunov_rollout(x0, P[:50], 6, dt=0.05)),
                               value(lyapunov_rollout(x0, P[:1], 1))]
    for k in range(12):
        c = g.uniform([-1.7, -1.3], [1.7, 1.3])
        lo, hi = np.array([-1.6, -1.2]), np.array([1.6, 1.2])
        units[f"annulus-{k}"] = [value(Annulus(c, 0.05, 0.3, (lo, hi)).sample(300, k)),
                                 value(Annulus(c, 0.0, 0.2).sample(77, k))]
    for key, values in units.items():
        out.update({f"units/{key}/{i}": v for i, v in enumerate(values)})
    return out


@pytest.fixture(scope="module")
def now() -> dict:
    return record()


@pytest.fixture(scope="module")
def recorded() -> dict:
    with np.load(DATA) as data:
        return {k: data[k] for k in data.files}


def test_fixture_covers_every_output(now, recorded):
    assert sorted(now) == sorted(recorded)


@pytest.mark.parametrize("name", [*CONFIGS, "units"])
def test_numpy_path_reproduces_the_recorded_values(name, now, recorded):
    keys = [k for k in recorded if k.startswith(name + "/")]
    assert keys
    for key in keys:
        assert now[key].dtype == recorded[key].dtype, key
    if name == "units":
        for key in keys:
            assert_close(now[key], recorded[key], rtol=UNIT_RTOL, atol=UNIT_ATOL, what=key)
        return
    got = {k.split("/")[1]: now[k] for k in keys}
    want = {k.split("/")[1]: recorded[k] for k in keys}
    assert_steps_close(got, want, rtol=STEP_RTOL, atol=STEP_ATOL,
                       max_near_ties=MAX_NEAR_TIES, what=name)


if __name__ == "__main__":  # re-record (only from the code the values describe)
    np.savez_compressed(DATA, **record())
    print(f"wrote {DATA} ({DATA.stat().st_size} bytes)")
