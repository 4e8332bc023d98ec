"""The built-in arena as a problem family (paper Sections IV-A to IV-C, Theorem 3).

:class:`ArenaFamily` is a family like any other (:mod:`~nmpc_gap.calibration.family`): it draws
a scene of its ``scene_distribution`` (the distribution ``env.reset`` uses), poses the waypoint
problem (eq. NMPC-B) at the start pose (``states="start"``, the paper) or at a uniformly drawn
step of a closed-loop episode of the controller in ``nmpc_gap/UnicycleGrid-v0``
(``states="closed_loop"``, :class:`ClosedLoopSettings`), solves it with the controller itself
(:meth:`nmpc_gap.PercentileMPC.solve`, the compiled step where numba is installed) and refers
it to the CasADi/IPOPT reference (:class:`~nmpc_gap.calibration.reference.ArenaReference`).
``calibrate(R, N_p, eps)`` is ``calibrate(R, N_p, eps, family=ArenaFamily())``; the
``config=``, ``scene_distribution=``, ``states=`` and ``closed_loop=`` keywords of
:func:`~nmpc_gap.calibration.calibrate` are this class's fields.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.arena.scene import Scene, SceneDistribution
from nmpc_gap.arena.shape_scenes import ShapeSceneDistribution, distribution_from_dict
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC, WaypointProblem
from nmpc_gap.calibration.arena_reference import ArenaReference
from nmpc_gap.calibration.family import Posed
from nmpc_gap.calibration.reference import ReferenceSettings
from nmpc_gap.calibration.streams import (
    EPISODE_STREAM,
    SCENE_STREAM,
    STEP_STREAM,
    EnvironmentStreams,
)
from nmpc_gap.certify._validation import check_positive_int
from nmpc_gap.mpc.certificate import ARENA_FAMILY, CalibrationCertificate

__all__ = ["STATES", "ArenaFamily", "ClosedLoopSettings", "closed_loop_state"]

STATES = ("start", "closed_loop")
"""Where problems are posed: at the start pose (the paper) or at a drawn closed-loop step."""
WEIGHTINGS = ("episode", "time")
"""How closed-loop steps are weighted (:attr:`ClosedLoopSettings.weighting`)."""


@dataclass(frozen=True)
class ClosedLoopSettings:
    """How ``states="closed_loop"`` picks the state of each environment's problem.

    The controller (``PercentileMPC`` with the run's settings and ``N_p``, its own generator)
    drives ``nmpc_gap/UnicycleGrid-v0`` from the environment's scene
    (``env.reset(seed=..., options={"scene": scene})``) until the episode ends (goal, collision)
    or ``max_steps`` steps; the problem is posed at a uniformly drawn step ``t`` of that episode,
    ``t ~ U{0, ..., L-1}`` over the ``L`` states at which the controller acted, with the robot
    pose and the others' positions (and velocities) it observed there. With several ``N_p``
    each controller drives its own episode (same scene, same environment seed), so each ``N_p``
    gets its own state and reference.
    """

    max_steps: int = 1500
    """Episode length limit T (the environment's own ``max_episode_steps``)."""

    others_motion: str = "random_walk"
    """Motion of the uncontrolled robots in the environment (``"random_walk"`` or ``"static"``)."""

    weighting: str = "episode"
    """Which distribution of closed-loop states is certified. ``"episode"`` (default): one
    uniformly drawn step of each episode, so every episode weighs the same and a step of a long
    episode weighs less than one of a short episode (the gap grows with episode length, so this
    under-weights the hard steps; the certificate says so). ``"time"``: every step of the
    closed loop weighs the same: ``t ~ U{0, ..., max_steps - 1}`` is kept if the episode lasted
    longer than ``t`` (probability ``L / max_steps``), else the environment draws a fresh scene
    and episode (its attempt streams, :meth:`~EnvironmentStreams.retry`), so the problem is a
    uniformly drawn step of the closed loop over all time (about ``max_steps / E[L]`` episodes
    per environment)."""

    max_attempts: int = 10_000
    """``"time"``: episodes tried per environment before it fails."""

    def __post_init__(self) -> None:
        check_positive_int("max_steps", self.max_steps)
        check_positive_int("max_attempts", self.max_attempts)
        if self.others_motion not in ("random_walk", "static"):
            raise ValueError(f"others_motion must be 'random_walk' or 'static', got "
                             f"{self.others_motion!r}")
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f"weighting must be one of {WEIGHTINGS}, got {self.weighting!r}")

    def describe(self) -> dict[str, Any]:
        """What the certificate's ``reference["closed_loop"]`` records (``max_attempts`` only
        where it matters)."""
        d = asdict(self)
        if self.weighting == "episode":
            d.pop("max_attempts")
        return d


_ENVS: dict[Any, Any] = {}
_SOLVERS: dict[Any, PercentileMPC] = {}


@dataclass(frozen=True)
class _Context:
    """What the arena's ``solve``/``describe`` need of a posed problem."""

    scene: Scene
    state: np.ndarray
    others: Any
    others_velocity: Any
    step: int | None = None
    episode_length: int | None = None
    attempts: int | None = None


@dataclass(frozen=True)
class ArenaFamily:
    """The built-in arena: scenes of ``scene_distribution`` (a grid
    :class:`~nmpc_gap.arena.scene.SceneDistribution` or general
    :class:`~nmpc_gap.arena.shape_scenes.ShapeSceneDistribution`), the waypoint problem of the
    controller ``config`` at ``states``, the CasADi reference with ``reference_settings``."""

    config: MPCConfig = field(default_factory=MPCConfig)
    scene_distribution: SceneDistribution | ShapeSceneDistribution = field(
        default_factory=SceneDistribution)
    reference_settings: ReferenceSettings | None = None
    states: str = "start"
    closed_loop: ClosedLoopSettings = field(default_factory=ClosedLoopSettings)

    name: ClassVar[str] = ARENA_FAMILY
    units: ClassVar[str] = "m"
    reference_settings_type: ClassVar[type] = ReferenceSettings
    fingerprinted: ClassVar[bool] = False
    """Its problems are the package's own code, bound by the controller's configuration and the
    package version (no code fingerprint)."""
    is_the_papers: ClassVar[bool] = True
    validation_environments: ClassVar[int] = 50_000
    """``nmpc-gap validate``'s default size: the paper's (Fig. 4)."""
    """The paper's problem (its rank-1 certificate is "the paper's")."""

    def __post_init__(self) -> None:
        if not isinstance(self.config, MPCConfig):
            raise TypeError(f"config must be an MPCConfig, got {type(self.config).__name__}")
        if not isinstance(self.scene_distribution, SceneDistribution | ShapeSceneDistribution):
            raise TypeError(f"scene_distribution must be a SceneDistribution or "
                            f"ShapeSceneDistribution, got {type(self.scene_distribution).__name__}")
        if self.states not in STATES:
            raise ValueError(f"states must be one of {STATES}, got {self.states!r}")
        if self.states == "start" and self.config.others_prediction == "constant_velocity":
            raise ValueError("others_prediction='constant_velocity' at states='start' would "
                             "certify a prediction that is never exercised (the others are at "
                             "rest at a start pose): calibrate it at states='closed_loop'")
        if not isinstance(self.closed_loop, ClosedLoopSettings):
            raise TypeError(f"closed_loop must be ClosedLoopSettings, got "
                            f"{type(self.closed_loop).__name__}")
        if self.reference_settings is not None and not isinstance(self.reference_settings,
                                                                  ReferenceSettings):
            raise TypeError(f"reference_settings must be ReferenceSettings, got "
                            f"{type(self.reference_settings).__name__}")

    @classmethod
    def from_certificate(cls, cert: CalibrationCertificate) -> ArenaFamily:
        """The arena a certificate was made for (its controller, scenes, states and episodes)."""
        cl = cert.reference.get("closed_loop")
        return cls(config=MPCConfig.from_dict(cert.config["mpc"]),
                   scene_distribution=distribution_from_dict(cert.config["scene_distribution"]),
                   states=cert.states,
                   closed_loop=ClosedLoopSettings(**cl) if cl else ClosedLoopSettings())

    # -------------------------------------------------------------- the family contract
    def sample(self, rng: Any) -> WaypointProblem:
        """The waypoint problem (eq. NMPC-B) at the start pose of a drawn scene."""
        scene = self.scene_distribution.sample(rng)
        return WaypointProblem(scene, scene.agent, scene.other_positions, self.config)

    def controller(self, n_samples: int, **kwargs: Any) -> PercentileMPC:
        """The controller with ``N_p = n_samples`` on the family's scene distribution."""
        return PercentileMPC(config=replace(self.config, n_samples=int(n_samples)),
                             scene_distribution=self.scene_distribution, **kwargs)

    def configuration(self) -> dict[str, Any]:
        """The controller's certified settings (``PercentileMPC.configuration()``)."""
        return self.controller(self.config.n_samples).configuration()

    def pose(self, streams: EnvironmentStreams, n_samples: Sequence[int]) -> list[Posed]:
        """At start poses one problem for every ``N_p``; in closed loop each ``N_p``'s
        controller drives its own episode and is posed at a drawn step of it."""
        scene = self.scene_distribution.sample(streams.generator(SCENE_STREAM))
        if self.states == "start":
            ctx = _Context(scene, np.asarray(scene.agent, dtype=float), scene.other_positions,
                           None)
            return [self._posed(ctx, ())] * len(n_samples)
        return [self._posed(closed_loop_state(self, streams, scene, n), (n,))
                for n in n_samples]

    def reference_context(self) -> dict[str, Any] | None:
        return self.closed_loop.describe() if self.states == "closed_loop" else None

    def _posed(self, ctx: _Context, suffix: tuple[int, ...]) -> Posed:
        problem = WaypointProblem(ctx.scene, ctx.state, ctx.others, self.config,
                                  others_velocity=ctx.others_velocity)
        return Posed(problem, suffix, ctx)

    def solve(self, posed: Posed, n_samples: int, rng: np.random.Generator
              ) -> tuple[float, np.ndarray]:
        """The controller's own step (:meth:`PercentileMPC.solve`)."""
        c: _Context = posed.context
        sol = _solver(self, n_samples).solve(c.state, c.scene, c.others, rng=rng,
                                             others_velocity=c.others_velocity)
        return float(sol.cost), np.asarray(sol.result.x)

    def describe(self, posed: Posed, reference_x: Any) -> dict[str, Any]:
        """Per-``N_p`` record fields: whether the reference lies in an obstacle (a consistency
        count: the controller scores such waypoints infeasible), the step and episode length
        of a closed-loop state, the pose."""
        c: _Context = posed.context
        inside = c.scene.in_obstacle(np.asarray(reference_x, dtype=float).reshape(-1, 2))
        out = {"reference_in_obstacle": bool(inside[0]), "step": c.step,
               "episode_length": c.episode_length,
               "state": np.asarray(c.state, dtype=float).tolist()}
        if self.states == "closed_loop" and self.closed_loop.weighting == "time":
            out["attempts"] = c.attempts
        return out

    def default_reference(self) -> ArenaReference:
        return ArenaReference(self.reference_settings or ReferenceSettings())

    def reference_from_settings(self, settings: ReferenceSettings) -> ArenaReference:
        return ArenaReference(settings)

    def certificate_config(self, n_samples: int) -> dict[str, Any]:
        """``PercentileMPC(config with N_p, scene_distribution).configuration()``, what
        :meth:`PercentileMPC.from_certificate` rebuilds the controller from."""
        return self.controller(n_samples).configuration()

    def certificate_fields(self) -> dict[str, Any]:
        """None: an arena certificate has the family fields' defaults."""
        return {}

    def gap_extras(self, ok: Sequence[dict[str, Any]], k: int) -> dict[str, Any]:
        """References inside obstacles (should be 0) and, in closed loop, the mean step and
        episode length."""
        out: dict[str, Any] = {
            "reference_in_obstacle": int(sum(r["reference_in_obstacle"][k] for r in ok))}
        if self.states == "closed_loop":
            steps = np.array([r["step"][k] for r in ok])
            lengths = np.array([r["episode_length"][k] for r in ok])
            out["closed_loop"] = {
                "mean_step": float(steps.mean()) if ok else 0.0,
                "mean_episode_length": float(lengths.mean()) if ok else 0.0,
            }
        return out

    def key(self) -> dict[str, Any]:
        """The checkpoint header's arena fields."""
        mpc = self.config.to_dict()
        mpc.pop("n_samples")
        return {"states": self.states, "mpc": mpc,
                "scene_distribution": self.scene_distribution.to_dict(),
                "closed_loop": self.reference_context()}


def _solver(family: ArenaFamily, n_samples: int) -> PercentileMPC:
    """The ``N_p = n_samples`` controller, made once per process and settings; every
    :meth:`~PercentileMPC.solve` gets its own generator, so sharing it changes nothing."""
    key = (family.config, family.scene_distribution, int(n_samples))
    mpc = _SOLVERS.get(key)
    if mpc is None:
        mpc = _SOLVERS[key] = family.controller(n_samples)
    return mpc


def episode_env(family: ArenaFamily, driver: PercentileMPC) -> Any:
    """A per-process ``nmpc_gap/UnicycleGrid-v0`` for the family's scenes and episodes (made
    by :func:`nmpc_gap.envs.simulation.make_env`; Gymnasium is imported then)."""
    key = (family.scene_distribution, family.closed_loop)
    env = _ENVS.get(key)
    if env is None:
        from nmpc_gap.envs.simulation import make_env

        env = make_env(driver, max_episode_steps=family.closed_loop.max_steps,
                       others_motion=family.closed_loop.others_motion)
        _ENVS[key] = env
    return env


def _acted_states(env: Any, driver: PercentileMPC, env_seed: int, scene: Scene,
                  max_steps: int) -> list[tuple[dict[str, Any], dict[str, Any]]]:
    """``(observation, info)`` of every step at which ``driver`` acted in one episode."""
    obs, info = env.reset(seed=env_seed, options={"scene": scene})
    history = [(obs, info)]
    for _ in range(max_steps):
        obs, _, terminated, truncated, info = env.step(driver.act(obs, info))
        if terminated or truncated:
            break
        history.append((obs, info))
    return history


def closed_loop_state(family: ArenaFamily, streams: EnvironmentStreams, scene: Scene,
                      n_samples: int) -> _Context:
    """The state of a drawn step of the ``N_p = n_samples`` controller's episode: uniform over
    the episode's steps (``weighting="episode"``), or uniform over ``max_steps`` and kept only
    if the episode lasted that long, else a fresh scene and episode (``"time"``)."""
    cl = family.closed_loop
    for attempt in range(cl.max_attempts if cl.weighting == "time" else 1):
        s = streams.retry(attempt)
        if attempt:
            scene = family.scene_distribution.sample(s.generator(SCENE_STREAM))
        driver = family.controller(n_samples, rng=s.generator(EPISODE_STREAM, n_samples))
        env = episode_env(family, driver)
        env_seed = int(s.seed_sequence(EPISODE_STREAM).generate_state(1)[0])
        history = _acted_states(env, driver, env_seed, scene, cl.max_steps)
        u = float(s.generator(STEP_STREAM).random())
        if cl.weighting == "episode":
            t = min(int(u * len(history)), len(history) - 1)
            break
        t = min(int(u * cl.max_steps), cl.max_steps - 1)
        if t < len(history):
            break
    else:
        raise RuntimeError(f"no time-weighted closed-loop step in {cl.max_attempts} episodes")
    obs, info = history[t]
    return _Context(
        scene=scene,
        state=np.asarray(obs["agent"], dtype=float),
        others=np.asarray(obs["others"], dtype=float)[:, :2],
        others_velocity=np.asarray(info.get("others_velocity",
                                            np.zeros((len(obs["others"]), 2))), dtype=float),
        step=t,
        episode_length=len(history),
        attempts=attempt + 1,
    )
