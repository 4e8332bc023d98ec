"""One step for many robots (issue 16): ``PercentileMPC.solve_batch`` and ``act`` on a vector
env's batch give what a loop of single calls gives, with the same generator."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import nmpc_gap.envs  # noqa: F401  (registers the environment)
from nmpc_gap import MPCConfig, PercentileMPC, sample_scene
from nmpc_gap.arena.observations import split_batch
from nmpc_gap.arena.waypoint import numba_kernels

KERNELS = ["numpy"] + (["numba"] if numba_kernels() is not None else [])


def robots(size: int, seed: int):
    """States across the arena (some at W's corner: a clipped annulus), scenes and others."""
    g = np.random.default_rng(seed)
    scenes, states, others = [], [], []
    while len(states) < size:
        scene = sample_scene(int(g.integers(1 << 30)), n_others=2)
        p = g.uniform([-1.6, -1.2], [1.6, 1.2]) if len(states) % 4 else np.array([1.58, 1.18])
        if scene.in_obstacle(p[None])[0]:
            continue
        scenes.append(scene)
        states.append([*p, g.uniform(-3, 3)])
        others.append(p + g.uniform(-0.3, 0.3, (2, 2)))  # close: some steps fall back
    return np.array(states), scenes, others


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("prediction", ["static", "constant_velocity"])
@pytest.mark.parametrize("parallel", [False, True])
def test_solve_batch_equals_a_loop_of_solve(kernel, prediction, parallel):
    cfg = MPCConfig(others_prediction=prediction)
    X, scenes, others = robots(24, seed=5)
    vel = [np.full((2, 2), 0.1)] * len(X)
    batch = PercentileMPC(cfg, kernel=kernel, batch_parallel=parallel).solve_batch(
        X, scenes, others, rng=7, others_velocity=vel)
    single = PercentileMPC(cfg, kernel=kernel)
    g = np.random.default_rng(7)
    loop = [single.solve(X[i], scenes[i], others[i], rng=g, others_velocity=vel[i])
            for i in range(len(X))]
    assert any(s.fallback for s in loop) and not all(s.fallback for s in loop)
    for a, b in zip(batch, loop, strict=True):
        np.testing.assert_array_equal(a.result.samples, b.result.samples)
        np.testing.assert_array_equal(a.result.costs, b.result.costs)
        np.testing.assert_array_equal(a.waypoint, b.waypoint)
        np.testing.assert_array_equal(a.control, b.control)
        assert (a.cost, a.feasible, a.fallback) == (b.cost, b.feasible, b.fallback)


@pytest.mark.parametrize("line_of_sight", [True, False])
def test_solve_batch_with_ragged_others_and_goal_ties(line_of_sight):
    """Robots with 0, 1 or 3 others (padded in the batch), at rest or as (m, 3) poses, and
    robots inside goal cells, where many samples tie at S = 0."""
    cfg = MPCConfig(line_of_sight=line_of_sight)
    g = np.random.default_rng(11)
    X, scenes, others = [], [], []
    for b in range(18):
        scene = sample_scene(400 + b, n_others=3)
        p = np.array(scene.cell_center(*scene.goals[0])) + g.uniform(-0.05, 0.05, 2)
        X.append([*p, g.uniform(-3, 3)])
        scenes.append(scene)
        m = (0, 1, 3)[b % 3]
        o = np.array(scene.others, dtype=float)[:m]
        others.append(o if b % 2 else o[:, :2])
    batch = PercentileMPC(cfg).solve_batch(X, scenes, others, rng=2)
    single = PercentileMPC(cfg)
    gen = np.random.default_rng(2)
    loop = [single.solve(X[i], scenes[i], others[i], rng=gen) for i in range(len(X))]
    ties = 0
    for a, b in zip(batch, loop, strict=True):
        np.testing.assert_array_equal(a.result.costs, b.result.costs)
        assert a.result.index == b.result.index
        np.testing.assert_array_equal(a.control, b.control)
        ties += int(np.count_nonzero(b.result.costs == b.cost) > 1)
    assert ties >= 10
    same_m = [o[:1, :2] for o in others]  # one stacked array: the vectorised check
    same_m[4] = np.array([[np.nan, 0.0]])
    with pytest.raises(ValueError, match="others must be finite"):
        PercentileMPC(cfg).solve_batch(X, scenes, same_m, rng=2)


def test_solve_batch_with_one_scene_and_bad_input():
    scene = sample_scene(0)
    mpc = PercentileMPC(rng=0)
    X = np.array([scene.agent, scene.agent])
    sols = mpc.solve_batch(X, scene)
    assert len(sols) == 2 and mpc.last_solution is sols[-1]
    with pytest.raises(ValueError, match=r"states must be a \(B, 3\) batch of poses, got shape"):
        mpc.solve_batch(X[0], scene)
    with pytest.raises(ValueError, match=r"others must have one entry per robot \(2\), got 1"):
        mpc.solve_batch(X, scene, others=[scene.other_positions])
    assert mpc.solve_batch(np.empty((0, 3)), []) == []


def test_act_on_a_vector_env_equals_a_loop_of_single_acts():
    vec = gym.make_vec("nmpc_gap/UnicycleGrid-v0", num_envs=8, vectorization_mode="sync")
    obs, info = vec.reset(seed=3)
    a, b = PercentileMPC(rng=1), PercentileMPC(rng=1)
    for _ in range(40):  # episodes end and reset inside: masks in info change
        ca = a.act(obs, info)
        cb = np.array([b.act(o, i) for o, i in split_batch(obs, info, 8)])
        np.testing.assert_array_equal(ca, cb)
        obs, _, _, _, info = vec.step(ca)
    vec.close()


def test_a_step_record_is_the_dataclass_it_would_be():
    import dataclasses

    from nmpc_gap.mpc.solution import MPCSolution

    sol = PercentileMPC(rng=0).solve(sample_scene(0).agent, sample_scene(0))
    fields = {f.name: getattr(sol, f.name) for f in dataclasses.fields(MPCSolution)}
    built = MPCSolution(**fields)
    assert vars(sol).keys() == vars(built).keys()
    assert all(getattr(sol, k) is getattr(built, k) for k in fields)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sol.cost = 1.0
