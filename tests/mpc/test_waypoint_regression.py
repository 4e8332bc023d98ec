"""The waypoint MPC's results are those of the 0.1 implementation (issue 16: faster, same answers).

``data/waypoint_regression.npz`` holds, for 320 steps -- random free states across the arena
(near walls, obstacles and the other robots too), both predictions of the others, the clipped
and the unclipped annulus -- the sampled waypoints and their costs, the chosen index, the
control and feasibility, as the 0.1 implementation (commit 04614b6, before the step was
rewritten for speed) computed them: first recorded as SHA-256 digests on an AVX-512 machine,
re-recorded as values (``python tests/mpc/test_waypoint_regression.py``) by code that reproduced
every digest. Every kernel must reproduce them with ``line_of_sight=False`` (the paper's problem,
the only one 0.1 had):

- samples, costs and controls within ``RTOL = ATOL = 1e-9`` (m, m/s, rad/s; the cost's units):
  a cost is a rollout of the unicycle over the horizon (``sin``/``cos``, whose numpy SIMD kernels
  differ by a few ulp between CPUs; the compiled kernel has its own libm calls), field and
  barrier look-ups and weighted sums, so an ulp-level pose change grows to ~1e-12 at most;
  1e-9 keeps three orders of margin and is far below any change of the problem;
- feasibility and the chosen index exactly, except a near tie (the recorded costs at both
  indices differ by no more than the tolerance; counted, at most ``MAX_NEAR_TIES``), whose
  control is then not compared.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from nmpc_gap import MPCConfig, PercentileMPC, sample_scene
from nmpc_gap.arena.waypoint import numba_kernels

if __name__ == "__main__":  # run as a script: golden.py sits in tests/
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from golden import assert_steps_close  # noqa: E402

pytestmark = pytest.mark.golden

DATA = Path(__file__).parent / "data" / "waypoint_regression.npz"
RTOL = ATOL = 1e-9
MAX_NEAR_TIES = 2
KERNELS = ["numpy"] + (["numba"] if numba_kernels() is not None else [])


def paper_config(**kw) -> MPCConfig:
    """The paper's problem (no line-of-sight rule, where the option exists)."""
    names = {f.name for f in dataclasses.fields(MPCConfig)}
    if "line_of_sight" in names:
        kw.setdefault("line_of_sight", False)
    return MPCConfig(**kw)


def cases():
    """``(scene, state, others, velocity, prediction, seed)`` for the regression steps."""
    g = np.random.default_rng(2026)
    k = 0
    for s in range(64):
        scene = sample_scene(1000 + s, n_others=1 + s % 3)
        m = len(scene.others)
        n = 0
        while n < 5:
            p = g.uniform([-1.6, -1.2], [1.6, 1.2])
            if s % 4 == 0:  # hug the workspace's edge
                p = np.clip(p * 1.1, [-1.6, -1.2], [1.6, 1.2])
            if scene.in_obstacle(p[None])[0]:
                continue
            state = np.array([*p, g.uniform(-np.pi, np.pi)])
            others = np.array(scene.other_positions, dtype=float).reshape(m, 2)
            if n % 2 == 0:  # an agent near the robot: the barrier is active
                others[0] = p + g.uniform(-0.25, 0.25, 2)
            vel = g.uniform(-0.2, 0.2, (m, 2))
            prediction = "constant_velocity" if n % 3 == 1 else "static"
            yield scene, state, others, vel, prediction, k
            n += 1
            k += 1


def record(kernel: str) -> dict[str, np.ndarray]:
    rows: dict[str, list] = {k: [] for k in ("samples", "costs", "index", "control", "feasible")}
    mpcs = {p: PercentileMPC(paper_config(others_prediction=p), kernel=kernel)
            for p in ("static", "constant_velocity")}
    for scene, state, others, vel, prediction, k in cases():
        sol = mpcs[prediction].solve(state, scene, others, rng=k, others_velocity=vel)
        rows["samples"].append(np.asarray(sol.result.samples, dtype=float))
        rows["costs"].append(np.asarray(sol.result.costs, dtype=float))
        rows["index"].append(int(sol.result.index))
        rows["control"].append(np.asarray(sol.control, dtype=float))
        rows["feasible"].append(bool(sol.feasible))
    return {k: np.array(v) for k, v in rows.items()}


def _recorded() -> dict[str, np.ndarray]:
    with np.load(DATA) as data:
        return {k: data[k] for k in data.files}


@pytest.mark.parametrize("kernel", KERNELS)
def test_steps_equal_the_recorded_0_1_steps(kernel):
    expected = _recorded()
    got = record(kernel)
    assert sorted(got) == sorted(expected)
    assert len(got["index"]) == len(expected["index"]) == 320
    assert_steps_close(got, expected, rtol=RTOL, atol=ATOL, max_near_ties=MAX_NEAR_TIES,
                       what=kernel)


def test_the_recorded_steps_cover_the_hard_cases():
    feasible = _recorded()["feasible"].tolist()
    assert 0 < feasible.count(False) < len(feasible)  # some steps fall back


if __name__ == "__main__":  # regenerate (only on purpose: the file pins 0.1's answers)
    np.savez_compressed(DATA, **record("numpy"))
    print(f"wrote {DATA} ({DATA.stat().st_size} bytes)")
