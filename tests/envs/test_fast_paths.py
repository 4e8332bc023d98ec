"""The environment's float-by-float arena queries and the compiled distance-field build give the
numbers of the numpy functions they stand in for (issue 16)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nmpc_gap.arena.distance_field import DistanceField, distance_field
from nmpc_gap.arena.scene import Scene, SceneDistribution, barrier, nearest_distance
from nmpc_gap.arena.unicycle import TWO_PI, wrap_angle
from nmpc_gap.envs.arena_queries import (
    ArrayQueries,
    GridQueries,
    agent_collision,
    nearest,
    queries_for,
    wrap_heading,
)
from nmpc_gap.envs.unicycle_grid import UnicycleGridEnv

SQUEEZE = Scene(obstacles=((1, 1), (2, 2), (3, 3), (2, 4), (0, 5)), goals=((4, 7),),
                agent=(-1.5, -1.1, 0.0), others=((1.0, -1.0, 0.0),))
"""Obstacles touching at corners (squeeze corners) and a corner of W."""


def _scenes(n: int) -> list[Scene]:
    rng = np.random.default_rng(7)
    dists = [SceneDistribution(), SceneDistribution(n_obstacles=20, n_goals=1),
             SceneDistribution(n_obstacles=0, n_goals=1, n_others=2),
             SceneDistribution(n_obstacles=28, n_goals=4, n_others=0)]
    return [SQUEEZE] + [dists[k % len(dists)].sample(rng) for k in range(n)]


def _points(rng: np.random.Generator, scene: Scene, n: int) -> np.ndarray:
    """Random points of W and a margin around it, plus cell lines and their +-1e-9 and
    +-1e-12 neighbours (the edge conventions' tolerance)."""
    pts = [rng.uniform([-1.8, -1.4], [1.8, 1.4], size=(n, 2))]
    xs = -1.6 + 0.4 * np.arange(9)
    ys = -1.2 + 0.48 * np.arange(6)
    for eps in (0.0, 1e-9, -1e-9, 1e-12, -1e-12, 2e-9):
        lines_x = np.column_stack([rng.choice(xs, n) + eps, rng.uniform(-1.3, 1.3, n)])
        lines_y = np.column_stack([rng.uniform(-1.7, 1.7, n), rng.choice(ys, n) + eps])
        corners = np.column_stack([rng.choice(xs, n) + eps, rng.choice(ys, n) - eps])
        pts += [lines_x, lines_y, corners]
    return np.concatenate(pts)


@pytest.mark.parametrize("index", range(9))
def test_grid_queries_equal_the_numpy_functions(index):
    scene = _scenes(8)[index]
    field = distance_field(scene)
    q = queries_for(scene, field)
    assert isinstance(q, GridQueries)
    rng = np.random.default_rng(index)
    P = _points(rng, scene, 300)
    others = rng.uniform([-1.6, -1.2], [1.6, 1.2], size=(3, 2))
    rows = [[*o, 0.0] for o in others.tolist()]
    inside, obstacle, goal = scene.in_workspace(P), scene.in_obstacle(P), scene.in_goal(P)
    S = field(P)
    h = barrier(P, scene, others)
    for k, (x, y) in enumerate(P.tolist()):
        assert q.locate(x, y) == (bool(inside[k]), bool(obstacle[k]), bool(goal[k])), (x, y)
        assert q.free(x, y) == (bool(inside[k]) and not bool(obstacle[k]))
        assert q.distance(x, y) == S[k]  # bit for bit
        near = nearest(x, y, rows)
        assert near == nearest_distance(np.array([x, y, 0.0]), others)
        assert q.barrier(x, y, rows, near, bool(obstacle[k] or not inside[k])) == h[k]
    near = nearest(0.0, 0.0, [])
    assert near == math.inf
    blocked = bool(scene.in_obstacle([[0.0, 0.0]])[0])
    assert q.barrier(0.0, 0.0, [], near, blocked) == barrier([[0.0, 0.0]], scene,
                                                             np.zeros((0, 2)))[0]


def test_queries_of_a_scene_with_other_radii_use_numpy_and_the_radii():
    scene = Scene(obstacles=((2, 4),), goals=((0, 0),), agent=(0.0, 0.5, 0.0),
                  others=((0.2, 0.5, 0.0),), other_radii=(0.2,))
    q = queries_for(scene, distance_field(scene))
    assert type(q) is ArrayQueries
    others = [[0.2, 0.5, 0.0]]
    near = nearest(0.0, 0.5, others)
    assert agent_collision(q, 0.0, 0.5, others, near)  # 0.2 < 0.055 + 0.2
    assert not agent_collision(q, -0.3, 0.5, others, nearest(-0.3, 0.5, others))
    assert q.barrier(0.0, 0.5, others, near, False) == barrier(
        [[0.0, 0.5]], scene, np.array([[0.2, 0.5]]))[0]
    assert q.distance(0.3, 0.1) == distance_field(scene)([[0.3, 0.1]])[0]


def test_wrap_is_wrap_angle():
    rng = np.random.default_rng(3)
    theta = np.concatenate([rng.uniform(-30, 30, 20000), -rng.uniform(0, 1e-15, 100),
                            [0.0, -0.0, TWO_PI, -TWO_PI, 3 * TWO_PI, np.nextafter(TWO_PI, 0)]])
    got = np.array([wrap_heading(t) for t in theta.tolist()])
    want = wrap_angle(theta)
    assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want))


def test_headings_just_below_two_pi_are_observed_as_zero():
    """The float64 -> float32 threshold: the float32 observation of a heading is 0 exactly
    when the cast would give float32(2 pi), as with the cast of the whole array."""
    env = UnicycleGridEnv(n_others=0)
    env.reset(seed=0)
    top = float(np.float32(TWO_PI))
    for h in np.linspace(np.float32(TWO_PI) - 1e-5, TWO_PI, 2001)[:-1].tolist() + [
            np.nextafter(TWO_PI, 0.0), float(np.nextafter(np.float32(top), np.float32(0)))]:
        observed = np.array(env._pose_observation([0.0, 0.0, h]), dtype=np.float32)[2]
        cast = np.float32(h)
        assert observed == (np.float32(0.0) if cast >= np.float32(TWO_PI) else cast), h


@pytest.mark.parametrize("compiled", [True, False])
def test_distance_field_builds_are_identical(compiled):
    """The compiled build (numba) and the numpy / scipy build give the same lattice values."""
    if compiled:
        pytest.importorskip("numba")
    for scene in _scenes(60):
        a = DistanceField.from_scene(scene, compiled=compiled)
        b = DistanceField.from_scene(scene, compiled=False)
        cached = distance_field(scene)
        for other in (b, cached):
            assert np.array_equal(a.values, other.values)
            assert np.array_equal(a.reachable, other.reachable)
            assert a.unreachable_value == other.unreachable_value
        assert not a.values.flags.writeable and np.all(np.isfinite(a.values))


def test_distance_field_compiled_argument_is_checked():
    with pytest.raises(ValueError, match="compiled must be None, True or False, got 'yes'"):
        DistanceField.from_scene(SQUEEZE, compiled="yes")


def test_goal_connected_is_the_label_test_of_scene_sampling():
    """SceneDistribution's rule (3) without scipy.ndimage.label: the same answer."""
    from scipy import ndimage

    from nmpc_gap.arena.scene_fields import goal_connected

    rng = np.random.default_rng(11)
    answers = set()
    for _ in range(3000):
        rows, cols = int(rng.integers(1, 7)), int(rng.integers(1, 9))
        kind = rng.choice(3, size=rows * cols, p=[0.5, 0.4, 0.1])
        free = np.flatnonzero(kind == 0)
        if free.size == 0:
            continue
        start = int(rng.choice(free))
        labels, _ = ndimage.label((kind != 1).reshape(rows, cols))
        want = bool(np.any(labels.reshape(-1)[kind == 2] == labels.reshape(-1)[start]))
        assert goal_connected(kind.tolist(), start, rows, cols) == want
        answers.add(want)
    assert answers == {True, False}
