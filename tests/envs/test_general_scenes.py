"""``nmpc_gap/UnicycleGrid-v0`` with general scenes: a custom scene distribution, reset scenes,
radii, dt, and rendering of rectangles and circles."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from nmpc_gap import Circle, PercentileMPC, Point, Rectangle, ShapeSceneDistribution
from nmpc_gap.arena.drawing import draw_arena
from nmpc_gap.arena.scene import Scene
from nmpc_gap.envs.unicycle_grid import UnicycleGridEnv

WIDE = Rectangle((-2.0, -1.0), (2.0, 1.0))


class Corridor:
    """A scene distribution of the user's own: a wall, a circle at a random place, a goal."""

    def __init__(self, other_radius: float = 0.055) -> None:
        self.other_radius = other_radius

    def sample(self, rng: np.random.Generator) -> Scene:
        while True:
            centre = tuple(rng.uniform([-1.5, -0.8], [1.5, 0.8]))
            try:
                return Scene(obstacles=(), goals=(), agent=(-1.8, -0.7, float(rng.uniform(0, 6))),
                             others=[(1.5, -0.7, 0.0)], workspace=WIDE,
                             obstacle_shapes=[Circle(centre, 0.25),
                                              Rectangle((-0.3, -1.0), (0.0, 0.2))],
                             goal_shapes=[Point((1.8, 0.8))],
                             other_radii=[self.other_radius])
            except ValueError:  # the circle covers a start or the goal: draw again
                continue


def test_custom_distribution_passes_check_env(no_warnings):
    env = UnicycleGridEnv(scene_distribution=Corridor(), render_mode="rgb_array")
    check_env(env, skip_render_check=True)
    space = env.observation_space["agent"]
    assert space.low[:2].tolist() == [-2.0, -1.0] and space.high[:2].tolist() == [2.0, 1.0]
    obs, info = env.reset(seed=0)
    assert not info["scene"].is_grid
    assert obs["obstacles"].shape == (5, 8)
    np.testing.assert_array_equal(obs["obstacles"], info["scene"].obstacle_mask)
    assert obs["goals"][4, 7] == 1  # the rasterised point goal
    assert env.render().shape == (480, 640, 3)


def test_mpc_drives_a_general_scene_to_its_goal():
    env = UnicycleGridEnv(scene_distribution=Corridor(), others_motion="static")
    obs, info = env.reset(seed=0)
    mpc = PercentileMPC(rng=0)
    for _ in range(1500):
        obs, _, terminated, _, info = env.step(mpc.act(obs, info))
        if terminated:
            break
    assert info["reached_goal"] and info["collision"] is None


def test_reset_with_a_general_scene_and_mismatches():
    env = UnicycleGridEnv(scene_distribution=Corridor())
    scene = Corridor().sample(np.random.default_rng(7))
    _, info = env.reset(options={"scene": scene})
    assert info["scene"] == scene
    _, info = env.reset(options={"scene": scene.to_dict()})
    assert info["scene"] == scene
    paper = Scene(obstacles=(), goals=[(0, 0)], agent=(0.0, 0.0, 0.0), others=[(1.0, 1.0, 0.0)])
    with pytest.raises(ValueError, match="workspace .* build the environment with"):
        env.reset(options={"scene": paper})
    with pytest.raises(TypeError, match="sample"):
        UnicycleGridEnv(scene_distribution=object())


def test_default_env_accepts_a_general_scene_in_W():
    env = UnicycleGridEnv()
    scene = Scene(obstacles=[(2, 3)], goals=(), agent=(-1.4, -1.0, 0.0),
                  others=[(1.4, 1.0, 0.0)], obstacle_shapes=[Circle((0.5, 0.0), 0.2)],
                  goal_shapes=[Rectangle((1.2, -1.2), (1.6, -0.8))])
    _, info = env.reset(options={"scene": scene})
    assert info["distance"] > 0
    assert env.step(np.zeros(2))[4]["collision"] is None


def test_collision_uses_the_sum_of_radii():
    def first_step(radius):
        env = UnicycleGridEnv(scene_distribution=Corridor(radius), others_motion="static")
        scene = Corridor(radius).sample(np.random.default_rng(1))
        moved = Scene(scene.obstacles, scene.goals, (1.5, -0.45, 0.0), scene.others,
                      workspace=scene.workspace, obstacle_shapes=scene.obstacle_shapes,
                      goal_shapes=scene.goal_shapes, other_radii=[radius])
        env.reset(options={"scene": moved})
        return env.step(np.zeros(2))[4]["collision"]

    assert first_step(0.055) is None  # 0.25 apart, radii sum 0.11
    assert first_step(0.2) == "agent"  # radii sum 0.255 > 0.25


def test_dt_is_the_step_length():
    env = UnicycleGridEnv(dt=0.1, others_motion="static")
    obs, _ = env.reset(seed=0)
    start = env.unwrapped.agent_pose
    env.step(np.array([0.2, 0.0]))
    moved = env.unwrapped.agent_pose
    assert np.hypot(*(moved[:2] - start[:2])) == pytest.approx(0.02, rel=1e-12)
    with pytest.raises(ValueError, match="dt must be finite and > 0"):
        UnicycleGridEnv(dt=0.0)


def test_drawing_shows_rectangles_circles_and_point_goals():
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle as CirclePatch
    from matplotlib.patches import Rectangle as RectanglePatch

    scene = Corridor().sample(np.random.default_rng(0))
    ax = Figure().add_subplot()
    draw_arena(ax, scene, scene.agent, None)
    circles = [p for p in ax.patches if isinstance(p, CirclePatch)]
    radii = sorted(round(p.radius, 3) for p in circles)
    assert radii == [0.05, 0.055, 0.25]  # the goal point's tolerance, the robot, the circle
    rects = [p for p in ax.patches if isinstance(p, RectanglePatch)]
    assert any(p.get_xy() == (-0.3, -1.0) and p.get_height() == pytest.approx(1.2) for p in rects)
    assert ax.get_xlim()[0] < -2.0 and ax.get_xlim()[1] > 2.0


def test_shape_scene_distribution_in_the_env(no_warnings):
    dist = ShapeSceneDistribution(workspace=((-2.0, -1.0), (2.0, 1.0)), n_others=2)
    env = UnicycleGridEnv(scene_distribution=dist)
    check_env(env, skip_render_check=True)
    assert env.observation_space["others"].shape == (2, 3)
    _, info = env.reset(seed=4)
    assert not info["scene"].is_grid and len(info["scene"].obstacle_shapes) == 6
    assert info["scene"].workspace == WIDE


def test_drawing_uses_the_scene_radii():
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle as CirclePatch

    scene = Corridor(other_radius=0.15).sample(np.random.default_rng(0))
    ax = Figure().add_subplot()
    draw_arena(ax, scene, scene.agent, scene.others)
    radii = sorted(round(p.radius, 3) for p in ax.patches if isinstance(p, CirclePatch))
    assert radii == [0.05, 0.055, 0.15, 0.25]
