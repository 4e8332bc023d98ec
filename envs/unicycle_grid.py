"""The paper's Robotarium arena (Section IV-C) as a Gymnasium environment.

Registered as ``nmpc_gap/UnicycleGrid-v0`` when :mod:`nmpc_gap.envs` is imported. The arena model
(grid, scenes, barrier ``h``, shortest-path distance ``S``, unicycle dynamics and the Lyapunov
waypoint controller) lives in :mod:`nmpc_gap.arena`; the uncontrolled robots' random walk in
:mod:`nmpc_gap.envs.others`, the per-step point queries on Python floats in
:mod:`nmpc_gap.envs.arena_queries` and the frames in :mod:`nmpc_gap.envs.rendering`. This module
is the episode logic: spaces, reset, step, rewards, termination and ``info``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Final, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from nmpc_gap.arena.distance_field import distance_field
from nmpc_gap.arena.grid import GRID_SHAPE
from nmpc_gap.arena.scene import Scene, SceneDistribution
from nmpc_gap.arena.unicycle import COLLISION_DISTANCE, DT, TWO_PI, U_HIGH, U_LOW, pose_step
from nmpc_gap.envs.arena_queries import agent_collision, nearest, queries_for, wrap_heading
from nmpc_gap.envs.others import CellRandomWalk
from nmpc_gap.envs.scenes import check_scene, scene_template

__all__ = [
    "UnicycleGridEnv",
    "GOAL_BONUS",
    "COLLISION_PENALTY",
    "COLLISION_DISTANCE",
    "OTHERS_MAX_SPEED",
]

GOAL_BONUS: Final = 10.0
"""Default reward added on the step the controlled robot enters a goal cell."""
COLLISION_PENALTY: Final = 10.0
"""Default reward subtracted on the step of a collision."""
OTHERS_MAX_SPEED: Final = 0.1
"""Default top linear speed (m/s) of the uncontrolled robots (the controlled robot's is 0.2)."""

OthersMotion = Literal["random_walk", "static"]
_OTHERS_MOTIONS: Final = ("random_walk", "static")


def _float32_round_up() -> float:
    """The smallest float64 that rounds to float32(2 pi) or above (rounding is monotone)."""
    top = np.float32(TWO_PI)
    mid = (float(np.nextafter(top, np.float32(0.0))) + float(top)) / 2.0  # exact in float64
    return mid if np.float32(mid) >= top else float(np.nextafter(mid, np.inf))


_HEADING_ROUNDS_TO_TWO_PI: Final = _float32_round_up()


class UnicycleGridEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    r"""
    ## Description

    The nonlinear-MPC example of Akella & Ames, "Bounding Optimality Gaps for Non-Convex
    Optimization Problems" (Section IV-C): a Robotarium robot with unicycle dynamics

    *x<sub>k+1</sub> = x<sub>k</sub> + [cos θ<sub>k</sub>, 0; sin θ<sub>k</sub>, 0; 0, 1]
    u<sub>k</sub> Δt*,  Δt = 0.033 s,

    drives in the workspace W = [-1.6, 1.6] x [-1.2, 1.2] m, overlaid with a 5 x 8 grid of
    0.4 m x 0.48 m cells (row 0 at the bottom, y = -1.2; column 0 at the left, x = -1.6). Each
    episode is one environment *d* of the paper's set *D*: 8 static-obstacle cells, 3 goal cells,
    the controlled robot and (by default) one uncontrolled robot, drawn by
    `nmpc_gap.arena.scene.sample_scene` so that a goal is reachable from the start. The task is to
    reach any goal cell without entering an obstacle cell, leaving W, or touching another robot.

    The uncontrolled robots move: each drives with the same Lyapunov waypoint controller as the
    paper's robot (`nmpc_gap.arena.unicycle.lyapunov_control`), on a random walk over the cell
    graph:
    it first drives to the centre of its own cell, then repeatedly to the centre of a uniformly
    chosen 4-neighbouring non-obstacle cell (goal cells included; not straight back unless it is
    a dead end), drawn from `env.np_random` when it arrives within 0.05 m. Its linear speed is
    clipped to `others_max_speed` and set to 0 while its heading is more than 0.3 rad off the line
    to the target (forwards or backwards: the controller also reverses), so it turns on the spot
    and then drives nearly straight. A step that would leave the rectangle formed by its current
    and its target cell (or enter an obstacle cell) is replaced by turning on the spot; that
    rectangle is convex and free, so uncontrolled robots never enter obstacle cells and never
    leave W. They ignore each other and the controlled robot (avoiding them is the controller's
    job). `others_motion="static"` holds them still.

    A controller (such as `nmpc_gap.PercentileMPC`) finds everything it needs in `info`: the
    episode's `Scene`, the shortest-path distance *S* and the barrier *h* (eq.
    robotarium_barrier) at the robot, and the others' velocities for a constant-velocity
    prediction.

    ## Action Space

    The action is a `ndarray` with shape `(2,)`: the unicycle inputs *u = (v, ω)* in physical
    units, U = [-0.2, 0.2] x [-π, π]. Actions are clipped to U; an action of the wrong shape or
    with NaN / infinite entries raises `ValueError`.

    | Num | Action                  | Min  | Max | Unit  |
    |-----|-------------------------|------|-----|-------|
    | 0   | linear velocity *v*     | -0.2 | 0.2 | m/s   |
    | 1   | angular velocity *ω*    | -π   | π   | rad/s |

    ## Observation Space

    The observation is a `dict` (`gymnasium.spaces.Dict`):

    | Key         | Space                                    | Content                          |
    |-------------|------------------------------------------|----------------------------------|
    | `agent`     | `Box(low, high, (3,), float32)`          | controlled robot (x, y, θ)       |
    | `goals`     | `MultiBinary((5, 8))` (int8)             | 1 in goal cells, `[row, col]`    |
    | `obstacles` | `MultiBinary((5, 8))` (int8)             | 1 in obstacle cells `[row, col]` |
    | `others`    | `Box(low, high, (n_others, 3), float32)` | uncontrolled robots, one a row   |

    with `low = (-1.6, -1.2, 0)` and `high = (1.6, 1.2, 2π)` (a custom `scene_distribution`'s
    workspace instead of W): positions are bounded by W (a pose
    that left W, which ends the episode, is clipped onto its boundary in the observation) and
    headings lie in [0, 2π). The unclipped float64 state is `env.unwrapped.agent_pose` /
    `env.unwrapped.others_poses`. For a general scene (rectangles, circles, goal points; see
    `nmpc_gap.arena.geometry`) the two masks are a rasterisation of its geometry on the
    observation grid (`Scene.obstacle_mask`: a cell is 1 if a shape covers one of 9 x 9 sample
    points in it or holds a shape's centre); the exact geometry is `info["scene"]`.

    ## Rewards

    With *S* the shortest-path (geodesic) distance from a point to the nearest goal cell
    (`nmpc_gap.arena.distance_field`, 0 inside goal cells), the reward of a step is

    *r = (S(p<sub>k</sub>) - S(p<sub>k+1</sub>)) + 10 · [reached goal] - 10 · [collision]*

    i.e. the progress towards the nearest goal in metres (at most about 0.2 · 0.033 = 0.0066 per
    step), a bonus of `goal_bonus = 10` on the step that enters a goal cell and a penalty of
    `collision_penalty = 10` on the step of a collision. *S* is finite everywhere (it keeps
    growing inside obstacles, and outside W it is evaluated at the nearest point of W), so the
    progress term is always counted and the progress terms of an episode sum to
    *S(start) - S(end)*: a successful episode returns *S(start) + 10*.

    ## Starting State

    A scene drawn by `nmpc_gap.arena.scene.sample_scene(env.np_random, n_obstacles=..., n_goals=...,
    n_others=..., grid_shape=..., max_tries=..., min_separation=...)`, uniform on the paper's set
    *D*: robots start uniformly in cells that are neither obstacle nor goal, with uniform
    headings, and a 4-connected path of non-obstacle cells joins the controlled robot's cell to a
    goal. `env.reset(options={"scene": scene})` starts from a given `Scene` (or its
    `to_dict()` form) instead, a grid scene or a general one; its number of uncontrolled robots,
    grid shape and workspace must match the environment's, and its uncontrolled robots must
    start outside obstacles.

    ## Episode End

    The episode ends if any one of the following occurs:

    1. Termination: the controlled robot's position is in a goal cell (`info["reached_goal"]`).
    2. Termination: collision (`info["collision"]`): `"workspace"` if the robot left W,
       `"obstacle"` if it entered a static-obstacle cell, `"agent"` if an uncontrolled robot is
       closer than two robot radii (0.11 m). A collision takes precedence over reaching a goal
       on the same step (no bonus then).
    3. Truncation: 1500 steps (49.5 s; `max_episode_steps` of the registration, applied by
       Gymnasium's `TimeLimit` wrapper).

    ## Information

    `reset` and `step` return `info` with: `"scene"` (the episode's static `Scene`; current poses
    are in the observation), `"distance"` (*S* at the robot), `"barrier"` (*h* at the robot with
    the others' current positions, margin 0.18 m; 4.0 without others), `"others_velocity"`
    (`(n_others, 2)` planar velocities of the uncontrolled robots over the last step, m/s),
    `"collision"` (`None`, `"obstacle"`, `"workspace"` or `"agent"`), `"reached_goal"` (bool),
    `"min_agent_distance"` (distance to the nearest uncontrolled robot, `inf` without any), and
    the exact state the environment integrates: `"agent_state"` (`(3,)` float64 pose, not
    clipped to W) and `"others_state"` (`(n_others, 3)` float64 poses). The observation rounds
    poses to float32 (up to ~1e-7 m); `nmpc_gap.PercentileMPC.act` plans from these instead, so
    a rollout that ends on an obstacle's edge ends there in the environment too.

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import nmpc_gap.envs  # registers the environment
    >>> env = gym.make("nmpc_gap/UnicycleGrid-v0", render_mode="rgb_array", n_others=2)
    >>> env
    <TimeLimit<OrderEnforcing<PassiveEnvChecker<UnicycleGridEnv<nmpc_gap/UnicycleGrid-v0>>>>>
    >>> obs, info = env.reset(seed=0)
    >>> sorted(obs), obs["agent"].shape, obs["others"].shape, obs["obstacles"].shape
    (['agent', 'goals', 'obstacles', 'others'], (3,), (2, 3), (5, 8))
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> env.render().shape
    (480, 640, 3)
    >>> env.close()

    ```

    - `render_mode`: `None`, `"rgb_array"` (480 x 640 x 3 uint8 frames from a standalone
      matplotlib `Figure` on an Agg canvas: the arena, the robots, the robot's trail of past
      positions this episode and a legend) or `"human"` (a pyplot window, redrawn on every
      `reset`/`step`; needs an interactive matplotlib backend, shows nothing headless).
    - `n_obstacles=8`, `n_goals=3`, `n_others=1`, `grid_shape=(5, 8)`, `max_tries=10000`,
      `min_separation=0.0`: the scene distribution (`nmpc_gap.arena.scene.SceneDistribution`), the
      paper's by default. `min_separation > 0` (not in the paper) starts the uncontrolled robots
      at least that far from the controlled one, e.g. 0.18 so that the barrier starts >= 0;
      with 0 an uncontrolled robot can start within 0.11 m (a collision on the first step).
    - `others_motion="random_walk"`: `"random_walk"` or `"static"`.
    - `others_max_speed=0.1`: top linear speed of the uncontrolled robots in m/s, in (0, 0.2].
    - `others_gain=1.0`: scales both gains of their Lyapunov controller (0.8 and 3 by default);
      the controller slows down near each cell centre, so with the default gain their mean
      speed is about 0.07 m/s whatever the top speed, and about 0.16 m/s with
      `others_gain=3, others_max_speed=0.2`.
    - `goal_bonus=10.0`, `collision_penalty=10.0`: the reward terms above.
    - `scene_distribution=None`: any object with `sample(rng) -> Scene` (e.g. general scenes
      with their own workspace, rectangles, circles, goal regions and radii) used instead of the
      paper's distribution; the arguments `n_obstacles` .. `min_separation` are then unused and
      `n_others`, the mask grid and the workspace come from one scene it samples with its own
      `default_rng(0)`. Agents collide closer than the sum of their radii.
    - `dt=0.033`: the time step in seconds (an MPC certificate holds for one `dt` only).

    `env.unwrapped.show_waypoints(points, costs, chosen)` makes the following renders draw an
    MPC's sampled waypoints coloured by cost and its chosen waypoint.

    ## Version History

    * v0: Initial version.
    """

    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        n_obstacles: int = 8,
        n_goals: int = 3,
        n_others: int = 1,
        grid_shape: tuple[int, int] = GRID_SHAPE,
        max_tries: int = 10000,
        min_separation: float = 0.0,
        others_motion: OthersMotion = "random_walk",
        others_max_speed: float = OTHERS_MAX_SPEED,
        others_gain: float = 1.0,
        goal_bonus: float = GOAL_BONUS,
        collision_penalty: float = COLLISION_PENALTY,
        scene_distribution: Any = None,
        dt: float = DT,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']},"
                             f" got {render_mode!r}")
        if others_motion not in _OTHERS_MOTIONS:
            raise ValueError(f"others_motion must be one of {_OTHERS_MOTIONS}, got "
                             f"{others_motion!r}")
        speed = float(others_max_speed)
        if not 0.0 < speed <= float(U_HIGH[0]):
            raise ValueError(f"others_max_speed must be in (0, {float(U_HIGH[0])}], got "
                             f"{others_max_speed!r}")
        gain = float(others_gain)
        if not (np.isfinite(gain) and gain > 0.0):
            raise ValueError(f"others_gain must be finite and > 0, got {others_gain!r}")
        for name, value in (("goal_bonus", goal_bonus), ("collision_penalty", collision_penalty)):
            if not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
        step = float(dt)
        if not (np.isfinite(step) and step > 0.0):
            raise ValueError(f"dt must be finite and > 0, got {dt!r}")
        self.render_mode = render_mode
        if scene_distribution is None:
            scene_distribution = SceneDistribution(
                n_obstacles=n_obstacles, n_goals=n_goals, n_others=n_others,
                grid_shape=tuple(grid_shape), max_tries=max_tries, min_separation=min_separation,
            )
        self.scene_distribution = scene_distribution
        self._template = scene_template(scene_distribution)
        self.n_others = self._template.n_others
        self.grid_shape: tuple[int, int] = self._template.grid_shape
        self.others_motion: OthersMotion = others_motion
        self.others_max_speed = speed
        self.others_gain = gain
        self.goal_bonus = float(goal_bonus)
        self.collision_penalty = float(collision_penalty)
        self.dt = step
        self._make_spaces()

        # Episode state (set by reset); poses and velocities are lists of Python floats.
        self._scene: Scene | None = None
        self._field: Any = None
        self._queries: Any = None  # arena_queries for the scene and field
        self._agent = [0.0, 0.0, 0.0]
        self._others = [[0.0, 0.0, 0.0] for _ in range(self.n_others)]
        self._others_velocity = [[0.0, 0.0] for _ in range(self.n_others)]
        self._nearest = math.inf  # distance to the nearest uncontrolled robot
        self._walk = CellRandomWalk(self.grid_shape, self.n_others)
        self._obstacles_obs = np.zeros(self.grid_shape, dtype=np.int8)
        self._goals_obs = np.zeros(self.grid_shape, dtype=np.int8)
        self._distance = math.inf
        self._waypoints: tuple[NDArray[np.float64], NDArray[np.float64] | None,
                               NDArray[np.float64] | None] | None = None
        self._steps = 0
        self._trail: list[tuple[float, float]] = []  # the robot's positions, for render()
        self._renderer: Any = None
        self._window: Any = None

    def _make_spaces(self) -> None:
        """The action space (U, float32) and the observation space of the class docstring."""
        self._u_low = np.asarray(U_LOW, dtype=np.float64)
        self._u_high = np.asarray(U_HIGH, dtype=np.float64)
        (self._v_low, self._omega_low), (self._v_high, self._omega_high) = (
            self._u_low.tolist(), self._u_high.tolist())
        self.action_space = spaces.Box(low=self._u_low.astype(np.float32),
                                       high=self._u_high.astype(np.float32), dtype=np.float32)
        self._pose_low = np.array([*self._template.low, 0.0], dtype=np.float64)
        self._pose_high = np.array([*self._template.high, TWO_PI], dtype=np.float64)
        self._clip_box = (*self._pose_low[:2].tolist(), *self._pose_high[:2].tolist())
        self.observation_space = spaces.Dict({
            "agent": spaces.Box(self._pose_low.astype(np.float32),
                                self._pose_high.astype(np.float32), dtype=np.float32),
            "others": spaces.Box(np.tile(self._pose_low, (self.n_others, 1)).astype(np.float32),
                                 np.tile(self._pose_high, (self.n_others, 1)).astype(np.float32),
                                 dtype=np.float32),
            "obstacles": spaces.MultiBinary(self.grid_shape),
            "goals": spaces.MultiBinary(self.grid_shape),
        })

    # ------------------------------------------------------------------ public state
    @property
    def scene(self) -> Scene:
        """The current episode's (static) scene; raises before the first :meth:`reset`."""
        if self._scene is None:
            raise RuntimeError("the environment has no scene yet: call reset() first")
        return self._scene

    @property
    def agent_pose(self) -> NDArray[np.float64]:
        """Controlled robot pose ``(x, y, heading)`` in float64 (a copy, not clipped to W)."""
        return np.array(self._agent, dtype=np.float64)

    @property
    def others_poses(self) -> NDArray[np.float64]:
        """Uncontrolled robot poses ``(n_others, 3)`` in float64 (a copy)."""
        return np.array(self._others, dtype=np.float64).reshape(self.n_others, 3)

    @property
    def others_velocity(self) -> NDArray[np.float64]:
        """Planar velocities ``(n_others, 2)`` of the uncontrolled robots over the last step."""
        return np.array(self._others_velocity, dtype=np.float64).reshape(self.n_others, 2)

    # ------------------------------------------------------------------ gymnasium API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode in a scene drawn with ``self.np_random`` (or ``options["scene"]``).

        Args:
            seed: seeds ``self.np_random`` (scene, uncontrolled robots' random walks).
            options: ``{"scene": Scene | dict}`` to start from a fixed scene; no other keys.

        Returns:
            The first observation and ``info`` (see the class docstring).
        """
        if options is not None and not isinstance(options, Mapping):
            raise TypeError(f"options must be a dict (e.g. {{'scene': Scene}}), got "
                            f"{type(options).__name__}")
        super().reset(seed=seed)
        options = {} if options is None else dict(options)
        unknown = sorted(set(options) - {"scene"})
        if unknown:
            raise ValueError(f"options has unknown keys {unknown}; the only option is 'scene'")
        scene = options.get("scene")
        if scene is None:
            scene = self.scene_distribution.sample(self.np_random)
        else:
            scene = self._check_scene(scene)
        self._start_episode(scene)
        inside, in_obstacle, _ = self._queries.locate(*self._agent[:2])
        observation, info = self._observation(), self._info(None, False, in_obstacle or not inside)
        if self.render_mode == "human":
            self.render()
        return observation, info

    def step(
        self, action: ArrayLike
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Advance the arena by one ``dt`` (default 0.033 s) step with inputs ``action``."""
        if self._scene is None:
            raise RuntimeError("call reset() before step()")
        v, omega = self._check_action(action)
        previous_distance = self._distance

        self._move_others()
        x, y, heading = pose_step(*self._agent, v, omega, self.dt)
        self._agent = [x, y, heading]
        self._trail.append((x, y))
        self._steps += 1
        queries = self._queries
        self._distance = queries.distance(x, y)
        self._nearest = nearest(x, y, self._others)

        inside, in_obstacle, in_goal = queries.locate(x, y)
        collision = self._collision(x, y, inside, in_obstacle)
        reached = collision is None and in_goal
        progress = previous_distance - self._distance
        reward = progress if math.isfinite(progress) else 0.0
        if reached:
            reward += self.goal_bonus
        if collision is not None:
            reward -= self.collision_penalty
        terminated = reached or collision is not None

        observation = self._observation()
        info = self._info(collision, reached, in_obstacle or not inside)
        if self.render_mode == "human":
            self.render()
        return observation, reward, terminated, False, info

    def render(self) -> NDArray[np.uint8] | None:
        """Return an RGB frame (``"rgb_array"``) or draw into the window (``"human"``)."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. You can "
                "specify the render_mode at initialization, e.g. "
                'gymnasium.make("nmpc_gap/UnicycleGrid-v0", render_mode="rgb_array")'
            )
            return None
        if self._scene is None:
            raise RuntimeError("call reset() before render()")
        from nmpc_gap.envs.rendering import ArenaRenderer, HumanWindow

        waypoints, costs, chosen = self._waypoints or (None, None, None)
        text = f"t = {self._steps * self.dt:5.2f} s   S = {self._distance:4.2f} m"
        args = (self._scene, self.agent_pose, self.others_poses, waypoints, costs, chosen)
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                self._renderer = ArenaRenderer()
            return self._renderer.render(*args, text=text, trail=np.array(self._trail))
        if self._window is None:
            self._window = HumanWindow(fps=self.metadata["render_fps"])
        self._window.show(*args, text=text, trail=np.array(self._trail))
        return None

    def close(self) -> None:
        """Release the figures (safe to call repeatedly)."""
        if self._window is not None:
            self._window.close()
        self._window = None
        self._renderer = None

    def show_waypoints(self, points: ArrayLike, costs: ArrayLike | None = None,
                       chosen: ArrayLike | None = None) -> None:
        """Make the following renders draw ``points`` coloured by ``costs`` and ``chosen``.

        They stay until replaced, :meth:`clear_waypoints` or the next :meth:`reset`.

        Args:
            points: sampled waypoints ``(n, 2)``.
            costs: their costs ``(n,)`` (optional; non-finite costs are drawn as grey crosses).
            chosen: the chosen waypoint ``(2,)`` (optional).
        """
        pts = np.array(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points must have shape (n, 2), got {pts.shape}")
        cst = None
        if costs is not None:
            cst = np.array(costs, dtype=np.float64)
            if cst.shape != (pts.shape[0],):
                raise ValueError(f"costs must have shape ({pts.shape[0]},), got {cst.shape}")
        best = None
        if chosen is not None:
            best = np.array(chosen, dtype=np.float64)
            if best.shape != (2,):
                raise ValueError(f"chosen must have shape (2,), got {best.shape}")
        self._waypoints = (pts, cst, best)

    def clear_waypoints(self) -> None:
        """Stop drawing waypoints."""
        self._waypoints = None

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        """Pickle the episode state; figures and the (cached) distance field are rebuilt."""
        state = self.__dict__.copy()
        state["_field"] = None
        state["_queries"] = None
        state["_renderer"] = None
        state["_window"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore a pickled environment, recomputing the distance field of its scene."""
        self.__dict__.update(state)
        if self._scene is not None:
            self._field = distance_field(self._scene)
            self._queries = queries_for(self._scene, self._field)

    # ------------------------------------------------------------------ internals
    def _check_action(self, action: ArrayLike) -> tuple[float, float]:
        """``(v, omega)`` clipped to U (as ``np.clip``), after the checks of the docstring."""
        try:
            control = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"action must be a numeric array of shape (2,) = (v, omega), got "
                             f"{action!r}") from exc
        if control.shape != (2,):
            raise ValueError(f"action must have shape (2,) = (v, omega), got shape "
                             f"{control.shape}")
        v, omega = control.tolist()
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise ValueError(f"action must be finite, got {control.tolist()}")
        v = (self._v_high if v > self._v_high else v) if v > self._v_low else self._v_low
        if omega <= self._omega_low:  # np.clip: maximum, then minimum
            omega = self._omega_low
        elif omega > self._omega_high:
            omega = self._omega_high
        return v, omega

    def _check_scene(self, scene: Scene | Mapping[str, Any]) -> Scene:
        return check_scene(scene, self._template)

    def _start_episode(self, scene: Scene) -> None:
        self._scene = scene
        self._field = distance_field(scene)
        # the poses as floats, headings wrapped (wrap_angle; the scene's are already)
        x, y, heading = (float(v) for v in scene.agent)
        self._agent = [x, y, wrap_heading(heading)]
        self._others = [[float(px), float(py), wrap_heading(float(h))]
                        for px, py, h in scene.others]
        others = np.array(self._others, dtype=np.float64).reshape(-1, 3)
        self._others_velocity = [[0.0, 0.0] for _ in range(self.n_others)]
        self._obstacles_obs = np.array(scene.obstacle_mask, dtype=np.int8)
        self._goals_obs = np.array(scene.goal_mask, dtype=np.int8)
        self._queries = queries_for(scene, self._field)
        self._walk.start(scene, others[:, :2])
        self._distance = self._queries.distance(x, y)
        self._nearest = nearest(x, y, self._others)
        self._waypoints = None
        self._steps = 0
        self._trail = [(x, y)]

    def _move_others(self) -> None:
        """One step of the uncontrolled robots (:class:`~nmpc_gap.envs.others.CellRandomWalk`)."""
        if self.n_others == 0 or self.others_motion == "static":
            self._others_velocity = [[0.0, 0.0] for _ in range(self.n_others)]
            return
        old = self._others
        new = self._walk.step(old, self.np_random, self._queries,
                              max_speed=self.others_max_speed, gain=self.others_gain,
                              dt=self.dt)
        dt = self.dt
        self._others_velocity = [[(n[0] - o[0]) / dt, (n[1] - o[1]) / dt]
                                 for n, o in zip(new, old, strict=True)]
        self._others = new

    def _collision(self, x: float, y: float, inside: bool, in_obstacle: bool) -> str | None:
        if not inside:
            return "workspace"
        if in_obstacle:
            return "obstacle"
        if agent_collision(self._queries, x, y, self._others, self._nearest):
            return "agent"
        return None

    def _pose_observation(self, pose: list[float]) -> list[float]:
        """A pose clipped to the observation box, its heading such that the float32 cast stays
        in it (rounding is monotone, so x, y stay inside the float32 bounds; a heading just
        below 2 pi would round to float32(2 pi), which is the same angle as 0)."""
        low_x, low_y, high_x, high_y = self._clip_box
        x, y, heading = pose  # np.clip is maximum, then minimum
        x = (high_x if x > high_x else x) if x > low_x else low_x
        y = (high_y if y > high_y else y) if y > low_y else low_y
        heading = wrap_heading((TWO_PI if heading > TWO_PI else heading) if heading > 0.0 else 0.0)
        if heading >= _HEADING_ROUNDS_TO_TWO_PI:
            heading = 0.0
        return [x, y, heading]

    def _observation(self) -> dict[str, np.ndarray]:
        others = [self._pose_observation(p) for p in self._others]
        return {
            "agent": np.array(self._pose_observation(self._agent), dtype=np.float32),
            "others": np.array(others, dtype=np.float32).reshape(self.n_others, 3),
            "obstacles": self._obstacles_obs.copy(),
            "goals": self._goals_obs.copy(),
        }

    def _info(self, collision: str | None, reached: bool, blocked: bool) -> dict[str, Any]:
        """``info``; ``blocked``: the robot is in an obstacle or outside the workspace."""
        assert self._scene is not None
        x, y = self._agent[0], self._agent[1]
        n = self.n_others
        return {
            "scene": self._scene,
            "distance": self._distance,
            # the barrier at the others' current positions (not the scene's start positions)
            "barrier": self._queries.barrier(x, y, self._others, self._nearest, blocked),
            "others_velocity": np.array(self._others_velocity, dtype=np.float64).reshape(n, 2),
            "collision": collision,
            "reached_goal": bool(reached),
            "min_agent_distance": self._nearest,
            "agent_state": np.array(self._agent, dtype=np.float64),
            "others_state": np.array(self._others, dtype=np.float64).reshape(n, 3),
        }
