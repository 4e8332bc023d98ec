"""General scene geometry: shapes, general scenes, radii in the barrier, the general S, the
feasibility test on general scenes, and dt in the certified configuration."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from nmpc_gap import Circle, Point, Rectangle, ShapeSceneDistribution
from nmpc_gap.arena import geometry
from nmpc_gap.arena.distance_field import DistanceField, distance_field
from nmpc_gap.arena.grid import EDGE_TOLERANCE, WORKSPACE_HIGH, WORKSPACE_LOW
from nmpc_gap.arena.scene import BARRIER_MARGIN, Scene, SceneDistribution, barrier
from nmpc_gap.arena.unicycle import ROBOT_RADIUS, unicycle_step
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC, WaypointProblem
from nmpc_gap.certify.records import CertificateError
from nmpc_gap.mpc.certificate import CalibrationCertificate, CertificateMismatchError, config_hash

WIDE = Rectangle((-2.0, -1.0), (2.0, 1.0))


def general(**kw) -> Scene:
    args = dict(obstacles=(), goals=(), agent=(-1.8, -0.7, 0.0), workspace=WIDE,
                obstacle_shapes=[Rectangle((-0.3, -1.0), (0.0, 0.2)), Circle((1.0, 0.0), 0.3)],
                goal_shapes=[Point((1.8, 0.8))])
    args.update(kw)
    return Scene(**args)


def as_boxes(scene: Scene) -> Scene:
    """The grid scene's cells as rectangles: a general scene with the same sets."""
    def rects(cells):
        return [Rectangle(*(tuple(b) for b in scene.cell_bounds(r, c))) for r, c in cells]

    return Scene(obstacles=(), goals=(), agent=scene.agent, others=scene.others,
                 obstacle_shapes=rects(scene.obstacles), goal_shapes=rects(scene.goals))


# ------------------------------------------------------------------------------- shapes
def test_shape_errors_name_the_value():
    with pytest.raises(ValueError, match="radius must be finite and > 0, got -0.1"):
        Circle((0, 0), -0.1)
    with pytest.raises(ValueError, match="low < high"):
        Rectangle((0.0, 0.0), (0.0, 1.0))
    with pytest.raises(ValueError, match="tolerance must be finite and > 0"):
        Point((0, 0), 0.0)
    with pytest.raises(TypeError, match="centre must be a pair"):
        Circle(3.0, 1.0)
    with pytest.raises(ValueError, match="a shape dict needs 'type'"):
        geometry.shape_from_dict({"type": "triangle"})


def test_shape_dicts_round_trip():
    for s in (Rectangle((0, 1), (2, 3)), Circle((1, 2), 0.5), Point((1, 1), 0.1)):
        assert geometry.shape_from_dict(s.to_dict()) == s


def test_segment_tests_are_exact_for_rectangles_and_circles():
    r, c = Rectangle((0.0, 0.0), (1.0, 1.0)), Circle((0.0, 0.0), 1.0)
    A = np.array([[-1.0, 0.5], [-1.0, 1.0], [-1.0, 2.0], [0.5, -1.0], [-1.0, -1.0]])
    B = np.array([[2.0, 0.5], [2.0, 1.0], [2.0, 2.0], [0.5, 0.5], [0.0, 0.0]])
    # through, along the top edge (free), above, into, to the corner only
    assert r.segment_enters(A, B, EDGE_TOLERANCE).tolist() == [True, False, False, True, False]
    A = np.array([[-2.0, 0.5], [-2.0, 1.0], [2.0, 0.0]])
    B = np.array([[2.0, 0.5], [2.0, 1.0], [3.0, 0.0]])
    # a chord, a tangent (free), outside
    assert c.segment_enters(A, B, EDGE_TOLERANCE).tolist() == [True, False, False]


# ------------------------------------------------------------------------------- scenes
def test_grid_scene_is_unchanged_by_the_new_fields():
    s = SceneDistribution().sample(3)
    assert s.is_grid and s.has_default_radii and s.workspace is None
    assert "geometry" not in s.to_dict()
    same = Scene(s.obstacles, s.goals, s.agent, s.others,
                 workspace=Rectangle(tuple(WORKSPACE_LOW), tuple(WORKSPACE_HIGH)))
    assert same == s and same.is_grid  # the paper's W is stored as None


def test_general_scene_round_trips_and_pickles():
    s = general(others=[(1.5, -0.7, 0.0)], other_radii=[0.08], agent_radius=0.1)
    assert not s.is_grid and not s.has_default_radii
    d = s.to_dict()
    assert d["geometry"]["workspace"] == WIDE.to_dict()
    assert Scene.from_dict(d) == s
    assert pickle.loads(pickle.dumps(s)) == s
    bad = dict(d, geometry=dict(d["geometry"], agent_radius=-1))
    with pytest.raises(CertificateError, match="agent_radius must be finite and >= 0"):
        Scene.from_dict(bad)


@pytest.mark.parametrize(
    "change, error, match",
    [
        (dict(agent_radius=-0.1), ValueError, "agent_radius must be finite and >= 0, got -0.1"),
        (dict(others=[(1.5, -0.7, 0)], other_radii=[-1.0]), ValueError, r"other_radii\[0\]"),
        (dict(other_radii=[0.1]), ValueError, "one radius per uncontrolled agent"),
        (dict(obstacle_shapes=[Circle((5.0, 5.0), 0.2)]), ValueError,
         r"obstacle_shapes\[0\] = Circle.* lies outside the workspace"),
        (dict(goal_shapes=[Point((-0.15, -0.5))]), ValueError,
         r"goal_shapes\[0\] \(centre \(-0.15, -0.5\)\) lies inside an obstacle"),
        (dict(agent=(1.0, 0.1, 0.0)), ValueError, "agent starts inside an obstacle"),
        (dict(others=[(-0.1, 0.0, 0.0)]), ValueError, r"others\[0\] starts inside an obstacle"),
        (dict(agent=(-1.9, 1.5, 0.0)), ValueError, "agent position .* outside the workspace"),
        (dict(obstacle_shapes=[Point((0, 0))]), TypeError, "must be a Rectangle or Circle"),
        (dict(workspace="big"), TypeError, "workspace must be a Rectangle"),
    ],
)
def test_bad_general_scenes_are_refused_by_name(change, error, match):
    with pytest.raises(error, match=match):
        general(**change)


def test_union_of_obstacles_edge_conventions():
    touching = general(obstacle_shapes=[Rectangle((-1.0, -0.5), (0.0, 0.5)),
                                        Rectangle((0.0, -0.5), (1.0, 0.5)),
                                        Rectangle((1.5, 0.5), (2.0, 1.0))],
                       goal_shapes=[Point((1.8, -0.8))])
    P = np.array([
        [0.0, 0.0],     # the seam of two touching rectangles: inside the union
        [0.0, 0.5],     # their common top edge: free (drive along it)
        [-0.5, 0.5],    # a free edge
        [2.0, 0.75],    # the workspace border beside an obstacle: no passage
        [1.75, 1.0],    # likewise (top border)
        [1.75, 0.5],    # the obstacle's free bottom edge
        [1.5 - 1e-10, 0.75],  # within EDGE_TOLERANCE of the edge counts as on it
    ])
    assert touching.in_obstacle(P).tolist() == [True, False, False, True, True, False, False]
    assert touching.in_workspace([[2.0, 1.0], [2.0 + 1e-12, 0.0]]).tolist() == [True, False]


def test_goal_regions_are_closed_and_points_have_a_tolerance():
    s = general(goal_shapes=[Point((1.8, 0.8), 0.1), Rectangle((-2.0, 0.6), (-1.6, 1.0))])
    P = [[1.8, 0.9], [1.8, 0.9001], [-1.6, 0.6], [-1.5999, 0.6]]
    assert s.in_goal(P).tolist() == [True, False, True, False]


def test_rasterised_masks_mark_the_covered_cells():
    s = general()
    # the rectangle x in [-0.3, 0], y in [-1, 0.2]: column 3 ([-0.5, 0]), rows 0..2
    assert s.obstacle_mask[:, 3].tolist() == [True, True, True, False, False]
    assert not s.obstacle_mask[:, 4].any()  # x = 0 is only the rectangle's edge
    assert np.argwhere(s.goal_mask).tolist() == [[4, 7]]  # the point goal's cell


def test_grid_scene_as_rectangles_has_the_same_sets():
    rng = np.random.default_rng(0)
    for seed in range(10):
        grid_scene = SceneDistribution().sample(seed)
        boxes = as_boxes(grid_scene)
        P = rng.uniform(WORKSPACE_LOW - 0.05, WORKSPACE_HIGH + 0.05, (3000, 2))
        # points on cell lines and corners, where the conventions matter
        k = rng.integers(0, 9, (3000, 2))
        Q = WORKSPACE_LOW + k * np.array(grid_scene.cell_size)
        for pts in (P, Q):
            np.testing.assert_array_equal(grid_scene.in_obstacle(pts), boxes.in_obstacle(pts))
            np.testing.assert_array_equal(grid_scene.in_goal(pts), boxes.in_goal(pts))
        np.testing.assert_array_equal(grid_scene.obstacle_mask, boxes.obstacle_mask)
        np.testing.assert_array_equal(grid_scene.goal_mask, boxes.goal_mask)


# ------------------------------------------------------------------------------ barrier
def test_default_radii_reproduce_the_papers_barrier_exactly():
    s = SceneDistribution(n_others=2).sample(5)
    explicit = Scene(s.obstacles, s.goals, s.agent, s.others, agent_radius=ROBOT_RADIUS,
                     other_radii=[ROBOT_RADIUS] * 2)
    P = np.random.default_rng(1).uniform(WORKSPACE_LOW, WORKSPACE_HIGH, (500, 2))
    d = np.min(np.linalg.norm(P[:, None] - s.other_positions[None], axis=-1), axis=1)
    free = ~s.in_obstacle(P)
    np.testing.assert_array_equal(barrier(P, explicit)[free], (d - BARRIER_MARGIN)[free])
    np.testing.assert_array_equal(barrier(P, explicit), barrier(P, s))


def test_radii_enter_the_barrier_as_their_sum_plus_the_papers_clearance():
    s = general(others=[(1.5, -0.7, 0.0), (-1.0, 0.5, 0.0)], agent_radius=0.1,
                other_radii=[0.2, 0.055])
    p = np.array([[1.5, -0.2]])  # 0.5 from the first, ~2.6 from the second
    clearance = BARRIER_MARGIN - 2 * ROBOT_RADIUS
    assert barrier(p, s)[0] == pytest.approx(0.5 - (0.1 + 0.2) - clearance, abs=1e-12)
    np.testing.assert_allclose(s.collision_distances(), [0.3, 0.155], rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="different radii"):
        barrier(p, s, np.zeros((3, 2)))
    assert barrier([[1.0, 0.0]], s)[0] == -5.0  # in the circle
    lone = general()
    assert barrier([[0.5, 0.5]], lone)[0] == pytest.approx(math.hypot(4.0, 2.0))


# ------------------------------------------------------------------------------- S(w)
def test_general_field_in_an_empty_workspace_is_euclidean():
    s = general(obstacle_shapes=[], goal_shapes=[Point((1.8, 0.8), 0.05)])
    f = distance_field(s)
    assert f.spacing == 0.05 and f.subdivisions == 0 and f.xs[0] == -2.0 and f.ys[-1] == 1.0
    P = np.random.default_rng(2).uniform([-2, -1], [2, 1], (2000, 2))
    exact = np.maximum(np.linalg.norm(P - [1.8, 0.8], axis=1) - 0.05, 0.0)
    far = exact > 0.3
    assert np.all(f(P)[far] >= exact[far] - 0.02)
    assert np.all(f(P)[far] <= 1.0107 * exact[far] + 0.02)


def test_general_field_goes_around_a_circle():
    s = general(workspace=Rectangle((-1.5, -1.0), (1.5, 1.0)),
                obstacle_shapes=[Circle((0.0, 0.0), 0.5)], goal_shapes=[Point((1.2, 0.0))],
                agent=(-1.2, 0.5, 0.0))
    f = distance_field(s)
    # from (-1.2, 0) around the disc to (1.2, 0): two tangents and an arc
    t = math.sqrt(1.2**2 - 0.5**2)
    arc = 0.5 * (math.pi - 2 * math.acos(0.5 / 1.2))
    exact = 2 * t + arc - 0.05
    value = float(f([[-1.2, 0.0]])[0])
    assert exact - 0.01 <= value <= 1.0107 * exact + 0.02
    assert value > 2.4 - 0.05 + 0.05  # more than the straight line through the disc


def test_general_field_closes_seams_squeezes_and_border_strips():
    # a wall of two touching rectangles from the bottom border to the top border, with a
    # squeeze corner at its middle: the goal behind it is unreachable from the left
    wall = [Rectangle((-0.2, -1.0), (0.0, 0.0)), Rectangle((0.0, 0.0), (0.2, 1.0))]
    s = general(obstacle_shapes=wall, goal_shapes=[Point((1.5, 0.0))])
    f = distance_field(s)
    left = float(f([[-1.0, 0.0]])[0])
    assert left >= f.unreachable_value - 1e-9
    seam = general(obstacle_shapes=[Rectangle((-0.2, -1.0), (0.0, 1.0)),
                                    Rectangle((0.0, -1.0), (0.2, 1.0))],
                   goal_shapes=[Point((1.5, 0.0))])
    assert float(distance_field(seam)([[-1.0, 0.0]])[0]) >= distance_field(seam).unreachable_value


def test_grid_scene_as_rectangles_gives_nearly_the_same_S():
    spacing = 0.06  # the coarser axis of either lattice
    for seed in range(12):
        grid_scene = SceneDistribution().sample(seed)
        f_grid = distance_field(grid_scene)
        f_box = DistanceField.from_scene(as_boxes(grid_scene))
        P = np.random.default_rng(seed).uniform(WORKSPACE_LOW, WORKSPACE_HIGH, (3000, 2))
        P = P[~grid_scene.in_obstacle(P) & (f_grid(P) < f_grid.unreachable_value)]
        # leave out the grid builder's documented artefact: one lattice square at a squeeze
        corners = _squeeze_corners(grid_scene)
        if corners.size:
            near = np.min(np.linalg.norm(P[:, None] - corners[None], axis=-1), axis=1)
            P = P[near > 2 * spacing]
        err = np.abs(f_grid(P) - f_box(P))
        assert np.quantile(err, 0.99) <= spacing, seed
        assert err.max() <= 3 * spacing, seed


def _squeeze_corners(scene: Scene) -> np.ndarray:
    rows, cols = scene.grid_shape
    k = np.stack(np.meshgrid(np.arange(cols + 1), np.arange(rows + 1)), -1).reshape(-1, 2)
    C = WORKSPACE_LOW + k * np.array(scene.cell_size)
    sq = geometry.squeeze_points(C, scene.obstacle_regions, WORKSPACE_LOW, WORKSPACE_HIGH,
                                 EDGE_TOLERANCE)
    return C[sq]


def test_grid_scenes_keep_the_cell_aligned_builder():
    s = SceneDistribution().sample(0)
    f = distance_field(s)
    assert f.spacing is None and f.free_nodes is None and f.subdivisions == 8


def test_general_field_errors():
    with pytest.raises(ValueError, match="spacing must be finite and > 0"):
        DistanceField.from_scene(general(), spacing=0.0)
    with pytest.raises(ValueError, match="at least one goal"):
        DistanceField.from_scene(general(goal_shapes=[]))


# ------------------------------------------------------------------ feasibility and MPC
def test_feasibility_uses_the_scene_geometry():
    s = general(agent=(0.55, 0.0, 0.0))
    prob = WaypointProblem(s, s.agent, kernel="numpy")
    W = np.array([[0.75, 0.0], [0.4, 0.0], [0.55, 0.15]])  # in the circle, free, free
    ok = prob.feasible(W)
    assert ok.tolist() == [False, True, True]
    assert prob.cost(W)[0] == MPCConfig().infeasible_cost
    auto = WaypointProblem(s, s.agent, kernel="auto")
    V = auto.space.sample(300, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(auto.feasible(V), prob.feasible(V))
    np.testing.assert_array_equal(auto.cost(V), prob.cost(V))
    # the annulus is cut by this scene's workspace, not W
    near_edge = WaypointProblem(general(agent=(1.95, -0.95, 0.0)), (1.95, -0.95, 0.0))
    pts = near_edge.space.sample(500, rng=np.random.default_rng(1))
    assert np.all(pts <= [2.0, 1.0]) and np.any(pts[:, 0] > 1.6)


def test_radii_change_feasibility():
    base = dict(others=[(-1.0, 0.0, 0.0)], agent=(-1.4, 0.0, 0.0))
    small = general(**base)
    big = general(**base, other_radii=[0.3])
    W = np.array([[-1.25, 0.0]])
    assert WaypointProblem(small, small.agent).feasible(W)[0]
    assert not WaypointProblem(big, big.agent).feasible(W)[0]


def test_grid_scene_as_rectangles_has_the_same_feasible_waypoints():
    for seed in range(5):
        grid_scene = SceneDistribution().sample(seed)
        boxes = as_boxes(grid_scene)
        a = WaypointProblem(grid_scene, grid_scene.agent, kernel="numpy")
        b = WaypointProblem(boxes, boxes.agent)
        W = a.space.sample(300, rng=np.random.default_rng(seed))
        np.testing.assert_array_equal(a.feasible(W), b.feasible(W))


def test_waypoint_mpc_reaches_a_point_goal_around_shapes():
    s = general()
    mpc = PercentileMPC(rng=0)
    x = np.array(s.agent)
    for _ in range(1500):
        x = unicycle_step(x, mpc.solve(x, s).control, 0.033)
        assert not s.in_obstacle(x[:2]) and s.in_workspace(x[:2])
        if s.in_goal(x[:2]):
            break
    assert s.in_goal(x[:2])


def _certificate(mpc: PercentileMPC) -> CalibrationCertificate:
    cfg = mpc.configuration()
    return CalibrationCertificate(bound=0.03, epsilon=0.01, confidence=1 - 0.99**459,
                                  n_environments=459, n_samples=mpc.config.n_samples,
                                  config_hash=config_hash(cfg), config=cfg)


def test_certificate_refuses_another_dt_and_says_to_recalibrate():
    paper = PercentileMPC()
    faster = PercentileMPC(config=MPCConfig(dt=0.02))
    assert faster.config_hash() != paper.config_hash()
    with pytest.raises(CertificateMismatchError, match=r"mpc\.dt.*recalibrate"):
        faster.attach(_certificate(paper))
    faster.attach(_certificate(faster))  # its own dt: accepted


# -------------------------------------------------------------- a general distribution
def test_shape_scene_distribution_draws_valid_reachable_scenes():
    dist = ShapeSceneDistribution(workspace=((-2.0, -1.0), (2.0, 1.0)), n_others=2,
                                  other_radius=0.07)
    for seed in range(5):
        s = dist.sample(seed)
        assert s == dist.sample(seed)  # everything from the seed
        assert len(s.obstacle_shapes) == 6 and len(s.goal_shapes) == 1
        assert s.workspace == WIDE and s.other_radii == (0.07, 0.07)
        poses = np.array([s.agent, *s.others])[:, :2]
        assert not s.in_obstacle(poses).any()
        f = distance_field(s)
        assert float(f(poses[:1])[0]) < f.unreachable_value
    assert dist.sample(0) != dist.sample(1)
    d = dist.to_dict()
    assert d["kind"] == "nmpc_gap.ShapeSceneDistribution" and d["workspace"][1] == [2.0, 1.0]
    mpc = PercentileMPC(scene_distribution=dist)
    assert mpc.config_hash() != PercentileMPC().config_hash()


def test_shape_scene_distribution_errors():
    with pytest.raises(ValueError, match="low < high"):
        ShapeSceneDistribution(workspace=((0.0, 0.0), (0.0, 1.0)))
    with pytest.raises(ValueError, match="circle_radius must have low <= high"):
        ShapeSceneDistribution(circle_radius=(0.3, 0.1))
    with pytest.raises(ValueError, match=r"rectangle_size\[0\] must be finite and > 0"):
        ShapeSceneDistribution(rectangle_size=(-0.1, 0.2))
    crowded = ShapeSceneDistribution(n_circles=0, n_rectangles=1, rectangle_size=(5.0, 5.0),
                                     max_tries=3)
    with pytest.raises(RuntimeError, match="max_tries=3"):
        crowded.sample(0)
