"""The arena's waypoint MPC as an instance of the generic contract (issue 12): the
``SamplingMPC`` built from the arena's parts equals the preset, the numba kernel never stands in
for a user's part, and ``act`` works from the observation alone and on a vector env's batch."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

import nmpc_gap.arena.waypoint_sampling as waypoint_sampling
from nmpc_gap import (
    MPCConfig,
    PercentileMPC,
    SamplingMPC,
    Scene,
    WaypointProblem,
    lyapunov_control,
    sample_scene,
    unicycle_step,
    waypoint_parts,
    waypoint_sampling_mpc,
)
from nmpc_gap._version import __version__
from nmpc_gap.arena.kernel_support import kernel_unsupported
from nmpc_gap.arena.observations import scene_from_observation
from nmpc_gap.arena.waypoint import numba_kernels
from nmpc_gap.mpc.certificate import config_hash

HAS_NUMBA = numba_kernels() is not None


def random_steps(n_scenes, per_scene, seed):
    """``(scene, state, others, velocity)`` near each scene's start, others moved and moving."""
    g = np.random.default_rng(seed)
    for s in range(n_scenes):
        scene = sample_scene(seed + s, n_others=2)
        for _ in range(per_scene):
            p = np.clip(np.array(scene.agent[:2]) + g.uniform(-0.3, 0.3, 2), [-1.6, -1.2],
                        [1.6, 1.2])
            state = np.array([*p, g.uniform(0.0, 2 * np.pi)])
            others = scene.other_positions + g.uniform(-0.2, 0.2, (2, 2))
            yield scene, state, others, g.uniform(-0.1, 0.1, (2, 2))


# ------------------------------------------------- item 1: the preset as a SamplingMPC
@pytest.mark.parametrize("kernel", ["numpy", "auto"])
@pytest.mark.parametrize("prediction", ["static", "constant_velocity"])
def test_sampling_mpc_of_the_arena_equals_the_preset(kernel, prediction):
    cfg = MPCConfig(others_prediction=prediction)
    preset = PercentileMPC(cfg, kernel=kernel)
    for i, (scene, x, others, vel) in enumerate(random_steps(25, 4, seed=11)):
        generic = waypoint_sampling_mpc(scene, cfg)
        a = preset.solve(x, scene, others, rng=i, others_velocity=vel)
        b = generic.solve(x, rng=i, params={"others": others, "others_velocity": vel})
        # same space and generator use: the same samples, then the same costs and choice
        np.testing.assert_array_equal(a.result.samples, b.result.samples)
        np.testing.assert_array_equal(a.result.costs, b.result.costs)
        assert a.cost == b.cost and a.feasible == b.feasible and a.fallback == b.fallback
        if a.feasible:
            np.testing.assert_array_equal(a.waypoint, b.decision)
        np.testing.assert_allclose(a.control, b.control, rtol=0, atol=1e-12)


def test_step_problem_cost_and_feasibility_equal_the_preset_problem():
    for scene, x, others, _ in random_steps(10, 3, seed=5):
        W = WaypointProblem(scene, x, others, kernel="numpy")
        Z = W.space.sample(400, 0)
        step = waypoint_sampling_mpc(scene).problem(x, params={"others": others})
        np.testing.assert_array_equal(step.cost(Z), W.cost(Z))
        np.testing.assert_array_equal(step.feasible(Z), W.feasible(Z))
        np.testing.assert_array_equal(step.space.sample(50, 1), W.space.sample(50, 1))


def test_fallback_is_the_presets_safest_constant_control():
    scene = sample_scene(3, n_others=1)
    x = np.array(scene.agent)
    others = x[None, :2] + [0.02, 0.0]  # another robot on top of ours: nothing is feasible
    a = PercentileMPC().solve(x, scene, others, rng=0)
    b = waypoint_sampling_mpc(scene).solve(x, rng=0, params={"others": others})
    assert a.fallback and b.fallback and not b.feasible
    np.testing.assert_array_equal(a.control, b.control)


def test_parts_are_the_arenas_model_and_controller():
    parts = waypoint_parts(sample_scene(0))
    g = np.random.default_rng(0)
    X = np.column_stack([g.uniform(-1, 1, (50, 2)), g.uniform(0, 2 * np.pi, 50)])
    Z = X[:, :2] + g.uniform(-0.2, 0.2, (50, 2))
    U = parts["policy"](X, Z, 0)
    np.testing.assert_allclose(U, lyapunov_control(X, Z), rtol=0, atol=1e-12)
    nxt = parts["dynamics"](X, U)
    ref = unicycle_step(X, U)
    np.testing.assert_allclose(nxt[:, :2], ref[:, :2], rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.mod(nxt[:, 2], 2 * np.pi), ref[:, 2], rtol=0, atol=1e-12)


def test_one_part_replaced_changes_the_solution():
    scene = sample_scene(0)
    parts = waypoint_parts(scene)
    frozen = SamplingMPC(**{**parts, "dynamics": lambda X, U: X + 0.0})  # a robot that is stuck
    x = np.array(scene.agent)
    assert waypoint_sampling_mpc(scene).solve(x, rng=0).feasible
    sol = frozen.solve(x, rng=0)  # the barrier at its start only: every waypoint is feasible
    assert sol.feasible
    np.testing.assert_array_equal(sol.result.samples,
                                  waypoint_sampling_mpc(scene).solve(x, rng=0).result.samples)


def test_generic_arena_mpc_refuses_a_pose_outside_w_and_bad_others():
    mpc = waypoint_sampling_mpc(sample_scene(0))
    with pytest.raises(ValueError, match="workspace"):
        mpc.solve([5.0, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"params\['others'\]"):
        mpc.solve(sample_scene(0).agent, params={"others": np.zeros((2, 4))})
    with pytest.raises(ValueError, match=r"params\['others_velocity'\] must have shape"):
        waypoint_sampling_mpc(sample_scene(0), MPCConfig(others_prediction="constant_velocity")
                              ).solve(sample_scene(0).agent, params={"others_velocity": [1.0]})
    with pytest.raises(TypeError, match="params must be a dict"):
        mpc.solve(sample_scene(0).agent, params=[1.0])
    with pytest.raises(TypeError, match="scene must be a Scene"):
        waypoint_sampling_mpc("corridor")


def test_paper_preset_configuration_and_hash_are_unchanged():
    """The paper's problem keeps 0.1's configuration and hash (its certificates still attach);
    the default adds the line-of-sight rule, so it has its own hash."""
    paper = PercentileMPC(MPCConfig(line_of_sight=False))
    cfg = paper.configuration()
    assert cfg == {
        "mpc": {"n_samples": 300, "horizon": 5, "dt": 0.033, "r_min": 0.05, "r_max": 0.2,
                "infeasible_cost": 100.0, "barrier_margin": 0.18, "linear_gain": 0.8,
                "angular_gain": 3.0, "others_prediction": "static", "fallback_turn_rate": 1.0},
        "scene_distribution": {"kind": "nmpc_gap.SceneDistribution", "n_obstacles": 8,
                               "n_goals": 3, "n_others": 1, "grid_shape": [5, 8],
                               "max_tries": 10000, "min_separation": 0.0},
        "package_version": __version__,
    }
    assert paper.config_hash() == config_hash(cfg)
    if __version__ == "0.1.0":  # the hash existing certificates of 0.1.0 carry
        assert paper.config_hash() == (
            "cc9e622726e9134e9aff96337f8adcc158850ce77d0db31b6338fe86b8a8e430")
    default = PercentileMPC().configuration()
    assert default["mpc"] == {**cfg["mpc"], "line_of_sight": True}
    assert PercentileMPC().config_hash() != paper.config_hash()
    for c in (MPCConfig(), MPCConfig(line_of_sight=False)):  # to_dict / from_dict round trip
        assert MPCConfig.from_dict(c.to_dict()) == c
    with pytest.raises(TypeError, match="line_of_sight must be True or False, got 'yes'"):
        MPCConfig(line_of_sight="yes")


def test_waypoint_sampling_doctests():
    assert doctest.testmod(waypoint_sampling, raise_on_error=False).failed == 0


# --------------------------------------- item 2: the kernel is the built-in model only
class Displaced(WaypointProblem):
    """A user's model whose rollout leaves W at once: every waypoint is infeasible."""

    def rollout(self, waypoints):
        return super().rollout(waypoints) + 10.0


class DisplacedMPC(PercentileMPC):
    def problem(self, state, scene, others=None, *, others_velocity=None):
        return Displaced(scene, state, others, self.config, others_velocity=others_velocity,
                         kernel=self.kernel)


@pytest.mark.parametrize("kernel", ["numpy", "auto"])
def test_an_overridden_rollout_is_never_replaced_by_the_kernel(kernel):
    for seed in range(10):
        scene = sample_scene(seed)
        prob = Displaced(scene, scene.agent, kernel=kernel)
        W = prob.space.sample(300, seed)
        assert not prob.feasible(W).any()
        assert np.all(prob.cost(W) == 100.0)
        sol = DisplacedMPC(kernel=kernel).solve(scene.agent, scene, rng=seed)
        assert sol.fallback and not sol.feasible
        # the built-in problem has feasible waypoints there
        assert WaypointProblem(scene, scene.agent, kernel=kernel).feasible(W).any()


@pytest.mark.skipif(not HAS_NUMBA, reason="numba not installed")
def test_numba_refuses_a_part_it_cannot_run():
    scene = sample_scene(0)
    with pytest.raises(ValueError, match=r"kernel='numba'.*Displaced.rollout overridden"):
        Displaced(scene, scene.agent, kernel="numba")
    assert WaypointProblem(scene, scene.agent, kernel="numba")._kernels is not None


def test_kernel_unsupported_names_every_override_and_scene_kind():
    class Costly(WaypointProblem):
        def cost(self, waypoints):
            return super().cost(waypoints) + 1.0

        def feasible(self, waypoints):
            return super().feasible(waypoints)

    class MyScene(Scene):
        pass

    scene = sample_scene(0)
    assert kernel_unsupported(WaypointProblem, WaypointProblem, scene) == []
    assert kernel_unsupported(Costly, WaypointProblem, scene) == ["Costly.feasible overridden",
                                                 "Costly.cost overridden"]
    mine = MyScene(scene.obstacles, scene.goals, scene.agent, scene.others)
    assert kernel_unsupported(WaypointProblem, WaypointProblem, mine) == ["a scene of type MyScene"]
    assert WaypointProblem(mine, mine.agent)._kernels is None


def test_an_overridden_scene_test_is_never_replaced_by_the_kernel():
    class Walled(Scene):
        """Everything is an obstacle."""

        def in_obstacle(self, points):
            return np.ones(np.shape(points)[:-1], dtype=bool)

    base = sample_scene(1)
    scene = Walled(base.obstacles, base.goals, base.agent, base.others)
    prob = WaypointProblem(scene, scene.agent, kernel="auto")
    assert not prob.feasible(prob.space.sample(200, 0)).any()


def test_a_general_scene_runs_the_numpy_path_and_the_generic_form_follows_it():
    Circle = pytest.importorskip("nmpc_gap.arena.geometry").Circle
    scene = Scene(obstacles=(), goals=((2, 7),), agent=(-1.0, 0.0, 0.0),
                  obstacle_shapes=(Circle((-0.85, 0.0), 0.1),))
    assert kernel_unsupported(WaypointProblem, WaypointProblem, scene) == [
        "a general scene geometry (workspace, shapes or radii)"]
    auto = WaypointProblem(scene, scene.agent, kernel="auto")
    W = auto.space.sample(500, 0)
    np.testing.assert_array_equal(
        auto.feasible(W), WaypointProblem(scene, scene.agent, kernel="numpy").feasible(W))
    assert not auto.feasible(W[np.hypot(W[:, 0] + 0.85, W[:, 1]) < 0.1]).any()
    a = PercentileMPC().solve(scene.agent, scene, rng=0)
    b = waypoint_sampling_mpc(scene).solve(scene.agent, rng=0)
    np.testing.assert_array_equal(a.result.costs, b.result.costs)
    if HAS_NUMBA:
        with pytest.raises(ValueError, match="general scene geometry"):
            WaypointProblem(scene, scene.agent, kernel="numba")


# -------------------------------------------- item 3: act from the observation alone
def observation_of(scene, others=None):
    return {
        "agent": np.array(scene.agent, np.float32),
        "others": np.array(scene.others if others is None else others, np.float32),
        "obstacles": scene.obstacle_mask.astype(np.int8),
        "goals": scene.goal_mask.astype(np.int8),
    }


def test_act_from_the_observation_alone_rebuilds_the_scene():
    for seed in range(5):
        scene = sample_scene(seed)
        obs = observation_of(scene)
        rebuilt = scene_from_observation(obs)
        assert rebuilt.obstacles == scene.obstacles and rebuilt.goals == scene.goals
        assert scene_from_observation(observation_of(scene)) is rebuilt  # cached per layout
        u = PercentileMPC(rng=seed).act(obs)
        ref = PercentileMPC(rng=seed).solve(obs["agent"], scene, obs["others"]).control
        np.testing.assert_array_equal(u, ref.astype(np.float32))
        assert PercentileMPC(rng=seed).act(obs, None).shape == (2,)


def test_act_without_masks_or_scene_names_what_it_needs():
    scene = sample_scene(0)
    obs = observation_of(scene)
    with pytest.raises(ValueError, match="act needs"):
        PercentileMPC().act({"agent": obs["agent"], "others": obs["others"]})
    with pytest.raises(ValueError, match="act needs"):
        PercentileMPC().act({"others": obs["others"]})
    with pytest.raises(ValueError, match=r"\(B, 3\)"):
        PercentileMPC().act({**obs, "agent": np.zeros(4)})


def test_act_on_a_batch_of_observations_without_info():
    scenes = [sample_scene(s) for s in range(4)]
    obs = {k: np.stack([observation_of(s)[k] for s in scenes]) for k in observation_of(scenes[0])}
    u = PercentileMPC(rng=0).act(obs)
    assert u.shape == (4, 2)
    one = PercentileMPC(rng=0)
    ref = [one.act(observation_of(s)) for s in scenes]
    np.testing.assert_array_equal(u, np.array(ref))


def test_act_on_a_sync_vector_env_uses_each_robots_exact_state():
    gym = pytest.importorskip("gymnasium")
    import nmpc_gap.envs  # noqa: F401  (registers the environment)

    envs = gym.make_vec("nmpc_gap/UnicycleGrid-v0", num_envs=3, vectorization_mode="sync")
    try:
        obs, info = envs.reset(seed=4)
        for _ in range(3):
            u = PercentileMPC(rng=1).act(obs, info)
            assert u.shape == (3, 2)
            one = PercentileMPC(rng=1)
            ref = [one.solve(info["agent_state"][i], info["scene"][i], info["others_state"][i],
                             others_velocity=info["others_velocity"][i]).control
                   for i in range(3)]
            np.testing.assert_array_equal(u, np.array(ref, dtype=np.float32))
            # from the observations alone: the scenes rebuilt from the masks, float32 poses
            v = PercentileMPC(rng=1).act(obs)
            one = PercentileMPC(rng=1)
            ref = [one.solve(obs["agent"][i], info["scene"][i], obs["others"][i]).control
                   for i in range(3)]
            np.testing.assert_array_equal(v, np.array(ref, dtype=np.float32))
            assert all(envs.single_action_space.contains(row) for row in u)
            obs, _, _, _, info = envs.step(u)
    finally:
        envs.close()


def test_act_returns_the_action_spaces_dtype():
    """Issue 27, finding 5: ``act`` gave float64, so ``action_space.contains`` was False."""
    gym = pytest.importorskip("gymnasium")
    import nmpc_gap.envs  # noqa: F401  (registers the environment)

    env = gym.make("nmpc_gap/UnicycleGrid-v0")
    try:
        obs, info = env.reset(seed=2)
        mpc = PercentileMPC(rng=0)
        for _ in range(5):
            u = mpc.act(obs, info)
            assert u.dtype == env.action_space.dtype and env.action_space.contains(u)
            obs, _, terminated, truncated, info = env.step(u)
            if terminated or truncated:
                break
        assert env.action_space.contains(mpc.act(obs))  # from the observation alone too
    finally:
        env.close()
