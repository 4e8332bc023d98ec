"""The waypoint MPC's results are those of the 0.1 implementation (issue 16: faster, same answers).

``data/waypoint_regression.json`` was written by ``python tests/mpc/test_waypoint_regression.py``
at commit 04614b6, before the step was rewritten for speed. For 640 steps -- random free states
across the arena (near walls, obstacles and the other robots too), both predictions of the
others, the clipped and the unclipped annulus -- it holds the SHA-256 of the sampled waypoints
and of their costs, the chosen index and the control. Every kernel must reproduce them bit for
bit with ``line_of_sight=False`` (the paper's problem, the only one 0.1 had).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from nmpc_gap import MPCConfig, PercentileMPC, sample_scene
from nmpc_gap.arena.waypoint import numba_kernels

DATA = Path(__file__).parent / "data" / "waypoint_regression.json"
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


def digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a, dtype=float).tobytes()).hexdigest()


def record(kernel: str) -> list[dict]:
    out = []
    mpcs = {p: PercentileMPC(paper_config(others_prediction=p), kernel=kernel)
            for p in ("static", "constant_velocity")}
    for scene, state, others, vel, prediction, k in cases():
        sol = mpcs[prediction].solve(state, scene, others, rng=k, others_velocity=vel)
        out.append({
            "samples": digest(sol.result.samples), "costs": digest(sol.result.costs),
            "index": int(sol.result.index), "control": sol.control.tolist(),
            "feasible": bool(sol.feasible),
        })
    return out


@pytest.mark.parametrize("kernel", KERNELS)
def test_steps_equal_the_recorded_0_1_steps(kernel):
    expected = json.loads(DATA.read_text())
    got = record(kernel)
    assert len(got) == len(expected) == 320
    bad = [i for i, (a, b) in enumerate(zip(got, expected, strict=True)) if a != b]
    assert not bad, f"{len(bad)} steps differ from 0.1, first {bad[:5]}: {got[bad[0]]}"


def test_the_recorded_steps_cover_the_hard_cases():
    expected = json.loads(DATA.read_text())
    feasible = [e["feasible"] for e in expected]
    assert 0 < feasible.count(False) < len(feasible)  # some steps fall back


if __name__ == "__main__":  # regenerate (only on purpose: the file pins 0.1's answers)
    DATA.write_text(json.dumps(record("numpy"), indent=0) + "\n")
