"""The percentile waypoint MPC (eqs. NMPC-A/B): model parity, constraints, ties, certificates."""

import json

import numpy as np
import pytest

from nmpc_gap import CertificateError
from nmpc_gap.arena.scene import Scene, SceneDistribution, barrier, sample_scene
from nmpc_gap.arena.unicycle import U_HIGH, U_LOW, lyapunov_control, lyapunov_rollout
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
    # another agent sits on top of the robot: every rollout violates the 0.18 m margin
    scene = Scene(
        obstacles=((0, 0),), goals=((4, 7),), agent=(0.0, 0.0, 0.0), others=((0.01, 0.0, 0.0),)
    )
    sol = PercentileMPC(rng=0).solve(scene.agent, scene)
    assert sol.fallback and not sol.feasible and sol.cost == 100.0
    np.testing.assert_array_equal(sol.control, [0.0, MPCConfig().fallback_turn_rate])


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
