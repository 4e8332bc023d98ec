"""Arena: the grid, Scene, SceneDistribution / sample_scene (the paper's set D), barrier h."""

from __future__ import annotations

import copy
import json
import pickle
import subprocess
import sys
from collections import deque

import numpy as np
import pytest
from scipy import stats

from nmpc_gap.arena.grid import GRID_SHAPE, WORKSPACE_DIAGONAL, WORKSPACE_HIGH, WORKSPACE_LOW
from nmpc_gap.arena.scene import Scene, SceneDistribution, barrier, nearest_distance, sample_scene
from nmpc_gap.certify.records import CertificateError

TWO_PI = 2 * np.pi


def make_scene(**kw) -> Scene:
    base = dict(obstacles=((0, 0), (1, 2), (1, 3)), goals=((4, 7),), agent=(0.5, 0.5, 1.0),
                others=((-1.0, 1.0, 0.0),))
    base.update(kw)
    return Scene(**base)


# ------------------------------------------------------------------------------ constants
def test_constants():
    np.testing.assert_array_equal(WORKSPACE_LOW, [-1.6, -1.2])
    np.testing.assert_array_equal(WORKSPACE_HIGH, [1.6, 1.2])
    assert GRID_SHAPE == (5, 8)
    assert WORKSPACE_DIAGONAL == pytest.approx(4.0)
    s = make_scene()
    assert s.cell_size == pytest.approx((0.4, 0.48))


# ------------------------------------------------------------------------------ Scene basics
def test_scene_normalises_and_hashes():
    a = Scene(obstacles=[[1, 3], [0, 0], [1, 2]], goals=[[4, 7]], agent=[0.5, 0.5, 1.0 + TWO_PI],
              others=[[-1.0, 1.0, -TWO_PI]])
    b = make_scene()
    assert a == b and hash(a) == hash(b)
    assert a.obstacles == ((0, 0), (1, 2), (1, 3))
    assert isinstance(a.obstacles, tuple) and isinstance(a.obstacles[0], tuple)
    assert a.agent[2] == pytest.approx(1.0) and a.others[0][2] == 0.0
    assert len({a, b}) == 1
    assert Scene(obstacles=(), goals=((0, 0),), agent=(0, 0, 0)).others == ()


def test_scene_masks_indexed_row_col_and_cached():
    s = make_scene()
    assert s.obstacle_mask.shape == (5, 8)
    assert s.obstacle_mask[0, 0] and s.obstacle_mask[1, 2] and s.obstacle_mask[1, 3]
    assert s.obstacle_mask.sum() == 3
    assert s.goal_mask[4, 7] and s.goal_mask.sum() == 1
    assert s.obstacle_mask is s.obstacle_mask  # cached
    with pytest.raises(ValueError):
        s.obstacle_mask[0, 1] = True  # read-only
    assert s.free_mask.sum() == 40 - 4
    assert len(s.free_cells()) == 36 and (0, 0) not in s.free_cells()


def test_pickle_and_copy_use_fields_only():
    s = make_scene()
    before = pickle.dumps(s)
    _ = s.obstacle_mask, s.goal_mask, s.in_obstacle(np.zeros((1, 2)))
    after = pickle.dumps(s)
    assert before == after  # the cached masks are not pickled
    t = pickle.loads(after)
    assert t == s and hash(t) == hash(s)
    np.testing.assert_array_equal(t.obstacle_mask, s.obstacle_mask)
    assert copy.deepcopy(s) == s


def test_json_round_trip(tmp_path):
    s = sample_scene(7, n_others=3)
    d = s.to_dict()
    assert d["kind"] == "nmpc_gap.Scene" and d["schema_version"] == 1
    json.dumps(d)  # plain JSON
    assert Scene.from_dict(d) == s
    assert Scene.from_json(s.to_json()) == s
    path = tmp_path / "scene.json"
    s.to_json(path)
    assert Scene.from_json(path) == s
    assert Scene.from_json(path).agent == s.agent  # floats exact


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(schema_version=99), "schema_version"),
        (lambda d: d.update(kind="other"), "kind"),
        (lambda d: d.pop("goals"), "goals"),
        (lambda d: d.update(obstacles=[[0, 9]]), "obstacles"),
        (lambda d: d.update(agent=[0.0, 0.0]), "agent"),
        (lambda d: d.update(others="x"), "others"),
        (lambda d: d.update(grid_shape=[5]), "grid_shape"),
    ],
)
def test_from_dict_errors_name_the_field(mutate, match):
    d = make_scene().to_dict()
    mutate(d)
    with pytest.raises(CertificateError, match=match):
        Scene.from_dict(d)


@pytest.mark.parametrize(
    ("kw", "exc", "match"),
    [
        (dict(obstacles=((5, 0),)), ValueError, r"obstacles\[0\].*outside the 5 x 8 grid"),
        (dict(goals=((0, -1),)), ValueError, r"goals\[0\]"),
        (dict(obstacles=((0, 0), (0, 0))), ValueError, "obstacles contains the cell"),
        (dict(goals=((1, 2),)), ValueError, "obstacles and goals must be disjoint"),
        (dict(obstacles=((0, 1.5),)), TypeError, r"obstacles\[0\]"),
        (dict(obstacles=((True, 1),)), TypeError, r"obstacles\[0\]"),
        (dict(obstacles=5), TypeError, "obstacles"),
        (dict(agent=(0.0, 0.0)), TypeError, "agent"),
        (dict(agent=(2.0, 0.0, 0.0)), ValueError, "agent position"),
        (dict(agent=(0.0, np.nan, 0.0)), ValueError, "agent"),
        (dict(others=((0.0, 0.0, 0.0), (0.0, 5.0, 0.0))), ValueError, r"others\[1\]"),
        (dict(grid_shape=(0, 8)), ValueError, "grid_shape"),
        (dict(grid_shape=(5, 8.0)), TypeError, "grid_shape"),
    ],
)
def test_scene_validation(kw, exc, match):
    with pytest.raises(exc, match=match):
        make_scene(**kw)


def test_scene_is_frozen():
    s = make_scene()
    with pytest.raises(AttributeError):
        s.agent = (0.0, 0.0, 0.0)


# ------------------------------------------------------------------------------ geometry
def test_cell_index_center_bounds():
    s = make_scene()
    low, high = s.cell_bounds(1, 2)
    np.testing.assert_allclose(low, [-0.8, -0.72])
    np.testing.assert_allclose(high, [-0.4, -0.24])
    np.testing.assert_allclose(s.cell_center(1, 2), [-0.6, -0.48])
    np.testing.assert_array_equal(s.cell_bounds(4, 7)[1], WORKSPACE_HIGH)
    rows, cols = s.cell_index(np.array([[-0.6, -0.48], [1.6, 1.2], [-5.0, 5.0], [-1.2, -1.2]]))
    np.testing.assert_array_equal(rows, [1, 4, 4, 0])
    np.testing.assert_array_equal(cols, [2, 7, 0, 1])  # x = -1.2 is the left edge of col 1
    r, c = s.cell_index([0.1, 0.1])
    assert (int(r), int(c)) == (2, 4)
    # every cell centre maps back to its cell
    rr, cc = np.meshgrid(range(5), range(8), indexing="ij")
    centres = np.array([s.cell_center(r, c) for r, c in zip(rr.ravel(), cc.ravel(), strict=True)])
    ri, ci = s.cell_index(centres)
    np.testing.assert_array_equal(ri, rr.ravel())
    np.testing.assert_array_equal(ci, cc.ravel())
    with pytest.raises(ValueError, match="row"):
        s.cell_center(5, 0)
    with pytest.raises(ValueError, match="col"):
        s.cell_bounds(0, -1)
    with pytest.raises(ValueError, match="points"):
        s.cell_index(np.zeros((3, 3)))


def test_in_obstacle_edge_conventions():
    # obstacles (1,2) and (1,3) share the edge x = -0.4; (0,0) is alone at the bottom-left corner
    s = make_scene()
    pts = np.array([
        [-0.6, -0.48],   # interior of (1, 2)
        [-0.4, -0.48],   # edge shared by two obstacles -> inside the union
        [-0.8, -0.48],   # left edge of (1, 2), next to the free (1, 1) -> free
        [-0.6, -0.24],   # top edge of (1, 2) -> free
        [-0.4, -0.24],   # top corner between the two obstacles -> free (above is free)
        [-1.6, -1.0],    # W's border along (0, 0): a zero-width strip -> blocked
        [-1.4, -1.2],    # bottom border along (0, 0) -> blocked
        [-1.2, -1.0],    # right edge of (0, 0)
        [-1.4, -1.0],    # interior of (0, 0)
        [0.5, 0.5],      # free
        [-0.6 + 0.2 - 1e-6, -0.48],  # just inside (1, 2) near its right (shared) edge
        [-0.8 + 1e-6, -0.48],        # just inside (1, 2) near its free left edge
    ])
    expected = [True, True, False, False, False, True, True, False, True, False, True, True]
    np.testing.assert_array_equal(s.in_obstacle(pts), expected)
    # a 2 x 2 block: its centre corner is inside the union
    block = Scene(obstacles=((1, 1), (1, 2), (2, 1), (2, 2)), goals=((4, 7),), agent=(1, 1, 0))
    assert block.in_obstacle([-0.8, -0.24])
    assert not block.in_obstacle([-1.2, -0.24])  # left edge of the block
    assert block.in_obstacle(np.zeros((2, 3, 2))).shape == (2, 3)


def test_in_goal_is_closed_and_in_workspace():
    s = make_scene()
    assert s.in_goal([1.4, 1.0]) and s.in_goal([1.2, 1.0]) and s.in_goal([1.2, 0.72])
    assert not s.in_goal([1.2 - 1e-6, 1.0])
    w = s.in_workspace(np.array([[-1.6, -1.2], [1.6, 1.2], [1.6 + 1e-9, 0.0], [0.0, -1.3]]))
    np.testing.assert_array_equal(w, [True, True, False, False])


def test_reachable_mask_uses_4_connectivity():
    # goal (0, 0) cut off by a diagonal pair of obstacles touching at a corner... plus (0, 1)
    s = Scene(obstacles=((0, 1), (1, 0)), goals=((0, 0),), agent=(1.0, 1.0, 0.0))
    assert not s.goal_reachable()
    s2 = Scene(obstacles=((0, 1),), goals=((0, 0),), agent=(1.0, 1.0, 0.0))
    assert s2.goal_reachable()
    # a diagonal squeeze does not connect
    s3 = Scene(obstacles=((0, 1), (1, 0)), goals=((1, 1),), agent=(-1.5, -1.1, 0.0))
    assert not s3.reachable_mask()[1, 1]


# ------------------------------------------------------------------------------ sampling
def hand_bfs(scene: Scene, start: tuple[int, int]) -> set[tuple[int, int]]:
    rows, cols = scene.grid_shape
    blocked = set(scene.obstacles)
    seen = {start}
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        for nr, nc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            inside = 0 <= nr < rows and 0 <= nc < cols
            if inside and (nr, nc) not in blocked and (nr, nc) not in seen:
                seen.add((nr, nc))
                queue.append((nr, nc))
    return seen


def cell_of(p) -> tuple[int, int]:
    return int((p[1] + 1.2) // 0.48), int((p[0] + 1.6) // 0.4)


@pytest.fixture(scope="module")
def draws() -> list[Scene]:
    g = np.random.default_rng(20240601)
    dist = SceneDistribution()
    return [dist.sample(g) for _ in range(1000)]


def test_three_rules_hold(draws):
    for s in draws:
        obs, goals = set(s.obstacles), set(s.goals)
        assert len(s.obstacles) == 8 and len(s.goals) == 3 and len(s.others) == 1  # rule 1
        assert len(obs) == 8 and len(goals) == 3 and not obs & goals
        for pose in (s.agent, *s.others):  # rule 2
            assert -1.6 <= pose[0] <= 1.6 and -1.2 <= pose[1] <= 1.2
            assert 0 <= pose[2] < TWO_PI
            cell = cell_of(pose)
            assert cell not in obs and cell not in goals
        assert not s.in_obstacle(s.agent_position) and not s.in_goal(s.agent_position)
        assert not np.any(s.in_obstacle(s.other_positions) | s.in_goal(s.other_positions))
        assert hand_bfs(s, cell_of(s.agent)) & goals  # rule 3
        assert s.goal_reachable()


def test_obstacle_and_goal_cells_uniform(draws):
    obs = np.zeros(40)
    goals = np.zeros(40)
    agent = np.zeros(40)
    for s in draws:
        for r, c in s.obstacles:
            obs[r * 8 + c] += 1
        for r, c in s.goals:
            goals[r * 8 + c] += 1
        r, c = cell_of(s.agent)
        agent[r * 8 + c] += 1
    # rejection on rule 3 changes the cell marginals by well under 1 % (checked on 40 000 draws),
    # far below what 1000 draws resolve; alpha = 0.001 per test
    assert stats.chisquare(obs).pvalue > 1e-3
    assert stats.chisquare(goals).pvalue > 1e-3
    assert stats.chisquare(agent).pvalue > 1e-3


def test_start_positions_uniform_within_cells(draws):
    pos = np.array([s.agent[:2] for s in draws] + [o[:2] for s in draws for o in s.others])
    frac_x = ((pos[:, 0] + 1.6) / 0.4) % 1.0
    frac_y = ((pos[:, 1] + 1.2) / 0.48) % 1.0
    heading = np.array([s.agent[2] for s in draws]) / TWO_PI
    for u in (frac_x, frac_y, heading):
        assert stats.kstest(u, "uniform").pvalue > 1e-3


def test_sampling_deterministic_and_rng_types():
    assert sample_scene(5) == sample_scene(5)
    assert sample_scene(5) != sample_scene(6)
    assert sample_scene(np.random.default_rng(5)) == sample_scene(5)
    g1, g2 = np.random.default_rng(9), np.random.default_rng(9)
    assert [sample_scene(g1) for _ in range(5)] == [SceneDistribution().sample(g2)
                                                     for _ in range(5)]
    assert isinstance(sample_scene(None), Scene)
    with pytest.raises(TypeError, match="rng"):
        sample_scene("seed")


def test_sampling_options():
    s = sample_scene(1, n_obstacles=0, n_goals=1, n_others=0)
    assert s.obstacles == () and len(s.goals) == 1 and s.others == ()
    s = sample_scene(2, n_others=4, grid_shape=(3, 4))
    assert s.grid_shape == (3, 4) and len(s.others) == 4
    assert s.cell_size == pytest.approx((0.8, 0.8))
    for seed in range(50):
        s = sample_scene(seed, n_others=2, min_separation=0.5)
        assert np.all(np.linalg.norm(s.other_positions - s.agent_position, axis=1) >= 0.5)


@pytest.mark.parametrize(
    ("kw", "exc", "match"),
    [
        (dict(n_obstacles=-1), ValueError, "n_obstacles"),
        (dict(n_goals=0), ValueError, "n_goals"),
        (dict(n_others=-2), ValueError, "n_others"),
        (dict(n_obstacles=30, n_goals=10), ValueError, "n_obstacles \\+ n_goals"),
        (dict(max_tries=0), ValueError, "max_tries"),
        (dict(n_obstacles=2.0), TypeError, "n_obstacles"),
        (dict(grid_shape=(5, 0)), ValueError, "grid_shape"),
        (dict(min_separation=-0.1), ValueError, "min_separation"),
    ],
)
def test_impossible_configurations(kw, exc, match):
    with pytest.raises(exc, match=match):
        SceneDistribution(**kw)
    with pytest.raises(exc, match=match):
        sample_scene(0, **kw)


def test_no_feasible_scene_raises_runtime_error():
    # 37 obstacles + 2 goals leave one free cell, rarely next to a goal (this seed: never in 3)
    with pytest.raises(RuntimeError, match="max_tries=3"):
        sample_scene(2, n_obstacles=37, n_goals=2, max_tries=3)
    # one free cell is 0.4 x 0.48 m: two agents cannot start 1 m apart in it
    with pytest.raises(RuntimeError, match="min_separation"):
        sample_scene(0, n_obstacles=0, n_goals=39, min_separation=1.0, max_tries=20)


def test_distribution_to_dict():
    d = SceneDistribution(n_obstacles=4).to_dict()
    assert d == {"kind": "nmpc_gap.SceneDistribution", "n_obstacles": 4, "n_goals": 3,
                 "n_others": 1, "grid_shape": [5, 8], "max_tries": 10_000, "min_separation": 0.0}
    json.dumps(d)
    assert SceneDistribution() == SceneDistribution() and hash(SceneDistribution())


# ------------------------------------------------------------------------------ barrier
def test_barrier_values():
    s = make_scene(others=((1.0, 0.0, 0.0), (-1.0, 0.9, 0.0)))
    pts = np.array([[-0.6, -0.48], [0.5, 0.0], [-1.0, 0.5], [2.0, 0.0], [-0.8, -0.48]])
    h = barrier(pts, s)
    assert h[0] == -5.0 and h[3] == -5.0
    assert h[1] == pytest.approx(0.5 - 0.18)
    assert h[2] == pytest.approx(0.4 - 0.18)
    assert h[4] == pytest.approx(np.hypot(0.2, 1.38) - 0.18)  # obstacle edge: free
    np.testing.assert_allclose(barrier(pts, s, margin=0.0)[1:3], [0.5, 0.4])
    # explicit positions override the scene's
    assert barrier([[0.5, 0.0]], s, [[0.5, 0.1]])[0] == pytest.approx(0.1 - 0.18)


def test_barrier_without_other_agents():
    s = make_scene(others=())
    h = barrier(np.array([[0.5, 0.0], [-0.6, -0.48]]), s)
    np.testing.assert_array_equal(h, [WORKSPACE_DIAGONAL, -5.0])
    h = barrier(np.array([[0.5, 0.0]]), make_scene(), np.zeros((0, 2)))
    np.testing.assert_array_equal(h, [WORKSPACE_DIAGONAL])


def test_barrier_broadcasts_per_step_predictions():
    s = make_scene()
    rng = np.random.default_rng(0)
    pos = rng.uniform([-1.6, -1.2], [1.6, 1.2], (20, 5, 2))  # 20 rollouts x 5 steps
    others = rng.uniform([-1.6, -1.2], [1.6, 1.2], (5, 3, 2))  # per step, 3 agents
    h = barrier(pos, s, others)
    assert h.shape == (20, 5)
    ref = np.empty((20, 5))
    for n in range(20):
        for j in range(5):
            ref[n, j] = np.min(np.linalg.norm(others[j] - pos[n, j], axis=1)) - 0.18
    ref[s.in_obstacle(pos)] = -5.0
    np.testing.assert_allclose(h, ref)
    # (m, 2) applies to every position
    assert barrier(pos, s, others[0]).shape == (20, 5)


def test_barrier_errors():
    s = make_scene()
    with pytest.raises(ValueError, match="margin"):
        barrier(np.zeros((1, 2)), s, margin=-1)
    with pytest.raises(ValueError, match="positions"):
        barrier(np.zeros((3, 3)), s)
    with pytest.raises(ValueError, match="other_positions"):
        barrier(np.zeros((3, 2)), s, np.zeros(2))
    with pytest.raises(ValueError, match="other_positions"):
        barrier(np.zeros((3, 2)), s, np.zeros((4, 1, 2)))
    with pytest.raises(TypeError, match="scene"):
        barrier(np.zeros((3, 2)), "scene")


# ------------------------------------------------------------------------------ import hygiene
def test_core_modules_do_not_import_heavy_packages():
    code = (
        "import sys; import nmpc_gap.arena, nmpc_gap.arena.grid, nmpc_gap.arena.scene, "
        "nmpc_gap.arena.distance_field, nmpc_gap.arena.unicycle, nmpc_gap.arena.waypoint, "
        "nmpc_gap.arena.episodes, nmpc_gap.arena.drawing, nmpc_gap.arena.animation; "
        "from nmpc_gap.arena.scene import sample_scene; "
        "from nmpc_gap.arena.distance_field import distance_field; "
        "distance_field(sample_scene(0))(sample_scene(0).agent_position); "
        "bad = [m for m in ('casadi', 'gymnasium', 'matplotlib') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_obstacle_edge_on_the_workspace_boundary_is_blocked():
    """A zero-width strip between an obstacle and the outside of W is not free space."""
    from nmpc_gap.arena.distance_field import distance_field

    scene = Scene(obstacles=((4, 6),), goals=((0, 0),), agent=(0.0, 0.0, 0.0), others=())
    top_edge = np.array([[1.0142, 1.2]])  # on W's top boundary, above obstacle cell (4, 6)
    assert scene.in_obstacle(top_edge)[0]
    assert scene.in_obstacle(top_edge - [0.0, 1e-6])[0]
    beside = np.array([[0.7, 1.2]])  # on W's boundary above the free cell (4, 5)
    assert not scene.in_obstacle(beside)[0]
    assert not scene.in_obstacle([[2.0, 1.3]])[0]  # outside W: not "in an obstacle"
    assert np.isfinite(distance_field(scene)(beside)).all()


def test_nearest_distance():
    agent = np.array([0.5, 0.0, 1.0])
    assert nearest_distance(agent, np.zeros((0, 3))) == np.inf
    others = np.array([[0.5, 0.3, 0.0], [0.0, 0.0, 2.0], [0.6, 0.0, 0.0]])
    assert nearest_distance(agent, others) == pytest.approx(0.1)
    assert nearest_distance(agent, others[:, :2]) == nearest_distance(agent, others)
