"""The percentile waypoint MPC (eqs. NMPC-A/B): model parity, constraints, ties, certificates."""

import json

import numpy as np
import pytest

from nmpc_gap import CertificateError
from nmpc_gap.arena.fallback import fallback_controls, safest_control
from nmpc_gap.arena.scene import Scene, SceneDistribution, barrier, sample_scene
from nmpc_gap.arena.unicycle import (
    COLLISION_DISTANCE,
    U_HIGH,
    U_LOW,
    lyapunov_control,
    lyapunov_rollout,
    unicycle_step,
)
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC, WaypointProblem
from nmpc_gap.mpc.certificate import CalibrationCertificate, CertificateMismatchError, config_hash


def test_rollout_is_the_unicycle_rollout_with_the_configured_model():
    scene = sample_scene(0)
    cfg = MPCConfig(horizon=7, dt=0.02, linear_gain=0.5, angular_gain=2.0)
    prob = WaypointProblem(scene, scene.agent, config=cfg)
    W = prob.space.sample(500, np.random.default_rng(0))
    expected = lyapunov_rollout(scene.agent, W, 7, dt=0.02, linear_gain=0.5, angular_gain=2.0)
    np.testing.assert_array_equal(prob.rollout(W), expected)
    assert prob.rollout(W).shape == (7, 500, 2)


def test_cost_is_S_where_feasible_else_100():
    scene = sample_scene(3)
    prob = WaypointProblem(scene, scene.agent)
    W = prob.space.sample(2000, np.random.default_rng(0))
    ok = prob.feasible(W)
    J = prob.cost(W)
    np.testing.assert_array_equal(J[~ok], 100.0)
    np.testing.assert_allclose(J[ok], prob.field(W[ok]))
    h = barrier(lyapunov_rollout(scene.agent, W, 5), scene, prob.others, 0.18)
    np.testing.assert_array_equal(ok, (h >= 0).all(axis=0) & ~scene.in_obstacle(W))


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_waypoint_inside_an_obstacle_is_infeasible(kernel):
    pytest.importorskip("numba")
    # robot in cell (2, 3) facing the obstacle cell (2, 4) to its right, 4 cm from its edge;
    # the waypoint 1.5 cm inside the obstacle: the 5-step rollout stays out (it moves ~7 mm)
    scene = Scene(obstacles=((2, 4),), goals=((2, 7),), agent=(-0.04, 0.0, 0.0), others=())
    prob = WaypointProblem(scene, scene.agent, kernel=kernel)
    inside = np.array([[0.015, 0.0]])
    assert scene.in_obstacle(inside).all()
    assert (barrier(prob.rollout(inside), scene, np.zeros((0, 2))) >= 0).all()
    np.testing.assert_array_equal(prob.cost(inside), 100.0)
    outside = np.array([[-0.1, 0.1]])
    assert prob.cost(outside)[0] < 100.0


def test_annulus_space():
    scene = sample_scene(4)
    prob = WaypointProblem(scene, scene.agent)
    W = prob.space.sample(1000, 0)
    r = np.linalg.norm(W - np.array(scene.agent[:2]), axis=1)
    assert (r >= 0.05 - 1e-12).all() and (r <= 0.2 + 1e-12).all()


def test_solve_returns_best_feasible_waypoint_and_clipped_control():
    scene = sample_scene(5)
    mpc = PercentileMPC(rng=0)
    sol = mpc.solve(scene.agent, scene)
    assert sol.feasible and not sol.fallback
    assert sol.cost == sol.result.costs.min()
    assert (sol.control >= U_LOW).all() and (sol.control <= U_HIGH).all()
    np.testing.assert_allclose(sol.control, lyapunov_control(np.array(scene.agent), sol.waypoint))
    assert sol.gap_bound is None


def test_fallback_when_nothing_is_feasible():
    # another agent sits on top of the robot: every rollout violates the 0.18 m margin; the
    # fallback backs straight away from it (issue 14: no longer a fixed "stop and turn")
    scene = Scene(
        obstacles=((0, 0),), goals=((4, 7),), agent=(0.0, 0.0, 0.0), others=((0.01, 0.0, 0.0),)
    )
    sol = PercentileMPC(rng=0).solve(scene.agent, scene)
    assert sol.fallback and not sol.feasible and sol.cost == 100.0
    np.testing.assert_array_equal(sol.control, [-0.2, 0.0])
    np.testing.assert_array_equal(sol.waypoint, scene.agent[:2])


def _fallback_scores(prob: WaypointProblem) -> tuple[np.ndarray, np.ndarray]:
    controls = fallback_controls(prob.config.fallback_turn_rate)
    _, score = safest_control(prob.scene, prob.state, prob.others_trajectory, controls,
                              dt=prob.config.dt, margin=prob.config.barrier_margin)
    return controls, score


def _min_distance(prob: WaypointProblem, control) -> float:
    x = np.array(prob.state)
    dist = []
    for j in range(prob.config.horizon):
        x = unicycle_step(x, control)
        dist.append(np.min(np.linalg.norm(prob.others_trajectory[j] - x[:2], axis=1)))
    return float(min(dist))


def test_fallback_escapes_a_robot_approaching_head_on():
    # the other robot 0.16 m ahead drives at the robot at 0.4 m/s (constant-velocity prediction):
    # standing still it is within the collision distance 0.11 m after 5 steps, backing away not
    scene = Scene(obstacles=((0, 0),), goals=((4, 7),), agent=(-0.6, 0.0, 0.0),
                  others=((-0.44, 0.0, np.pi),))
    cfg = MPCConfig(others_prediction="constant_velocity")
    prob = WaypointProblem(scene, scene.agent, config=cfg, others_velocity=[[-0.4, 0.0]])
    sol = PercentileMPC(cfg, rng=0).solve(scene.agent, scene, others_velocity=[[-0.4, 0.0]])
    assert sol.fallback
    stop = [0.0, cfg.fallback_turn_rate]
    assert _min_distance(prob, stop) < COLLISION_DISTANCE
    assert _min_distance(prob, sol.control) > COLLISION_DISTANCE
    np.testing.assert_array_equal(sol.control, prob.fallback_control())
    np.testing.assert_array_equal(sol.control, [-0.2, 0.0])
    controls, score = _fallback_scores(prob)
    chosen = np.flatnonzero((controls == sol.control).all(axis=1))[0]
    assert score[chosen] == score.max() > score[0]


def test_fallback_stays_stop_and_turn_when_nothing_is_better():
    # squeezed between two robots 0.15 m ahead and behind: every motion gets nearer to one
    turn = -0.5
    cfg = MPCConfig(fallback_turn_rate=turn)
    scene = Scene(obstacles=((0, 0),), goals=((4, 7),), agent=(-0.6, 0.0, 0.0),
                  others=((-0.45, 0.0, 0.0), (-0.75, 0.0, 0.0)))
    sol = PercentileMPC(cfg, rng=0).solve(scene.agent, scene)
    assert sol.fallback
    np.testing.assert_array_equal(sol.control, [0.0, turn])
    # facing an obstacle 1 cm ahead with a robot 0.15 m behind: forward enters the obstacle,
    # backward nears the robot
    wall = Scene(obstacles=((2, 4),), goals=((4, 7),), agent=(-0.01, 0.0, 0.0),
                 others=((-0.16, 0.0, 0.0),))
    prob = WaypointProblem(wall, wall.agent, config=cfg)
    controls, score = _fallback_scores(prob)
    assert np.all(score[controls[:, 0] > 0] == -np.inf)
    np.testing.assert_array_equal(prob.fallback_control(), [0.0, turn])
    # no other robot: the barrier is constant, every admissible candidate ties
    alone = WaypointProblem(wall, wall.agent, np.zeros((0, 2)), config=cfg)
    np.testing.assert_array_equal(alone.fallback_control(), [0.0, turn])


def test_fallback_never_enters_an_obstacle_or_leaves_w():
    # random scenes, the robot within 3 cm of an obstacle or of W's edge with random heading and
    # two others 0.11-0.2 m away: the chosen constant control's rollout stays free, and it
    # scores the best of the candidates
    g = np.random.default_rng(3)
    dist = SceneDistribution(n_others=2)
    near = np.array([[0.03, 0.0], [-0.03, 0.0], [0.0, 0.03], [0.0, -0.03]])
    tested = 0
    while tested < 60:
        scene = dist.sample(g)
        p = g.uniform([-1.6, -1.2], [1.6, 1.2])
        probes = p + near
        if scene.in_obstacle(p) or not (scene.in_obstacle(probes).any()
                                         or not scene.in_workspace(probes).all()):
            continue
        angles = g.uniform(0, 2 * np.pi, 2)
        others = p + g.uniform(0.11, 0.2, (2, 1)) * np.column_stack([np.cos(angles),
                                                                     np.sin(angles)])
        state = (*p, g.uniform(0, 2 * np.pi))
        prob = WaypointProblem(scene, state, others)
        u = prob.fallback_control()
        x = np.array(state)
        for _ in range(prob.config.horizon):
            x = unicycle_step(x, u)
            assert scene.in_workspace(x[:2]) and not scene.in_obstacle(x[:2])
        controls, score = _fallback_scores(prob)
        assert score[(controls == u).all(axis=1)].max() == score.max()
        tested += 1


def test_fallback_candidates():
    c = fallback_controls(0.7)
    assert c.shape == (26, 2)
    np.testing.assert_array_equal(c[0], [0.0, 0.7])
    assert (c >= U_LOW).all() and (c <= U_HIGH).all()
    assert len({tuple(row) for row in c[1:]}) == 25
    with pytest.raises(ValueError, match="turn_rate must be in"):
        fallback_controls(4.0)


def test_act_plans_from_the_exact_state_in_info():
    scene = sample_scene(5)
    agent = np.array(scene.agent)
    obs = {"agent": agent.astype(np.float32), "others": np.array(scene.others, np.float32)}
    # info's exact state differs from the observation (here: turned by pi, others elsewhere)
    exact = agent + [0.0, 0.0, np.pi]
    others = np.array(scene.others) + [0.3, 0.0, 0.0]
    info = {"scene": scene, "agent_state": exact, "others_state": others}
    u = PercentileMPC(rng=0).act(obs, info)
    control = PercentileMPC(rng=0).solve(exact, scene, others).control
    np.testing.assert_array_equal(u, control.astype(np.float32))  # act: the action space's dtype
    assert not np.allclose(u, PercentileMPC(rng=0).solve(obs["agent"], scene,
                                                         obs["others"]).control)
    # without the exact state, the observation is used
    u_obs = PercentileMPC(rng=0).act(obs, {"scene": scene})
    np.testing.assert_array_equal(u_obs, PercentileMPC(rng=0).solve(
        obs["agent"], scene, obs["others"]).control.astype(np.float32))
    with pytest.raises(ValueError, match="act needs"):
        PercentileMPC().act({"agent": obs["agent"]}, {"scene": scene})


def test_ties_on_goal_plateau_prefer_goal_centre():
    # robot just outside a goal cell: many waypoints land in the goal (S = 0)
    scene = Scene(obstacles=(), goals=((2, 4),), agent=(0.0 - 0.05, 0.0, 0.0), others=())
    prob = WaypointProblem(scene, scene.agent)
    mpc = PercentileMPC(rng=1)
    sol = mpc.solve(scene.agent, scene)
    assert sol.cost == 0.0
    zero = sol.result.samples[sol.result.costs == 0.0]
    assert len(zero) > 1
    assert prob.tie_break(sol.waypoint[None])[0] == pytest.approx(prob.tie_break(zero).min())


def test_constant_velocity_prediction_changes_feasibility():
    scene = Scene(obstacles=(), goals=((4, 7),), agent=(0.0, 0.0, 0.0), others=((0.5, 0.0, 0.0),))
    cfg = MPCConfig(others_prediction="constant_velocity")
    still = WaypointProblem(scene, scene.agent, config=cfg)
    coming = WaypointProblem(scene, scene.agent, config=cfg, others_velocity=[[-2.0, 0.0]])
    W = still.space.sample(500, 0)
    assert still.feasible(W).mean() > coming.feasible(W).mean()
    np.testing.assert_allclose(coming.others_trajectory[-1], [[0.5 - 2.0 * 5 * 0.033, 0.0]])


def test_config_validation():
    with pytest.raises(ValueError, match="r_min must be <= r_max"):
        MPCConfig(r_min=0.3)
    with pytest.raises(ValueError, match="others_prediction must be one of"):
        MPCConfig(others_prediction="psychic")
    with pytest.raises(TypeError, match="n_samples must be an integer"):
        MPCConfig(n_samples=1.5)
    with pytest.raises(ValueError, match="state must be a finite pose"):
        WaypointProblem(sample_scene(0), [0.0, np.nan, 0.0])


def _certificate(mpc: PercentileMPC, bound=0.03, failures=0) -> CalibrationCertificate:
    cfg = mpc.configuration()
    return CalibrationCertificate(
        bound=bound,
        epsilon=0.01,
        confidence=1 - 0.99**459,
        n_environments=459,
        n_samples=mpc.config.n_samples,
        config_hash=config_hash(cfg),
        config=cfg,
        failures=failures,
        failed=[[3, "nan"]] if failures else [],
    )


def test_certificate_attach_and_round_trip(tmp_path):
    mpc = PercentileMPC(rng=0)
    path = tmp_path / "cert.json"
    _certificate(mpc).to_json(path)
    loaded = PercentileMPC.from_certificate(path, rng=0)
    sol = loaded.solve(*(lambda s: (s.agent, s))(sample_scene(2)))
    assert sol.gap_bound == 0.03 and sol.epsilon == 0.01
    assert sol.confidence == pytest.approx(1 - 0.99**459)


def test_mismatched_certificate_refused_naming_fields(tmp_path):
    path = tmp_path / "cert.json"
    _certificate(PercentileMPC()).to_json(path)
    other = PercentileMPC(
        MPCConfig(n_samples=500), scene_distribution=SceneDistribution(n_others=2)
    )
    with pytest.raises(CertificateMismatchError) as err:
        other.attach(path)
    assert "mpc.n_samples: certificate 300, controller 500" in str(err.value)
    assert "scene_distribution.n_others" in str(err.value)


def test_tampered_or_failed_certificate_refused(tmp_path):
    mpc = PercentileMPC()
    data = _certificate(mpc).to_dict()
    data["config"]["mpc"]["horizon"] = 7  # edited without updating the hash
    with pytest.raises(CertificateError, match="config_hash does not match"):
        CalibrationCertificate.from_dict(json.loads(json.dumps(data)))
    with pytest.raises(CertificateError, match="failed environment"):
        mpc.attach(_certificate(mpc, failures=1))


@pytest.mark.parametrize("prediction", ["static", "constant_velocity"])
def test_compiled_kernel_gives_identical_feasibility(prediction):
    pytest.importorskip("numba")
    cfg = MPCConfig(others_prediction=prediction)
    dist = SceneDistribution(n_others=3)
    g = np.random.default_rng(7)
    for _ in range(40):
        scene = dist.sample(g)
        vel = g.normal(scale=0.2, size=(3, 2))
        a = WaypointProblem(scene, scene.agent, config=cfg, others_velocity=vel, kernel="numpy")
        b = WaypointProblem(scene, scene.agent, config=cfg, others_velocity=vel, kernel="numba")
        W = a.space.sample(2000, g)
        np.testing.assert_array_equal(a.feasible(W), b.feasible(W))
        np.testing.assert_array_equal(a.cost(W), b.cost(W))
