"""Records of closed-loop episodes: one episode's outcome and frames, and their summary.

:class:`EpisodeResult` is one episode of the percentile MPC in ``nmpc_gap/UnicycleGrid-v0`` (run
by :func:`nmpc_gap.envs.simulation.run_episode`), :class:`EpisodeRecording` its frames for
:func:`nmpc_gap.arena.animation.save_episode_gif`, and :class:`SimulationSummary` the aggregate of
many (what ``nmpc-gap simulate`` prints and writes as JSON). Nothing here imports Gymnasium.

What is counted (per step ``k``: the MPC solves at the state before the step, the environment
then applies the control)
    * **obstacle entry**: after the step the robot's position is inside a static-obstacle cell
      (:meth:`Scene.in_obstacle`, open cells: driving along an obstacle's edge is not an entry);
    * **workspace exit**: after the step the robot is outside ``W`` (reported separately);
    * **agent collision**: after the step another robot is closer than ``0.11 m`` (two robot
      radii, :data:`~nmpc_gap.arena.unicycle.COLLISION_DISTANCE`) *and* the MPC's solution at
      step ``k`` was feasible — the controller chose a waypoint whose rollout it predicted safe
      and still got hit, its fault;
    * **fallback collision**: the same distance condition at a *fallback* step (no sampled
      waypoint was feasible, the robot applied the safest constant control of
      :mod:`nmpc_gap.arena.fallback`), e.g. an uncontrolled robot, which ignores the controlled
      one, driving into it faster than it can back away, or a scene that starts with the robots
      closer than 0.11 m;
    * **fallback**: a step at which no sampled waypoint was feasible;
    * **start contact**: the episode's scene starts with another robot closer than 0.11 m
      (the paper's scene rules allow it; such a robot collides on the first step whatever the
      controller does). **Avoidable collisions** are the agent collisions (while feasible or
      during fallback) of the episodes that did not start in contact.

    All counts are computed from the unclipped float64 state (``env.unwrapped.agent_pose`` /
    ``others_poses``), independently of the environment's ``info["collision"]`` (which is
    recorded as :attr:`EpisodeResult.termination`). The environment terminates on every
    collision, so each episode has at most one collision of any kind (and at most one obstacle
    entry); the counts are kept per step so that an environment that did not terminate would
    still be measured correctly.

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
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from nmpc_gap.arena.scene import Scene
from nmpc_gap.arena.unicycle import COLLISION_DISTANCE
from nmpc_gap.arena.waypoint import MPCConfig
from nmpc_gap.mpc.solution import MPCSolution

if TYPE_CHECKING:  # pragma: no cover - typing only
    from nmpc_gap.mpc.certificate import CalibrationCertificate

__all__ = [
    "SUMMARY_KEYS",
    "EpisodeRecording",
    "EpisodeRecorder",
    "EpisodeResult",
    "SimulationSummary",
    "certificate_fields",
]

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
    annulus : (float, float) or None
        The waypoint annulus radii ``(r_min, r_max)`` around the robot, metres.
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
    annulus: tuple[float, float] | None = None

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
        Episode number within :func:`~nmpc_gap.envs.simulation.simulate` (None for a
        stand-alone :func:`~nmpc_gap.envs.simulation.run_episode`).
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
    start_contact : bool
        The episode started with another robot closer than 0.11 m (a start contact).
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
    start_contact: bool = False

    @property
    def avoidable_collisions(self) -> int:
        """Agent collisions (feasible or fallback) unless the episode started in contact."""
        return 0 if self.start_contact else self.agent_collisions + self.fallback_collisions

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
            "start_contact": self.start_contact,
        }


def _finite_or_none(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(x)


def certificate_fields(cert: CalibrationCertificate | None) -> dict[str, float | None]:
    """``gap_bound``, ``epsilon``, ``confidence`` of a calibration certificate (None without)."""
    if cert is None:
        return {"gap_bound": None, "epsilon": None, "confidence": None}
    return {"gap_bound": float(cert.bound), "epsilon": float(cert.epsilon),
            "confidence": float(cert.confidence)}


class _EpisodeTotal:
    """Read-only attribute of :class:`SimulationSummary`: an :class:`EpisodeResult` field summed
    over the episodes (the field of the attribute's own name unless one is given)."""

    def __init__(self, field_name: str | None = None) -> None:
        self.field_name = field_name

    def __set_name__(self, owner: type, name: str) -> None:
        self.field_name = self.field_name or name
        self.__doc__ = f"Sum of ``EpisodeResult.{self.field_name}`` over the episodes."

    def __get__(self, summary: Any, owner: type | None = None) -> Any:
        if summary is None:
            return self
        return int(sum(getattr(r, self.field_name) for r in summary.results))


def _percentiles_ms(times: np.ndarray) -> dict[str, float | None]:
    if times.size == 0:
        return {"p50": None, "p95": None, "p99": None}
    p = np.percentile(times, [50, 95, 99]) * 1e3
    return {"p50": float(p[0]), "p95": float(p[1]), "p99": float(p[2])}


@dataclass(frozen=True, eq=False)
class SimulationSummary:
    """Aggregate of :func:`nmpc_gap.envs.simulation.simulate` (printed by ``nmpc-gap simulate``,
    JSON via :meth:`to_dict`).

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
    def success_rate(self) -> float:
        return self.successes / self.episodes if self.results else float("nan")

    successes = _EpisodeTotal("success")
    truncations = _EpisodeTotal("truncated")
    total_steps = _EpisodeTotal("steps")
    obstacle_entries = _EpisodeTotal()
    workspace_exits = _EpisodeTotal()
    agent_collisions = _EpisodeTotal()
    fallback_collisions = _EpisodeTotal()
    fallbacks = _EpisodeTotal()
    start_contacts = _EpisodeTotal("start_contact")
    avoidable_collisions = _EpisodeTotal()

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

        Extras: ``successes``, ``truncations``, ``workspace_exits``, ``start_contacts``
        (episodes that start with robots closer than 0.11 m), ``avoidable_collisions`` (agent
        collisions in the other episodes), ``terminations`` (count per reason),
        ``total_steps``, ``mean_final_distance`` and ``failed_episodes`` (index, termination,
        steps, final distance, fallbacks, start contact of every unsuccessful episode),
        ``seed``, ``config``,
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
            "start_contacts": self.start_contacts,
            "avoidable_collisions": self.avoidable_collisions,
            "terminations": dict(sorted(terminations.items())),
            "total_steps": self.total_steps,
            "mean_final_distance": (float(np.mean([r.final_distance for r in self.results]))
                                    if self.results else None),
            "failed_episodes": [
                {"index": r.index, "termination": r.termination, "steps": r.steps,
                 "final_distance": _finite_or_none(r.final_distance),
                 "fallbacks": r.fallbacks, "start_contact": r.start_contact}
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
            f"start contacts:      {self.start_contacts} episodes start with robots closer than "
            f"{COLLISION_DISTANCE:.2f} m; {self.avoidable_collisions} agent collisions in the "
            "other episodes",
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




class EpisodeRecorder:
    """Collects the frames of one episode into an :class:`EpisodeRecording`.

    Start with the first frame, then call :meth:`step` with each step's solution and
    :meth:`frame` with the state after the step; :meth:`finish` builds the recording.
    """

    def __init__(self, agent: np.ndarray, others: np.ndarray, distance: float) -> None:
        self._agent = [agent]
        self._others = [others]
        self._distance = [distance]
        self._points: list[np.ndarray] = []
        self._costs: list[np.ndarray] = []
        self._chosen: list[np.ndarray] = []
        self._fallback: list[bool] = []

    def step(self, solution: MPCSolution) -> None:
        """The step's samples, their costs, the chosen waypoint and whether it fell back."""
        self._points.append(np.asarray(solution.result.samples, dtype=np.float32))
        self._costs.append(np.asarray(solution.result.costs, dtype=np.float32))
        self._chosen.append(np.asarray(solution.waypoint, dtype=float).reshape(2))
        self._fallback.append(bool(solution.fallback))

    def frame(self, agent: np.ndarray, others: np.ndarray, distance: float) -> None:
        """The poses and the distance to the goal after a step."""
        self._agent.append(agent)
        self._others.append(others)
        self._distance.append(distance)

    def finish(self, scene: Scene, config: MPCConfig, dt: float,
               certificate: CalibrationCertificate | None) -> EpisodeRecording:
        """The recording of ``scene`` under a controller with ``config`` (and ``certificate``)."""
        m = self._others[-1].shape[0]
        n_p = int(config.n_samples)
        return EpisodeRecording(
            scene=scene,
            agent=np.array(self._agent),
            others=np.array(self._others).reshape(len(self._others), m, 3),
            waypoints=(np.array(self._points) if self._points
                       else np.zeros((0, n_p, 2), dtype=np.float32)),
            costs=(np.array(self._costs) if self._costs
                   else np.zeros((0, n_p), dtype=np.float32)),
            chosen=np.array(self._chosen).reshape(-1, 2),
            fallback=np.array(self._fallback, dtype=bool),
            distance=np.array(self._distance),
            dt=float(dt),
            infeasible_cost=float(config.infeasible_cost),
            **certificate_fields(certificate),
            annulus=(float(config.r_min), float(config.r_max)),
        )
