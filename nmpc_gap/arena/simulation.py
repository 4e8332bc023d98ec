"""Closed-loop simulation of the percentile MPC in ``nmpc_gap/UnicycleGrid-v0``.

:func:`run_episode` runs one episode of a :class:`~nmpc_gap.arena.waypoint.PercentileMPC` in the
Gymnasium
environment and returns an :class:`EpisodeResult`; :func:`simulate` runs many seeded episodes and
aggregates them into a :class:`SimulationSummary` (what ``nmpc-gap simulate`` prints and writes as
JSON). Gymnasium is imported inside the functions, so ``import nmpc_gap`` stays light.

Randomness
    Episode ``i`` of ``simulate(seed=s)`` uses child ``i`` of ``np.random.SeedSequence(s)``; that
    child is spawned once more into the environment's reset seed (scene, uncontrolled robots'
    random walk) and the MPC's sampling generator (passed to every ``solve`` call). An episode's
    outcome therefore depends only on ``(s, i)``: not on the order or number of episodes run, and
    not on the state of the controller's own ``rng``.

What is counted (per step ``k``: the MPC solves at the state before the step, the environment
then applies the control)
    * **obstacle entry**: after the step the robot's position is inside a static-obstacle cell
      (:meth:`Scene.in_obstacle`, open cells: driving along an obstacle's edge is not an entry);
    * **workspace exit**: after the step the robot is outside ``W`` (reported separately);
    * **agent collision**: after the step another robot is closer than ``0.11 m`` (two robot
      radii, ``COLLISION_DISTANCE``) *and* the MPC's solution at step ``k`` was feasible — the
      controller chose a waypoint whose rollout it predicted safe and still got hit, its fault;
    * **fallback collision**: the same distance condition at a *fallback* step (no sampled
      waypoint was feasible, the robot stopped and turned), e.g. an uncontrolled robot, which
      ignores the controlled one, driving into it or a scene that starts with the robots closer
      than 0.11 m;
    * **fallback**: a step at which no sampled waypoint was feasible.

    All counts are computed by this module from the unclipped float64 state
    (``env.unwrapped.agent_pose`` / ``others_poses``), independently of the environment's
    ``info["collision"]`` (which is recorded as :attr:`EpisodeResult.termination`). The
    environment terminates on every collision, so each episode has at most one collision of any
    kind (and at most one obstacle entry); the counts are kept per step so that an environment
    that did not terminate would still be measured correctly.

Success
    The robot reached a goal cell (``info["reached_goal"]``, which the environment sets only
    without a collision) before truncation (``max_episode_steps = 1500`` of the registration, or
    ``max_steps``).

Timing
    :attr:`EpisodeResult.step_times` is the wall time (``time.perf_counter``) of each
    ``PercentileMPC.solve`` call only — building the step's problem, sampling, rollouts and cost —
    not the environment step. Percentiles in the summary are over all steps of all episodes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from nmpc_gap.arena.scene import Scene
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC

if TYPE_CHECKING:  # pragma: no cover - typing only
    import gymnasium as gym

    from nmpc_gap.mpc.certificate import CalibrationCertificate

__all__ = [
    "COLLISION_DISTANCE",
    "ENV_ID",
    "EpisodeRecording",
    "EpisodeResult",
    "SimulationSummary",
    "episode_seeds",
    "make_env",
    "run_episode",
    "simulate",
]

ENV_ID = "nmpc_gap/UnicycleGrid-v0"
"""Gymnasium id of the arena environment."""

COLLISION_DISTANCE: float = 0.11
"""Robots closer than this (metres, two robot radii) have collided (as in the environment)."""

SUMMARY_KEYS: tuple[str, ...] = (
    "episodes",
    "success_rate",
    "obstacle_entries",
    "agent_collisions",
    "fallback_collisions",
    "fallbacks",
    "mean_steps_to_goal",
    "step_time_ms",
)
"""Keys that :meth:`SimulationSummary.to_dict` always contains (the CLI's JSON contract)."""

_SCENE_FIELDS = ("n_obstacles", "n_goals", "n_others", "grid_shape", "max_tries",
                 "min_separation")


# --------------------------------------------------------------------------- results
@dataclass(frozen=True, eq=False)
class EpisodeRecording:
    """Everything needed to replay (animate) one episode.

    With ``T`` steps, ``m`` uncontrolled robots and ``N_p`` sampled waypoints per step: frame
    ``k < T`` is the state at which step ``k`` was solved, with that step's samples; frame ``T``
    is the final state.

    Attributes
    ----------
    scene : Scene
        The episode's scene (obstacles, goals, start poses).
    agent : ndarray (T + 1, 3)
        Controlled robot poses ``(x, y, heading)``.
    others : ndarray (T + 1, m, 3)
        Uncontrolled robot poses.
    waypoints : ndarray (T, N_p, 2), float32
        The sampled waypoints ``I_1`` of each step.
    costs : ndarray (T, N_p), float32
        Their augmented costs ``J(w)`` (``infeasible_cost`` for infeasible ones).
    chosen : ndarray (T, 2)
        The chosen waypoint ``w*_k`` (the robot's position for a fallback step).
    fallback : ndarray (T,) of bool
        Steps at which no sampled waypoint was feasible.
    distance : ndarray (T + 1,)
        Shortest-path distance ``S`` to the nearest goal at each frame.
    dt : float
        Time step, seconds.
    infeasible_cost : float
        The MPC's penalty cost (waypoints with this cost are infeasible).
    gap_bound, epsilon, confidence : float or None
        From the MPC's attached calibration certificate (Theorem 3), None without one.
    """

    scene: Scene
    agent: np.ndarray
    others: np.ndarray
    waypoints: np.ndarray
    costs: np.ndarray
    chosen: np.ndarray
    fallback: np.ndarray
    distance: np.ndarray
    dt: float
    infeasible_cost: float
    gap_bound: float | None = None
    epsilon: float | None = None
    confidence: float | None = None

    def __post_init__(self) -> None:
        t = int(np.shape(self.chosen)[0]) if np.ndim(self.chosen) == 2 else -1
        expected = {
            "agent": (t + 1, 3),
            "others": (t + 1, None, 3),
            "waypoints": (t, None, 2),
            "costs": (t, None),
            "chosen": (t, 2),
            "fallback": (t,),
            "distance": (t + 1,),
        }
        for name, shape in expected.items():
            actual = np.shape(getattr(self, name))
            if t < 0 or len(actual) != len(shape) or any(
                    e is not None and a != e for a, e in zip(actual, shape, strict=True)):
                want = ("(" + ", ".join("*" if e is None else str(e) for e in shape)
                        + ("," if len(shape) == 1 else "") + ")")
                raise ValueError(f"EpisodeRecording.{name} must have shape {want} for "
                                 f"{max(t, 0)} steps, got {actual}")
        if np.shape(self.costs) != np.shape(self.waypoints)[:2]:
            raise ValueError(f"EpisodeRecording.costs must have shape "
                             f"{np.shape(self.waypoints)[:2]}, got {np.shape(self.costs)}")

    @property
    def n_steps(self) -> int:
        """Number of control steps ``T``."""
        return int(self.chosen.shape[0])


@dataclass(frozen=True, eq=False)
class EpisodeResult:
    """Outcome of one closed-loop episode (see the module docstring for the definitions).

    Attributes
    ----------
    index : int or None
        Episode number within :func:`simulate` (None for a stand-alone :func:`run_episode`).
    success : bool
        A goal cell was reached before truncation and without collision.
    steps : int
        Control steps taken.
    truncated : bool
        The episode ended by the time limit (1500 steps or ``max_steps``) without reaching a goal.
    termination : str or None
        Why it ended: ``"goal"``, ``"obstacle"``, ``"workspace"``, ``"agent"`` (the environment's
        ``info["collision"]``), ``"truncated"`` or None (never, kept for robustness).
    obstacle_entries, workspace_exits, agent_collisions, fallback_collisions, fallbacks : int
        Per-step counts.
    step_times : ndarray (steps,)
        Wall time of each ``solve`` call, seconds.
    final_distance : float
        Shortest-path distance ``S`` to the nearest goal at the end (0 on success).
    min_agent_distance : float
        Smallest distance to an uncontrolled robot over the episode (``inf`` without others).
    start_distance : float
        ``S`` at the start.
    recording : EpisodeRecording or None
        Frame data when run with ``record=True``.
    """

    index: int | None
    success: bool
    steps: int
    truncated: bool
    termination: str | None
    obstacle_entries: int
    workspace_exits: int
    agent_collisions: int
    fallback_collisions: int
    fallbacks: int
    step_times: np.ndarray
    final_distance: float
    min_agent_distance: float
    start_distance: float
    recording: EpisodeRecording | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary of the episode (no timings per step, no recording)."""
        return {
            "index": self.index,
            "success": self.success,
            "steps": self.steps,
            "truncated": self.truncated,
            "termination": self.termination,
            "obstacle_entries": self.obstacle_entries,
            "workspace_exits": self.workspace_exits,
            "agent_collisions": self.agent_collisions,
            "fallback_collisions": self.fallback_collisions,
            "fallbacks": self.fallbacks,
            "final_distance": _finite_or_none(self.final_distance),
            "min_agent_distance": _finite_or_none(self.min_agent_distance),
            "start_distance": _finite_or_none(self.start_distance),
        }


def _finite_or_none(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(x)


def _percentiles_ms(times: np.ndarray) -> dict[str, float | None]:
    if times.size == 0:
        return {"p50": None, "p95": None, "p99": None}
    p = np.percentile(times, [50, 95, 99]) * 1e3
    return {"p50": float(p[0]), "p95": float(p[1]), "p99": float(p[2])}


@dataclass(frozen=True, eq=False)
class SimulationSummary:
    """Aggregate of :func:`simulate` (printed by ``nmpc-gap simulate``, JSON via :meth:`to_dict`).

    Attributes
    ----------
    results : tuple of EpisodeResult
        Every episode, in index order (without recordings).
    seed : int
        Root seed.
    config : MPCConfig
        The controller's settings.
    env_kwargs : dict
        Keyword arguments the environment was made with.
    gap_bound, epsilon, confidence : float or None
        From the attached calibration certificate, None without one.
    """

    results: tuple[EpisodeResult, ...]
    seed: int
    config: MPCConfig
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    gap_bound: float | None = None
    epsilon: float | None = None
    confidence: float | None = None

    # ------------------------------------------------------------------ aggregates
    @property
    def episodes(self) -> int:
        return len(self.results)

    @property
    def successes(self) -> int:
        return sum(r.success for r in self.results)

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes if self.results else float("nan")

    def _total(self, name: str) -> int:
        return int(sum(getattr(r, name) for r in self.results))

    @property
    def obstacle_entries(self) -> int:
        return self._total("obstacle_entries")

    @property
    def workspace_exits(self) -> int:
        return self._total("workspace_exits")

    @property
    def agent_collisions(self) -> int:
        return self._total("agent_collisions")

    @property
    def fallback_collisions(self) -> int:
        return self._total("fallback_collisions")

    @property
    def fallbacks(self) -> int:
        return self._total("fallbacks")

    @property
    def truncations(self) -> int:
        return sum(r.truncated for r in self.results)

    @property
    def total_steps(self) -> int:
        return self._total("steps")

    @property
    def mean_steps_to_goal(self) -> float | None:
        """Mean steps of the successful episodes (None if there is none)."""
        steps = [r.steps for r in self.results if r.success]
        return float(np.mean(steps)) if steps else None

    @property
    def step_times(self) -> np.ndarray:
        """Solve times of all steps of all episodes, seconds."""
        if not self.results:
            return np.zeros(0)
        return np.concatenate([r.step_times for r in self.results])

    def step_time_ms(self) -> dict[str, float | None]:
        """50th / 95th / 99th percentile of the per-step solve time, milliseconds."""
        return _percentiles_ms(self.step_times)

    def failures(self) -> list[EpisodeResult]:
        """Episodes that did not succeed."""
        return [r for r in self.results if not r.success]

    # ------------------------------------------------------------------ output
    def to_dict(self, *, per_episode: bool = False) -> dict[str, Any]:
        """JSON-ready summary: the keys of :data:`SUMMARY_KEYS` first, then extras.

        Extras: ``successes``, ``truncations``, ``workspace_exits``, ``terminations`` (count per
        reason), ``total_steps``, ``mean_final_distance`` and ``failed_episodes`` (index,
        termination, steps, final distance of every unsuccessful episode), ``seed``, ``config``,
        ``env_kwargs`` and the certificate's ``gap_bound`` / ``epsilon`` / ``confidence``
        (null without one). ``per_episode=True`` adds ``episodes_detail`` (every episode).
        """
        terminations: dict[str, int] = {}
        for r in self.results:
            key = str(r.termination)
            terminations[key] = terminations.get(key, 0) + 1
        d: dict[str, Any] = {
            "episodes": self.episodes,
            "success_rate": self.success_rate if self.results else None,
            "obstacle_entries": self.obstacle_entries,
            "agent_collisions": self.agent_collisions,
            "fallback_collisions": self.fallback_collisions,
            "fallbacks": self.fallbacks,
            "mean_steps_to_goal": self.mean_steps_to_goal,
            "step_time_ms": self.step_time_ms(),
            "successes": self.successes,
            "truncations": self.truncations,
            "workspace_exits": self.workspace_exits,
            "terminations": dict(sorted(terminations.items())),
            "total_steps": self.total_steps,
            "mean_final_distance": (float(np.mean([r.final_distance for r in self.results]))
                                    if self.results else None),
            "failed_episodes": [
                {"index": r.index, "termination": r.termination, "steps": r.steps,
                 "final_distance": _finite_or_none(r.final_distance),
                 "fallbacks": r.fallbacks}
                for r in self.failures()
            ],
            "seed": self.seed,
            "config": self.config.to_dict(),
            "env_kwargs": {k: (list(v) if isinstance(v, tuple) else v)
                           for k, v in self.env_kwargs.items()},
            "gap_bound": self.gap_bound,
            "epsilon": self.epsilon,
            "confidence": self.confidence,
        }
        if per_episode:
            d["episodes_detail"] = [r.to_dict() for r in self.results]
        return d

    def format(self) -> str:
        """Human-readable report (what the CLI prints)."""
        t = self.step_time_ms()
        steps = self.mean_steps_to_goal

        def ms(v: float | None) -> str:
            return "n/a" if v is None else f"{v:.3f}"

        lines = [
            f"episodes:            {self.episodes} (seed {self.seed}, N_p = "
            f"{self.config.n_samples})",
            f"success rate:        {self.success_rate:.1%} ({self.successes}/{self.episodes}; "
            f"{self.truncations} truncated)",
            f"collisions:          {self.obstacle_entries} obstacle entries, "
            f"{self.workspace_exits} workspace exits, {self.agent_collisions} agent collisions "
            f"while feasible, {self.fallback_collisions} during fallback",
            "mean steps to goal:  " + ("n/a" if steps is None else
                                       f"{steps:.1f} ({steps * self.config.dt:.2f} s)"),
            f"step solve time:     p50 {ms(t['p50'])} ms, p95 {ms(t['p95'])} ms, "
            f"p99 {ms(t['p99'])} ms (over {self.total_steps} steps)",
            f"fallback steps:      {self.fallbacks}",
        ]
        if self.gap_bound is not None:
            lines.append(f"certificate:         per-step gap <= {self.gap_bound:.4g} m w.p. "
                         f">= {1 - float(self.epsilon or 0):.4g} at confidence "
                         f"{float(self.confidence or 0):.4g}")
        fails = self.failures()
        if fails:
            shown = ", ".join(f"#{r.index} ({r.termination})" for r in fails[:10])
            more = f" and {len(fails) - 10} more" if len(fails) > 10 else ""
            lines.append(f"failed episodes:     {shown}{more}")
        return "\n".join(lines)


# --------------------------------------------------------------------------- seeding
def episode_seeds(seed: int | np.random.SeedSequence, n_episodes: int
                  ) -> list[np.random.SeedSequence]:
    """Per-episode seed sequences: ``SeedSequence(seed).spawn(n_episodes)``."""
    root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return root.spawn(int(n_episodes))


def _split_seed(seed: int | np.random.SeedSequence) -> tuple[int, np.random.Generator]:
    """Environment reset seed and MPC generator of one episode (children 0 / 1 of ``seed``).

    Does not modify ``seed``: the same SeedSequence always gives the same episode.
    """
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer | np.random.SeedSequence):
        raise TypeError(f"seed must be an int or a numpy SeedSequence, got {seed!r}")
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    # children 0 and 1 built explicitly: ``ss.spawn`` would advance ``ss`` and make a second run
    # with the same SeedSequence object differ
    env_ss, mpc_ss = (np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, k),
                                             pool_size=ss.pool_size) for k in (0, 1))
    env_seed = int(env_ss.generate_state(1, dtype=np.uint32)[0])
    return env_seed, np.random.default_rng(mpc_ss)


# --------------------------------------------------------------------------- environment
def make_env(mpc: PercentileMPC | None = None, **env_kwargs: Any) -> gym.Env:
    """``gymnasium.make("nmpc_gap/UnicycleGrid-v0", ...)`` matching ``mpc``'s scene distribution.

    The scene-distribution parameters (``n_obstacles``, ``n_goals``, ``n_others``,
    ``grid_shape``, ``max_tries``, ``min_separation``) default to ``mpc.scene_distribution``
    (the one a calibration certificate was made for); passing a different value raises
    :class:`ValueError` when the controller carries a certificate. Other keyword arguments
    (``others_motion``, ``others_max_speed``, ``max_episode_steps``, ...) go to
    ``gymnasium.make`` unchanged.
    """
    import gymnasium as gym

    import nmpc_gap.envs  # noqa: F401  (registers the environment)

    kwargs = dict(env_kwargs)
    if mpc is not None:
        dist = mpc.scene_distribution
        mismatched = []
        for name in _SCENE_FIELDS:
            mine = getattr(dist, name)
            if name in kwargs:
                given = kwargs[name]
                same = (tuple(given) == tuple(mine)) if name == "grid_shape" else given == mine
                if not same:
                    mismatched.append(f"{name}: controller {mine!r}, environment {given!r}")
            else:
                kwargs[name] = tuple(mine) if name == "grid_shape" else mine
        if mismatched and mpc.certificate is not None:
            raise ValueError("the environment's scene distribution differs from the one the "
                             "controller's certificate was made for: " + "; ".join(mismatched))
    return gym.make(ENV_ID, **kwargs)


# --------------------------------------------------------------------------- one episode
def run_episode(
    mpc: PercentileMPC,
    env: gym.Env,
    *,
    seed: int | np.random.SeedSequence,
    record: bool = False,
    max_steps: int | None = None,
    index: int | None = None,
    scene: Scene | None = None,
) -> EpisodeResult:
    """Run one closed-loop episode of ``mpc`` in ``env`` (a ``nmpc_gap/UnicycleGrid-v0``).

    Parameters
    ----------
    mpc : PercentileMPC
        The controller; each step calls ``mpc.solve`` with the observation's poses, the
        ``info`` scene and the others' velocities (exactly what ``mpc.act`` does) and this
        episode's generator.
    env : gymnasium.Env
        The environment (wrapped or not); it is reset here.
    seed : int or SeedSequence
        Episode seed; spawned into the environment's reset seed and the MPC's generator.
    record : bool
        Keep an :class:`EpisodeRecording` (poses, samples, costs, chosen waypoints per step)
        for :func:`nmpc_gap.arena.animation.save_episode_gif`.
    max_steps : int, optional
        Stop (as truncated) after this many steps even if the environment's time limit is longer.
    index : int, optional
        Stored in the result (episode number within :func:`simulate`).
    scene : Scene, optional
        Start from this scene (``env.reset(options={"scene": scene})``) instead of a random one;
        the seed still drives the other robots' random walk and the sampling.
    """
    if not isinstance(mpc, PercentileMPC):
        raise TypeError(f"mpc must be a PercentileMPC, got {type(mpc).__name__}")
    if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int)
                                  or max_steps < 1):
        raise ValueError(f"max_steps must be a positive integer or None, got {max_steps!r}")
    env_seed, rng = _split_seed(seed)
    base = env.unwrapped
    obs, info = env.reset(seed=env_seed, options=None if scene is None else {"scene": scene})
    scene = info["scene"]
    assert isinstance(scene, Scene)
    infeasible_cost = float(mpc.config.infeasible_cost)

    def poses() -> tuple[np.ndarray, np.ndarray]:
        return (np.asarray(base.agent_pose, dtype=float).reshape(3),
                np.asarray(base.others_poses, dtype=float).reshape(-1, 3))

    def min_distance(agent: np.ndarray, others: np.ndarray) -> float:
        if others.shape[0] == 0:
            return math.inf
        return float(np.min(np.linalg.norm(others[:, :2] - agent[:2], axis=1)))

    agent, others = poses()
    start_distance = float(info["distance"])
    closest = min_distance(agent, others)
    rec_agent = [agent]
    rec_others = [others]
    rec_distance = [start_distance]
    rec_points: list[np.ndarray] = []
    rec_costs: list[np.ndarray] = []
    rec_chosen: list[np.ndarray] = []
    rec_fallback: list[bool] = []

    times: list[float] = []
    obstacle_entries = workspace_exits = agent_collisions = fallback_collisions = fallbacks = 0
    steps = 0
    success = truncated = False
    termination: str | None = None
    cert = mpc.certificate
    while True:
        t0 = time.perf_counter()
        sol = mpc.solve(obs["agent"], info["scene"], obs["others"], rng=rng,
                        others_velocity=info.get("others_velocity"))
        times.append(time.perf_counter() - t0)
        fallback = bool(sol.fallback)
        fallbacks += fallback
        if record:
            rec_points.append(np.asarray(sol.result.samples, dtype=np.float32))
            rec_costs.append(np.asarray(sol.result.costs, dtype=np.float32))
            rec_chosen.append(np.asarray(sol.waypoint, dtype=float).reshape(2))
            rec_fallback.append(fallback)

        obs, _reward, terminated, env_truncated, info = env.step(sol.control)
        steps += 1
        agent, others = poses()
        point = agent[None, :2]
        if not bool(np.asarray(scene.in_workspace(point))[0]):
            workspace_exits += 1
        elif bool(np.asarray(scene.in_obstacle(point))[0]):
            obstacle_entries += 1
        dist = min_distance(agent, others)
        closest = min(closest, dist)
        if dist < COLLISION_DISTANCE:
            if fallback:
                fallback_collisions += 1
            else:
                agent_collisions += 1
        if record:
            rec_agent.append(agent)
            rec_others.append(others)
            rec_distance.append(float(info["distance"]))

        if terminated:
            success = bool(info.get("reached_goal", False))
            collision = info.get("collision")
            termination = "goal" if success else (str(collision) if collision else None)
            break
        if env_truncated or (max_steps is not None and steps >= max_steps):
            truncated = True
            termination = "truncated"
            break

    recording = None
    if record:
        m = others.shape[0]
        n_p = int(mpc.config.n_samples)
        recording = EpisodeRecording(
            scene=scene,
            agent=np.array(rec_agent),
            others=np.array(rec_others).reshape(len(rec_others), m, 3),
            waypoints=(np.array(rec_points) if rec_points
                       else np.zeros((0, n_p, 2), dtype=np.float32)),
            costs=np.array(rec_costs) if rec_costs else np.zeros((0, n_p), dtype=np.float32),
            chosen=np.array(rec_chosen).reshape(-1, 2),
            fallback=np.array(rec_fallback, dtype=bool),
            distance=np.array(rec_distance),
            dt=float(base.dt),
            infeasible_cost=infeasible_cost,
            gap_bound=None if cert is None else float(cert.bound),
            epsilon=None if cert is None else float(cert.epsilon),
            confidence=None if cert is None else float(cert.confidence),
        )
    return EpisodeResult(
        index=index,
        success=success,
        steps=steps,
        truncated=truncated,
        termination=termination,
        obstacle_entries=obstacle_entries,
        workspace_exits=workspace_exits,
        agent_collisions=agent_collisions,
        fallback_collisions=fallback_collisions,
        fallbacks=fallbacks,
        step_times=np.array(times),
        final_distance=float(info["distance"]),
        min_agent_distance=closest,
        start_distance=start_distance,
        recording=recording,
    )


# --------------------------------------------------------------------------- many episodes
def build_controller(
    config: MPCConfig | None = None,
    certificate: CalibrationCertificate | str | Any | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
) -> PercentileMPC:
    """The controller :func:`simulate` runs.

    With a certificate path (or object) and no ``config``, the controller is configured as the
    certificate says (:meth:`PercentileMPC.from_certificate`); with both, ``config`` must match
    the certificate (otherwise :class:`~nmpc_gap.mpc.certificate.CertificateMismatchError`, a
    ``ValueError``, names the differing fields). Without a certificate the controller's scene
    distribution is the environment's (from ``env_kwargs``).
    """
    from nmpc_gap.arena.scene import SceneDistribution
    from nmpc_gap.mpc.certificate import CalibrationCertificate

    if config is not None and not isinstance(config, MPCConfig):
        raise TypeError(f"config must be an MPCConfig, got {type(config).__name__}")
    kwargs = dict(env_kwargs or {})
    if certificate is None:
        dist_kwargs = {k: kwargs[k] for k in _SCENE_FIELDS if k in kwargs}
        if "grid_shape" in dist_kwargs:
            dist_kwargs["grid_shape"] = tuple(dist_kwargs["grid_shape"])
        return PercentileMPC(config=config or MPCConfig(),
                             scene_distribution=SceneDistribution(**dist_kwargs))
    if config is None and not isinstance(certificate, CalibrationCertificate):
        return PercentileMPC.from_certificate(certificate)
    cert = (certificate if isinstance(certificate, CalibrationCertificate)
            else CalibrationCertificate.from_json(certificate))
    if config is None:
        config = MPCConfig(**cert.config["mpc"])
    params = {k: v for k, v in cert.config.get("scene_distribution", {}).items() if k != "kind"}
    if "grid_shape" in params:
        params["grid_shape"] = tuple(params["grid_shape"])
    mpc = PercentileMPC(config=config, scene_distribution=SceneDistribution(**params))
    mpc.attach(cert)
    return mpc


def simulate(
    n_episodes: int = 200,
    seed: int = 0,
    *,
    config: MPCConfig | None = None,
    certificate: CalibrationCertificate | str | Any | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    mpc: PercentileMPC | None = None,
    max_steps: int | None = None,
    progress: bool = True,
    episodes: Sequence[int] | None = None,
) -> SimulationSummary:
    """Run ``n_episodes`` seeded closed-loop episodes and aggregate them.

    Parameters
    ----------
    n_episodes : int
        Number of episodes (the reliability target is stated for 200).
    seed : int
        Root seed; episode ``i`` uses ``SeedSequence(seed).spawn(n_episodes)[i]``.
    config : MPCConfig, optional
        Controller settings (paper defaults; from the certificate when only that is given).
    certificate : CalibrationCertificate or path, optional
        Calibration certificate to attach; a mismatched one raises a ``ValueError`` naming the
        differing fields.
    env_kwargs : mapping, optional
        Keyword arguments of ``gymnasium.make("nmpc_gap/UnicycleGrid-v0", ...)`` (e.g.
        ``n_others``, ``others_motion``, ``max_episode_steps``).
    mpc : PercentileMPC, optional
        Use this controller instead of building one from ``config`` / ``certificate``.
    max_steps : int, optional
        Per-episode step limit below the environment's (counted as truncation).
    progress : bool
        Show a tqdm progress bar.
    episodes : sequence of int, optional
        Run only these episode indices (each with its own seed from the ``n_episodes`` spawn),
        e.g. to re-run the failures of a large run.
    """
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
        raise ValueError(f"n_episodes must be a positive integer, got {n_episodes!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if mpc is None:
        mpc = build_controller(config, certificate, env_kwargs)
    elif config is not None or certificate is not None:
        raise ValueError("pass either mpc or config/certificate, not both")
    env_kw = dict(env_kwargs or {})
    seeds = episode_seeds(int(seed), n_episodes)
    indices = list(range(n_episodes)) if episodes is None else [int(i) for i in episodes]
    bad = [i for i in indices if not 0 <= i < n_episodes]
    if bad:
        raise ValueError(f"episodes must be indices in [0, {n_episodes - 1}], got {bad[:5]}")

    from tqdm.auto import tqdm

    env = make_env(mpc, **env_kw)
    results: list[EpisodeResult] = []
    try:
        bar = tqdm(indices, desc="simulate", unit="ep", disable=not progress, dynamic_ncols=True)
        for i in bar:
            r = run_episode(mpc, env, seed=seeds[i], max_steps=max_steps, index=i)
            results.append(r)
            if progress:
                ok = sum(x.success for x in results)
                bar.set_postfix(success=f"{ok}/{len(results)}",
                                collisions=sum(x.agent_collisions + x.obstacle_entries
                                               + x.workspace_exits for x in results),
                                refresh=False)
        bar.close()
    finally:
        env.close()
    cert = mpc.certificate
    return SimulationSummary(
        results=tuple(results),
        seed=int(seed),
        config=mpc.config,
        env_kwargs=env_kw,
        gap_bound=None if cert is None else float(cert.bound),
        epsilon=None if cert is None else float(cert.epsilon),
        confidence=None if cert is None else float(cert.confidence),
    )

