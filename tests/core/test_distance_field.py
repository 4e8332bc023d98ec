"""Shortest-path cost S(w) (eq. rob_NMPC): accuracy, edges, continuity."""

from __future__ import annotations

import numpy as np
import pytest

from nmpc_gap.arena.distance_field import DistanceField, distance_field, lattice_offsets
from nmpc_gap.arena.scene import Scene, sample_scene

LOW = np.array([-1.6, -1.2])
HIGH = np.array([1.6, 1.2])


def uniform(rng, n, low=LOW, high=HIGH):
    return rng.uniform(low, high, (n, 2))


def rect_distance(P, lo, hi):
    return np.linalg.norm(P - np.clip(P, lo, hi), axis=1)


def squeeze_corners(scene: Scene) -> np.ndarray:
    """Cell corners where two obstacles touch diagonally and the other two cells are open."""
    m = scene.obstacle_mask
    out = []
    for r in range(1, scene.rows):
        for c in range(1, scene.cols):
            ll, lh, hl, hh = m[r - 1, c - 1], m[r - 1, c], m[r, c - 1], m[r, c]
            if (ll and hh and not lh and not hl) or (lh and hl and not ll and not hh):
                out.append((-1.6 + 0.4 * c, -1.2 + 0.48 * r))
    return np.array(out).reshape(-1, 2)


def away_from(P: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Points of ``P`` outside the lattice squares (0.05 x 0.06) around ``corners``."""
    d = np.abs(P[:, None, :] - corners[None])
    return P[~np.any(np.all(d < [0.05, 0.06], axis=2), axis=1)]


@pytest.fixture(scope="module")
def open_field():
    # no obstacles, one goal cell (2, 3): x in [-0.4, 0], y in [-0.24, 0.24]
    scene = Scene(obstacles=(), goals=((2, 3),), agent=(1.0, 1.0, 0.0))
    return scene, DistanceField.from_scene(scene)


@pytest.fixture(scope="module")
def wall():
    # wall in col 3 (x in [-0.4, 0]) from the bottom up to y = 0.72; goal (0, 6) beyond it
    scene = Scene(obstacles=tuple((r, 3) for r in range(4)), goals=((0, 6),), agent=(-1, 0, 0))
    return scene, DistanceField.from_scene(scene)


def test_lattice_layout(open_field):
    _, f = open_field
    assert f.values.shape == (41, 65) == (f.ys.size, f.xs.size)
    np.testing.assert_allclose(np.diff(f.xs), 0.05)
    np.testing.assert_allclose(np.diff(f.ys), 0.06)
    assert f.xs[0] == -1.6 and f.xs[-1] == 1.6 and f.ys[0] == -1.2 and f.ys[-1] == 1.2
    # every cell edge is a lattice line
    for x in -1.6 + 0.4 * np.arange(9):
        assert np.min(np.abs(f.xs - x)) < 1e-12
    for y in -1.2 + 0.48 * np.arange(6):
        assert np.min(np.abs(f.ys - y)) < 1e-12
    assert np.all(np.isfinite(f.values))
    assert len(lattice_offsets(4)) == 24  # 48 directions, one per +- pair


def test_no_obstacles_matches_euclidean(open_field):
    _, f = open_field
    rng = np.random.default_rng(0)
    P = uniform(rng, 20000)
    exact = rect_distance(P, np.array([-0.4, -0.24]), np.array([0.0, 0.24]))
    S = f(P)
    far = exact > 0.3
    rel = np.abs(S[far] - exact[far]) / exact[far]
    assert rel.max() < 0.02, rel.max()  # measured 1.07 %: the 16.7 degree direction gaps
    assert np.abs(S - exact).max() < 0.02  # absolute everywhere, incl. next to the goal
    assert np.all(S >= exact - 1e-9)  # lattice paths are never shorter than the straight line


def test_wall_detour_around_end(wall):
    _, f = wall
    rng = np.random.default_rng(1)
    c1, c2, g = np.array([-0.4, 0.72]), np.array([0.0, 0.72]), np.array([0.8, -0.72])
    # left of the wall: around its top end, over both corners, then straight to the goal
    P = uniform(rng, 20000, np.array([-1.6, -1.2]), np.array([-0.4, 0.72]))
    exact = np.linalg.norm(P - c1, axis=1) + 0.4 + np.linalg.norm(c2 - g)
    rel = np.abs(f(P) - exact) / exact
    assert rel.max() < 0.02, rel.max()
    # right of the wall the goal is in sight: Euclidean distance to it
    P = uniform(rng, 20000, np.array([0.0, -1.2]), np.array([1.6, 1.2]))
    exact = rect_distance(P, np.array([0.8, -1.2]), np.array([1.2, -0.72]))
    far = exact > 0.3
    rel = np.abs(f(P)[far] - exact[far]) / exact[far]
    assert rel.max() < 0.02, rel.max()


def test_decreases_along_obstacle_edge(wall):
    # a robot beside the wall can drive along it toward the goal: S falls monotonically on the
    # wall's face and just beside it, with no plateau or bump from blocked nodes
    _, f = wall
    y = np.linspace(-1.15, 0.7, 400)
    for x in (-0.4, -0.4 - 1e-6, -0.4 - 1e-3, -0.42):
        S = f(np.column_stack([np.full_like(y, x), y]))
        assert np.all(np.diff(S) < 0), x
        exact = np.hypot(x + 0.4, 0.72 - y) + 0.4 + np.hypot(0.8, 1.44)
        assert np.all(np.abs(S - exact) / exact < 0.02)
    # and along the top edge of the wall, toward the goal side
    x = np.linspace(-0.39, -0.01, 100)
    S = f(np.column_stack([x, np.full_like(x, 0.72)]))
    assert np.all(np.diff(S) < 0)
    # just off the wall's face S keeps falling upwards along it (toward the wall's end)
    P = np.column_stack([np.full(50, -0.4 - 1e-4), np.linspace(-1, 0.6, 50)])
    assert np.all(f(P + [0.0, 1e-6]) < f(P))


def test_zero_in_goals():
    rng = np.random.default_rng(2)
    for seed in range(30):
        scene = sample_scene(seed)
        f = distance_field(scene)
        corners = squeeze_corners(scene)
        for r, c in scene.goals:
            lo, hi = scene.cell_bounds(r, c)
            inner = rng.uniform(lo, hi, (200, 2))
            edge = np.vstack([lo, hi, [lo[0], hi[1]], [hi[0], lo[1]],
                              np.column_stack([rng.uniform(lo[0], hi[0], 20), np.full(20, hi[1])]),
                              np.column_stack([np.full(20, hi[0]), rng.uniform(lo[1], hi[1], 20)])])
            if corners.size:  # the lattice square at a squeeze corner is the documented exception
                inner, edge = away_from(inner, corners), away_from(edge, corners)
            np.testing.assert_array_equal(f(inner), 0.0)
            np.testing.assert_allclose(f(edge), 0.0, rtol=0, atol=1e-12)  # rounding at the edge
        assert np.all(f(uniform(rng, 500))[~scene.in_goal(uniform(rng, 500))] >= 0)


def test_positive_outside_goals_and_values_finite():
    rng = np.random.default_rng(3)
    scene = sample_scene(11)
    f = distance_field(scene)
    P = uniform(rng, 5000)
    free = ~scene.in_goal(P) & ~scene.in_obstacle(P)
    assert np.all(f(P)[free] > 0)
    assert np.all(np.isfinite(f.values))


def test_continuous_across_cell_boundaries():
    rng = np.random.default_rng(4)
    for seed in range(10):
        f = distance_field(sample_scene(seed))
        for x in -1.6 + 0.4 * np.arange(1, 8):
            y = rng.uniform(-1.2, 1.2, 200)
            a = f(np.column_stack([np.full(200, x - 5e-7), y]))
            b = f(np.column_stack([np.full(200, x + 5e-7), y]))
            assert np.abs(a - b).max() < 1e-3
        for y in -1.2 + 0.48 * np.arange(1, 5):
            x = rng.uniform(-1.6, 1.6, 200)
            a = f(np.column_stack([x, np.full(200, y - 5e-7)]))
            b = f(np.column_stack([x, np.full(200, y + 5e-7)]))
            assert np.abs(a - b).max() < 1e-3


def test_squeeze_between_diagonal_obstacles_is_closed():
    # obstacles (2, 3) and (3, 4) touch at the corner (0, 0.24); the goal (3, 3) is above-left of
    # it, the free cell (2, 4) below-right. Through the corner would be ~0; the real way round
    # is 0.4 + 0.48 + 0.4 = 1.28 from the corner (over the top of (3, 4))
    scene = Scene(obstacles=((2, 3), (3, 4)), goals=((3, 3),), agent=(0.2, 0.0, 0.0))
    f = DistanceField.from_scene(scene)
    corner = np.array([0.0, 0.24])
    assert f(corner) == pytest.approx(1.28, rel=0.02)
    d = np.array([0.001, 0.01, 0.03, 0.1])
    below_right = f(corner + np.column_stack([d, -d]))
    assert np.all(below_right > 1.15)
    assert np.all(np.diff(below_right) < 0)  # falls away from the dead-end corner
    # the goal side: 0 outside the corner's lattice square
    assert f(corner + [-0.06, 0.07]) == 0.0


def test_unreachable_region_gets_documented_constant():
    # free cell (0, 0) is closed off by obstacles (0, 1) and (1, 0); the goal is elsewhere
    scene = Scene(obstacles=((0, 1), (1, 0)), goals=((4, 7),), agent=(1.0, 1.0, 0.0))
    f = DistanceField.from_scene(scene)
    inside = np.random.default_rng(5).uniform([-1.6, -1.2], [-1.2, -0.72], (100, 2))
    np.testing.assert_allclose(f(inside), f.unreachable_value)
    assert f.unreachable_value == pytest.approx(f.values[f.reachable].max() + 4.0)
    assert not f.reachable[0, 0] and f.reachable[-1, -1]


def test_grows_into_obstacles(wall):
    # inside an obstacle S = S(nearest free node) + distance to it: a point just inside the wall
    # is dearer than the free point on the face beside it, and dearer the deeper it is
    _, f = wall
    y = np.linspace(-1.1, 0.4, 50)
    prev = f(np.column_stack([np.full(50, -0.4), y]))
    for depth in (0.01, 0.05, 0.1):
        inside = f(np.column_stack([np.full(50, -0.4 + depth), y]))
        assert np.all(inside > prev)
        prev = inside
    # at the lattice nodes, exactly that rule (brute force over all free nodes)
    scene, _ = wall
    X, Y = np.meshgrid(f.xs, f.ys)
    nodes = np.column_stack([X.ravel(), Y.ravel()])
    blocked = scene.in_obstacle(nodes)
    free_nodes, free_vals = nodes[~blocked], f.values.ravel()[~blocked]
    for p, v in zip(nodes[blocked][::7], f.values.ravel()[blocked][::7], strict=True):
        d = np.linalg.norm(free_nodes - p, axis=1)
        near = d <= d.min() + 1e-12
        assert np.any(np.isclose(v, free_vals[near] + d.min()))


def test_outside_workspace_is_clipped(wall):
    _, f = wall
    np.testing.assert_array_equal(f([[2.0, 0.1], [-3.0, -5.0]]), f([[1.6, 0.1], [-1.6, -1.2]]))
    assert f([0.3, 0.2]).shape == () and f(np.zeros((2, 3, 2))).shape == (2, 3)


def test_cache_ignores_agent_poses():
    distance_field.cache_clear()
    s = sample_scene(8)
    moved = Scene(obstacles=s.obstacles, goals=s.goals, agent=(0.0, 0.0, 1.0), others=())
    assert distance_field(s) is distance_field(moved)
    assert distance_field(s) is not distance_field(sample_scene(9))
    assert distance_field.cache_info().hits >= 1


def test_errors():
    with pytest.raises(ValueError, match="goal"):
        DistanceField.from_scene(Scene(obstacles=(), goals=(), agent=(0, 0, 0)))
    scene = sample_scene(0)
    with pytest.raises(ValueError, match="subdivisions"):
        DistanceField.from_scene(scene, subdivisions=0)
    with pytest.raises(ValueError, match="max_offset"):
        DistanceField.from_scene(scene, max_offset=0)
    with pytest.raises(TypeError, match="scene"):
        DistanceField.from_scene("scene")
    f = distance_field(scene)
    with pytest.raises(ValueError, match="points"):
        f(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="finite"):
        f([[np.nan, 0.0]])
    with pytest.raises(ValueError):
        f.values[0, 0] = 1.0  # read-only, shared through the cache


def _blocked_closed(scene: Scene, P: np.ndarray) -> np.ndarray:
    """Independent obstacle test for paths: interior of (obstacle cells + outside of W)."""
    pad = np.ones((scene.rows + 2, scene.cols + 2), dtype=bool)
    pad[1:-1, 1:-1] = scene.obstacle_mask
    out = np.ones(P.shape[:-1], dtype=bool)
    for dx in (-1e-9, 1e-9):
        for dy in (-1e-9, 1e-9):
            c = np.clip(np.floor((P[..., 0] + dx + 1.6) / 0.4), -1, scene.cols).astype(int) + 1
            r = np.clip(np.floor((P[..., 1] + dy + 1.2) / 0.48), -1, scene.rows).astype(int) + 1
            out &= pad[r, c]
    return out


def _visible(scene: Scene, A: np.ndarray, B: np.ndarray, n: int = 200) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[None, :, None]
    return ~_blocked_closed(scene, A[:, None, :] * (1 - t) + B[:, None, :] * t).any(axis=1)


def visibility_geodesic(scene: Scene, P: np.ndarray) -> np.ndarray:
    """Exact-up-to-sampling geodesic to the goals: shortest paths bend only at obstacle corners.

    Visibility graph on the obstacle cells' corners, targets every 1 cm on the goal boundaries.
    """
    from scipy.sparse.csgraph import dijkstra

    corners = sorted({(-1.6 + 0.4 * (c + dc), -1.2 + 0.48 * (r + dr))
                      for r, c in scene.obstacles for dr in (0, 1) for dc in (0, 1)})
    V = np.array(corners).reshape(-1, 2)
    u = np.linspace(0.0, 1.0, 41)
    T = []
    for r, c in scene.goals:
        lo, hi = scene.cell_bounds(r, c)
        xs, ys = lo[0] + u * (hi[0] - lo[0]), lo[1] + u * (hi[1] - lo[1])
        T += [np.column_stack([xs, np.full(41, lo[1])]), np.column_stack([xs, np.full(41, hi[1])]),
              np.column_stack([np.full(41, lo[0]), ys]), np.column_stack([np.full(41, hi[0]), ys])]
    T = np.vstack(T)

    def to_goal(Q):
        out = np.full(len(Q), np.inf)
        for k, q in enumerate(Q):
            vis = _visible(scene, np.repeat(q[None], len(T), 0), T)
            if vis.any():
                out[k] = np.linalg.norm(T[vis] - q, axis=1).min()
        out[scene.in_goal(Q)] = 0.0
        return out

    nv = len(V)
    W = np.zeros((nv + 1, nv + 1))
    i, j = np.triu_indices(nv, 1)
    vis = _visible(scene, V[i], V[j])
    W[i[vis], j[vis]] = np.linalg.norm(V[i[vis]] - V[j[vis]], axis=1)
    d0 = to_goal(V)
    W[nv, :nv] = np.where(np.isfinite(d0), d0 + 1.0, 0.0)  # super-source, weights shifted by 1
    dv = dijkstra(W, directed=False, indices=nv)[:nv] - 1.0
    exact = to_goal(P)
    for k, p in enumerate(P):
        vis = _visible(scene, np.repeat(p[None], nv, 0), V)
        if vis.any():
            exact[k] = min(exact[k], float((np.linalg.norm(V[vis] - p, axis=1) + dv[vis]).min()))
    return exact


@pytest.mark.parametrize("seed", [4, 19, 47])
def test_matches_visibility_geodesic_on_sampled_scenes(seed):
    # an independent exact method on sampled scenes (these seeds have no squeeze corner).
    # Error budget: the lattice metric (<= 1.07 %) plus bilinear interpolation where S has a
    # kink (at obstacle corners and on ridges where two routes tie), up to ~1.5 cm at k = 8
    scene = sample_scene(seed)
    assert squeeze_corners(scene).size == 0
    rng = np.random.default_rng(seed)
    P = uniform(rng, 60)
    P = P[~scene.in_obstacle(P)]
    exact = visibility_geodesic(scene, P)
    S = distance_field(scene)(P)
    reach = np.isfinite(exact)
    assert np.all(np.abs(S[reach] - exact[reach]) <= 0.0107 * exact[reach] + 0.015)
    assert np.all(S[~reach] == distance_field(scene).unreachable_value)


@pytest.mark.parametrize("subdivisions", [2, 4, 5])
def test_other_resolutions_stay_accurate(subdivisions, wall):
    scene, _ = wall
    f = DistanceField.from_scene(scene, subdivisions=subdivisions)
    P = uniform(np.random.default_rng(7), 5000, np.array([-1.6, -1.2]), np.array([-0.4, 0.72]))
    exact = np.linalg.norm(P - [-0.4, 0.72], axis=1) + 0.4 + np.hypot(0.8, 1.44)
    assert (np.abs(f(P) - exact) / exact).max() < 0.02
