"""Tests of the Gymnasium environment ``nmpc_gap/UnicycleGrid-v0`` and its rendering."""

from __future__ import annotations

import doctest
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import nmpc_gap.envs
from nmpc_gap.arena.drawing import draw_arena
from nmpc_gap.arena.scene import Scene
from nmpc_gap.arena.unicycle import DT
from nmpc_gap.envs import UNICYCLE_GRID_ID, UnicycleGridEnv
from nmpc_gap.envs import unicycle_grid as env_module
from nmpc_gap.envs.rendering import ArenaRenderer, render_arena

# Gymnasium's own test suite allows this one for environments with physical action units.

# A hand-made arena (rows 0..4 from the bottom, cols 0..7 from the left; cells 0.4 x 0.48 m).
# Cell (2, 3) has centre (-0.2, 0.0); east of it is the obstacle (2, 4) starting at x = 0,
# west of it the goal (2, 2) ending at x = -0.4; cell (3, 3) north of it is free.
OBSTACLES = ((2, 4), (0, 6), (0, 7), (4, 0), (4, 1), (1, 0), (3, 6), (4, 4))
GOALS = ((2, 2), (0, 3), (4, 7))
FAR_OTHER = (1.4, -0.5, 0.0)  # in free cell (1, 7), far from the action


def make_scene(agent=(-0.2, 0.0, 0.0), others=(FAR_OTHER,), obstacles=OBSTACLES, goals=GOALS):
    return Scene(obstacles=tuple(obstacles), goals=tuple(goals), agent=tuple(agent),
                 others=tuple(tuple(o) for o in others))


def drive(env, action, max_steps=200):
    """Step with a constant action until termination; returns (steps, reward, info)."""
    for k in range(1, max_steps + 1):
        obs, reward, terminated, truncated, info = env.step(np.asarray(action, dtype=np.float32))
        assert obs in env.observation_space
        if terminated or truncated:
            return k, reward, terminated, info
    raise AssertionError(f"no termination within {max_steps} steps")


# --------------------------------------------------------------------------- registration
def test_registered_with_string_entry_point_and_time_limit():
    spec = gym.spec(UNICYCLE_GRID_ID)
    assert spec.entry_point == "nmpc_gap.envs.unicycle_grid:UnicycleGridEnv"
    assert spec.max_episode_steps == 1500
    assert nmpc_gap.envs.UnicycleGridEnv is UnicycleGridEnv


def test_import_is_light_idempotent_and_module_syntax_works():
    code = (
        "import importlib, sys, warnings\n"
        "warnings.simplefilter('error')\n"
        "import gymnasium as gym\n"
        "env = gym.make('nmpc_gap.envs:nmpc_gap/UnicycleGrid-v0')\n"
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported by import/make'\n"
        "import nmpc_gap.envs\n"
        "importlib.reload(nmpc_gap.envs)\n"
        "import nmpc_gap.envs\n"
        "env = gym.make('nmpc_gap/UnicycleGrid-v0')\n"
        "obs, info = env.reset(seed=0)\n"
        "env.step(env.action_space.sample())\n"
        "assert 'matplotlib' not in sys.modules, 'matplotlib imported without rendering'\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


# --------------------------------------------------------------------------- check_env
@pytest.mark.parametrize("render_mode", [None, "rgb_array"])
def test_check_env_passes_with_warnings_as_errors(render_mode, no_warnings):
    env = gym.make(UNICYCLE_GRID_ID, render_mode=render_mode)
    check_env(env.unwrapped)
    env.close()


def test_check_env_with_moving_crowd(no_warnings):
    env = gym.make(UNICYCLE_GRID_ID, n_others=3, others_max_speed=0.2)
    check_env(env.unwrapped, skip_render_check=True)


def test_docstring_example_runs():
    result = doctest.testmod(env_module, optionflags=doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0
    assert result.failed == 0


def test_docstring_is_a_spec_sheet():
    doc = UnicycleGridEnv.__doc__
    for section in ("## Description", "## Action Space", "## Observation Space", "## Rewards",
                    "## Starting State", "## Episode End", "## Arguments", "## Version History",
                    "gym.make("):
        assert section in doc


# --------------------------------------------------------------------------- determinism
def _rollout(env, seed, n_steps, action_seed=5):
    rng = np.random.default_rng(action_seed)
    low, high = env.action_space.low, env.action_space.high
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(n_steps):
        action = rng.uniform(low, high).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        out.append((obs, reward, terminated, truncated, info["others_velocity"]))
        if terminated or truncated:
            out.append(env.reset()[0])
    return out


def _same(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


def test_same_seed_same_trajectory_different_seed_differs():
    kwargs = {"n_others": 2, "others_max_speed": 0.2}
    a = _rollout(gym.make(UNICYCLE_GRID_ID, **kwargs), seed=11, n_steps=300)
    b = _rollout(gym.make(UNICYCLE_GRID_ID, **kwargs), seed=11, n_steps=300)
    c = _rollout(gym.make(UNICYCLE_GRID_ID, **kwargs), seed=12, n_steps=300)
    assert _same(a, b)
    assert not _same(a, c)


@pytest.mark.parametrize("wrapped", [False, True])
def test_pickle_round_trip_continues_identically(wrapped):
    env = gym.make(UNICYCLE_GRID_ID, render_mode="rgb_array", n_others=2)
    env = env if wrapped else env.unwrapped
    pickle.loads(pickle.dumps(env))  # before reset, too
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(40):
        env.step(rng.uniform(env.action_space.low, env.action_space.high))
    env.render()  # a live figure must not break pickling
    clone = pickle.loads(pickle.dumps(env))
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    for _ in range(200):
        step_a = env.step(rng_a.uniform(env.action_space.low, env.action_space.high))
        step_b = clone.step(rng_b.uniform(env.action_space.low, env.action_space.high))
        assert _same(step_a[:4], step_b[:4])
        assert _same(step_a[4]["distance"], step_b[4]["distance"])
        if step_a[2] or step_a[3]:
            assert _same(env.reset()[0], clone.reset()[0])
    assert clone.render().shape == (480, 640, 3)


def test_sync_vector_env():
    envs = gym.vector.SyncVectorEnv([lambda: gym.make(UNICYCLE_GRID_ID) for _ in range(3)])
    single = envs.single_observation_space
    obs, info = envs.reset(seed=4)
    assert obs["agent"].shape == (3, 3)
    assert obs["obstacles"].shape == (3, 5, 8)
    for _ in range(60):
        obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        assert reward.shape == (3,)
        for i in range(3):
            assert {k: v[i] for k, v in obs.items()} in single
    envs.close()


# --------------------------------------------------------------------------- spaces
def test_spaces():
    env = UnicycleGridEnv(n_others=2)
    assert isinstance(env.action_space, gym.spaces.Box)
    np.testing.assert_allclose(env.action_space.low, [-0.2, -np.pi], rtol=1e-6)
    np.testing.assert_allclose(env.action_space.high, [0.2, np.pi], rtol=1e-6)
    space = env.observation_space
    assert set(space.spaces) == {"agent", "others", "obstacles", "goals"}
    assert space["agent"].shape == (3,)
    assert space["others"].shape == (2, 3)
    assert space["obstacles"].shape == space["goals"].shape == (5, 8)
    assert float(space["agent"].high[2]) == pytest.approx(2 * np.pi)


def test_observation_matches_scene_and_info():
    env = UnicycleGridEnv()
    scene = make_scene()
    obs, info = env.reset(seed=0, options={"scene": scene})
    assert info["scene"] == scene
    assert obs["obstacles"].dtype == np.int8 and obs["goals"].dtype == np.int8
    for r, c in OBSTACLES:
        assert obs["obstacles"][r, c] == 1
    assert obs["obstacles"].sum() == len(OBSTACLES)
    assert obs["goals"].sum() == len(GOALS) and obs["goals"][2, 2] == 1
    np.testing.assert_allclose(obs["agent"], scene.agent, atol=1e-6)
    np.testing.assert_allclose(obs["others"], np.array(scene.others), atol=1e-6)
    assert info["collision"] is None and info["reached_goal"] is False
    assert info["others_velocity"].shape == (1, 2)
    assert info["min_agent_distance"] == pytest.approx(np.hypot(1.6, 0.5))
    assert info["barrier"] == pytest.approx(np.hypot(1.6, 0.5) - 0.18)
    assert info["distance"] == pytest.approx(0.2, abs=0.05)  # 0.2 m east of goal cell (2, 2)


def test_info_has_the_exact_float64_state():
    env = UnicycleGridEnv(n_others=2)
    obs, info = env.reset(seed=3)
    for _ in range(5):
        for key, pose, shape in (("agent_state", env.agent_pose, (3,)),
                                 ("others_state", env.others_poses, (2, 3))):
            assert info[key].dtype == np.float64 and info[key].shape == shape
            np.testing.assert_array_equal(info[key], pose)
        np.testing.assert_array_equal(obs["agent"], info["agent_state"].astype(np.float32))
        assert not np.array_equal(obs["agent"].astype(np.float64), info["agent_state"])
        info["agent_state"][0] += 1.0  # a copy: the environment's state is untouched
        assert env.agent_pose[0] != info["agent_state"][0]
        obs, _, terminated, _, info = env.step(np.array([0.05, 0.3]))
        assert not terminated


def test_scene_option_accepts_dict_and_rejects_mismatch():
    env = UnicycleGridEnv()
    scene = make_scene()
    obs, info = env.reset(options={"scene": scene.to_dict()})
    assert info["scene"] == scene
    with pytest.raises(ValueError, match="uncontrolled robots"):
        env.reset(options={"scene": make_scene(others=())})
    with pytest.raises(ValueError, match="scene"):
        env.reset(options={"scene": "arena"})
    with pytest.raises(ValueError, match="unknown keys"):
        env.reset(options={"scen": scene})


def test_reset_draws_from_the_scene_distribution():
    env = UnicycleGridEnv(n_obstacles=5, n_goals=2, n_others=3)
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        assert obs["obstacles"].sum() == 5 and obs["goals"].sum() == 2
        assert obs["others"].shape == (3, 3)
        assert np.isfinite(info["distance"])  # a goal is reachable


def test_observations_stay_in_space_float32_edges():
    env = UnicycleGridEnv()
    heading = np.nextafter(2 * np.pi, 0.0)
    obs, _ = env.reset(options={"scene": make_scene(agent=(-0.2, 0.0, heading))})
    assert obs in env.observation_space
    assert 0.0 <= obs["agent"][2] < np.float32(2 * np.pi)
    # leaving W: the last observation is clipped onto the boundary and stays in the space
    obs, _ = env.reset(options={"scene": make_scene(agent=(-1.4, 0.0, np.pi))})
    steps, reward, terminated, info = drive(env, (0.2, 0.0))
    assert info["collision"] == "workspace"
    assert env.agent_pose[0] < -1.6
    assert obs in env.observation_space


def test_random_episodes_stay_in_observation_space():
    env = UnicycleGridEnv(n_others=2, others_max_speed=0.2)
    env.action_space.seed(0)
    obs, _ = env.reset(seed=0)
    for _ in range(600):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs in env.observation_space
        assert np.isfinite(reward)
        if terminated:
            obs, _ = env.reset()


# --------------------------------------------------------------------------- actions
@pytest.mark.parametrize("action", [np.zeros(3), np.zeros((1, 2)), 0.1, [np.nan, 0.0],
                                    [0.0, np.inf], "fast", [[0.1], [0.2]]])
def test_bad_actions_raise(action):
    env = UnicycleGridEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)


def test_actions_are_clipped_to_u():
    a, b = UnicycleGridEnv(), UnicycleGridEnv()
    scene = make_scene()
    a.reset(seed=0, options={"scene": scene})
    b.reset(seed=0, options={"scene": scene})
    out_a = a.step(np.array([5.0, 50.0]))
    out_b = b.step(np.array([0.2, np.pi]))
    assert _same(out_a[0], out_b[0])
    np.testing.assert_allclose(a.agent_pose[:2], [-0.2 + 0.2 * DT, 0.0])


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        UnicycleGridEnv().step(np.zeros(2))


# --------------------------------------------------------------------------- episode end
def test_terminates_on_entering_an_obstacle_cell():
    env = UnicycleGridEnv(others_motion="static")
    env.reset(options={"scene": make_scene(agent=(-0.2, 0.0, 0.0))})
    steps, reward, terminated, info = drive(env, (0.2, 0.0))
    assert terminated and info["collision"] == "obstacle" and not info["reached_goal"]
    assert steps == int(np.ceil(0.2 / (0.2 * DT)))
    assert reward == pytest.approx(-10.0, abs=0.01)
    assert info["barrier"] == -5.0


def test_terminates_with_bonus_on_reaching_a_goal():
    env = UnicycleGridEnv(others_motion="static")
    _, first = env.reset(options={"scene": make_scene(agent=(-0.2, 0.0, np.pi))})
    total, last = 0.0, None
    for _ in range(100):
        obs, reward, terminated, truncated, info = env.step(np.array([0.2, 0.0]))
        total += reward
        if terminated:
            last = info
            break
    assert last is not None and last["reached_goal"] and last["collision"] is None
    assert last["distance"] == 0.0
    assert reward > 10.0
    assert total == pytest.approx(first["distance"] + 10.0)  # progress telescopes


def test_terminates_on_agent_collision():
    env = UnicycleGridEnv(others_motion="static")
    env.reset(options={"scene": make_scene(agent=(-0.2, 0.0, np.pi / 2),
                                           others=((-0.2, 0.3, 0.0),))})
    steps, reward, terminated, info = drive(env, (0.2, 0.0))
    assert info["collision"] == "agent"
    assert info["min_agent_distance"] < 0.11
    assert steps == int(np.ceil((0.3 - 0.11) / (0.2 * DT)))
    assert reward < -9.9


def test_progress_reward_and_others_velocity():
    env = UnicycleGridEnv(others_max_speed=0.2)
    _, info = env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(100):
        before, poses_before = info["distance"], env.others_poses
        obs, reward, terminated, truncated, info = env.step(rng.uniform([-0.2, -3], [0.2, 3]))
        if terminated:
            break
        assert reward == pytest.approx(before - info["distance"])
        np.testing.assert_allclose(info["others_velocity"],
                                   (env.others_poses[:, :2] - poses_before[:, :2]) / DT)
        assert np.all(np.linalg.norm(info["others_velocity"], axis=1) <= 0.2 + 1e-9)


def test_truncated_by_time_limit_at_1500_steps():
    env = gym.make(UNICYCLE_GRID_ID, others_motion="static")
    env.reset(options={"scene": make_scene()})
    for k in range(1, 1501):
        obs, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        assert not terminated
        assert truncated == (k == 1500)


# --------------------------------------------------------------------------- other robots
def _assert_others_safe(env, n_steps):
    scene = env.scene
    cells = set()
    for _ in range(n_steps):
        env.step(np.zeros(2))
        positions = env.others_poses[:, :2]
        assert np.all(scene.in_workspace(positions))
        assert not np.any(scene.in_obstacle(positions))
        rows, cols = scene.cell_index(positions)
        cells.update(zip(np.asarray(rows).tolist(), np.asarray(cols).tolist(), strict=True))
    return cells


@pytest.mark.parametrize("seed", [0, 1])
def test_others_never_enter_obstacles_or_leave_w(seed):
    env = UnicycleGridEnv(n_others=4, others_max_speed=0.2)
    env.reset(seed=seed)
    cells = _assert_others_safe(env, 2000)
    assert len(cells) >= 6  # they do move around


def test_others_starting_at_obstacle_borders_stay_out():
    """Robots pressed against obstacle cells, facing them, never cross into them."""
    rng = np.random.default_rng(0)
    obstacle = set(OBSTACLES)
    half = np.array([0.2, 0.24])
    others = []
    for r in range(5):
        for c in range(8):
            if (r, c) in obstacle or (r, c) in GOALS:
                continue
            centre = np.array([-1.6, -1.2]) + (np.array([c, r]) + 0.5) * 2 * half
            for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                if (r + dr, c + dc) in obstacle:
                    toward = np.array([dc, dr], dtype=float)
                    along = rng.uniform(-0.99, 0.99) * half * toward[::-1]
                    position = centre + toward * (half - 1e-4) + along
                    heading = np.arctan2(toward[1], toward[0]) + rng.uniform(-0.5, 0.5)
                    others.append((*position, float(np.mod(heading, 2 * np.pi))))
                    break
    env = UnicycleGridEnv(n_others=len(others), others_max_speed=0.2)
    env.reset(options={"scene": make_scene(agent=(-0.2, 0.0, 0.0), others=others)})
    _assert_others_safe(env, 1500)


def test_others_starting_on_an_obstacle_edge_stay_out():
    """On the edge between free cell (2, 3) and obstacle (2, 4) (x = 0), facing the obstacle.

    The point is free (obstacles are open) although half-open cell indexing puts it in (2, 4).
    """
    others = [(0.0, y, heading) for y in (-0.2, 0.0, 0.2) for heading in (0.0, 0.3, 5.9)]
    others += [(0.0, -0.24, 0.0), (0.0, 0.24, 0.0)]  # corners with free (1, 4) and (3, 4)
    env = UnicycleGridEnv(n_others=len(others), others_max_speed=0.2, others_gain=3.0)
    env.reset(seed=0, options={"scene": make_scene(agent=(-1.4, 0.0, 0.0), others=others)})
    start = env.others_poses[:, :2]
    _assert_others_safe(env, 600)
    assert np.all(np.linalg.norm(env.others_poses[:, :2] - start, axis=1) > 0.1)  # not stuck


def test_static_others_hold_still():
    env = UnicycleGridEnv(n_others=2, others_motion="static")
    env.reset(seed=0)
    start = env.others_poses
    for _ in range(50):
        obs, reward, terminated, truncated, info = env.step(np.zeros(2))
        assert np.array_equal(info["others_velocity"], np.zeros((2, 2)))
    np.testing.assert_array_equal(env.others_poses, start)


def test_no_others():
    env = UnicycleGridEnv(n_others=0)
    obs, info = env.reset(seed=0)
    assert obs["others"].shape == (0, 3)
    assert info["min_agent_distance"] == np.inf
    env.step(np.zeros(2))


@pytest.mark.parametrize("kwargs", [{"others_motion": "brownian"}, {"others_max_speed": 0.0},
                                    {"others_max_speed": 0.5}, {"render_mode": "ansi"},
                                    {"goal_bonus": np.nan}])
def test_bad_constructor_arguments(kwargs):
    with pytest.raises(ValueError):
        UnicycleGridEnv(**kwargs)


# --------------------------------------------------------------------------- rendering
def test_rgb_array_frames_and_waypoints():
    env = gym.make(UNICYCLE_GRID_ID, render_mode="rgb_array")
    env.reset(options={"scene": make_scene()})
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.dtype == np.uint8 and frame.shape == (480, 640, 3)
    rng = np.random.default_rng(0)
    points = np.array([-0.2, 0.0]) + rng.uniform(-0.2, 0.2, size=(100, 2))
    costs = np.linalg.norm(points - [-0.4, 0.0], axis=1)
    costs[:10] = 100.0
    env.unwrapped.show_waypoints(points, costs, points[np.argmin(costs)])
    with_points = env.render()
    assert with_points.shape == frame.shape and not np.array_equal(with_points, frame)
    env.unwrapped.clear_waypoints()
    assert np.array_equal(env.render(), frame)
    with pytest.raises(ValueError, match="costs"):
        env.unwrapped.show_waypoints(points, costs[:5])
    env.close()
    env.close()


def test_render_without_mode_warns_and_human_mode_is_headless_safe(no_warnings):
    env = gym.make(UNICYCLE_GRID_ID).unwrapped
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
    human = gym.make(UNICYCLE_GRID_ID, render_mode="human")
    human.reset(seed=0)
    human.step(human.action_space.sample())
    assert human.render() is None
    human.close()


def test_draw_arena_on_user_axes_and_standalone_frames():
    from matplotlib.figure import Figure

    scene = make_scene()
    fig = Figure()
    ax = fig.add_subplot()
    assert draw_arena(ax, scene, scene.agent, scene.others, np.zeros((3, 2)), np.arange(3.0),
                      (0.0, 0.0), infeasible_cost=2.0, text="t = 0") is ax
    frame = render_arena(scene, scene.agent, None, width=320, height=240)
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    renderer = ArenaRenderer()
    a = renderer.render(scene, scene.agent, scene.others)
    b = renderer.render(scene, (0.5, 0.5, 1.0), scene.others)
    assert a.shape == b.shape == (480, 640, 3) and not np.array_equal(a, b)
    with pytest.raises(ValueError, match="others"):
        draw_arena(ax, scene, scene.agent, np.zeros((2, 2)))
