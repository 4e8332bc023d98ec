"""Closed-loop simulation of the percentile MPC in ``nmpc_gap/UnicycleGrid-v0``.

:func:`run_episode` runs one episode of a :class:`~nmpc_gap.arena.waypoint.PercentileMPC` in the
Gymnasium environment and returns an :class:`~nmpc_gap.arena.episodes.EpisodeResult`;
:func:`simulate` runs many seeded episodes and aggregates them into a
:class:`~nmpc_gap.arena.episodes.SimulationSummary` (what ``nmpc-gap simulate`` prints and
writes as JSON). :mod:`nmpc_gap.arena.episodes` defines what is counted, success and timing.

Randomness
    Episode ``i`` of ``simulate(seed=s)`` uses child ``i`` of ``np.random.SeedSequence(s)``; that
    child is spawned once more into the environment's reset seed (scene, uncontrolled robots'
    random walk) and the MPC's sampling generator (passed to every ``solve`` call). An episode's
    outcome therefore depends only on ``(s, i)``: not on the order or number of episodes run, and
    not on the state of the controller's own ``rng``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from nmpc_gap.arena.episodes import (
    EpisodeRecorder,
    EpisodeResult,
    SimulationSummary,
    certificate_fields,
)
from nmpc_gap.arena.scene import Scene, SceneDistribution, nearest_distance
from nmpc_gap.arena.shape_scenes import distribution_from_dict
from nmpc_gap.arena.unicycle import COLLISION_DISTANCE
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC
from nmpc_gap.envs import UNICYCLE_GRID_ID
from nmpc_gap.mpc.certificate import CalibrationCertificate
from nmpc_gap.reporting import progress as progress_bar

__all__ = [
    "SCENE_FIELDS",
    "episode_seeds",
    "make_env",
    "run_episode",
    "build_controller",
    "simulate",
]

SCENE_FIELDS: tuple[str, ...] = ("n_obstacles", "n_goals", "n_others", "grid_shape",
                                 "max_tries", "min_separation")
"""Keyword arguments of the environment that set its scene distribution."""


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

    The scene-distribution parameters (:data:`SCENE_FIELDS`: ``n_obstacles``, ``n_goals``,
    ``n_others``, ``grid_shape``, ``max_tries``, ``min_separation``) default to
    ``mpc.scene_distribution`` (the one a calibration certificate was made for); passing a
    different value raises :class:`ValueError` when the controller carries a certificate. Other
    keyword arguments (``others_motion``, ``others_max_speed``, ``max_episode_steps``, ...) go to
    ``gymnasium.make`` unchanged.
    """
    kwargs = dict(env_kwargs)
    if mpc is not None:
        dist = mpc.scene_distribution
        mismatched = []
        for name in SCENE_FIELDS:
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
    return gym.make(UNICYCLE_GRID_ID, **kwargs)


# --------------------------------------------------------------------------- one episode
@dataclass
class _Tally:
    """The per-step counts of one episode (defined in :mod:`nmpc_gap.arena.episodes`)."""

    scene: Scene
    closest: float
    obstacle_entries: int = 0
    workspace_exits: int = 0
    agent_collisions: int = 0
    fallback_collisions: int = 0
    fallbacks: int = 0

    def count(self, agent: np.ndarray, others: np.ndarray, fallback: bool) -> None:
        """Count the state after a step solved with (``fallback``) or without fallback."""
        self.fallbacks += fallback
        point = agent[None, :2]
        if not bool(np.asarray(self.scene.in_workspace(point))[0]):
            self.workspace_exits += 1
        elif bool(np.asarray(self.scene.in_obstacle(point))[0]):
            self.obstacle_entries += 1
        dist = nearest_distance(agent, others)
        self.closest = min(self.closest, dist)
        if dist < COLLISION_DISTANCE:
            if fallback:
                self.fallback_collisions += 1
            else:
                self.agent_collisions += 1

    def counts(self) -> dict[str, int]:
        return {"obstacle_entries": self.obstacle_entries, "workspace_exits": self.workspace_exits,
                "agent_collisions": self.agent_collisions,
                "fallback_collisions": self.fallback_collisions, "fallbacks": self.fallbacks}


def _poses(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    """The unclipped float64 poses of the controlled and the uncontrolled robots."""
    base = env.unwrapped
    return (np.asarray(base.agent_pose, dtype=float).reshape(3),
            np.asarray(base.others_poses, dtype=float).reshape(-1, 3))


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
        The controller; each step calls ``mpc.solve`` with the poses of
        :meth:`~nmpc_gap.arena.waypoint.PercentileMPC.planning_state` (the environment's exact
        float64 ``info["agent_state"]`` / ``info["others_state"]``, else the observation's), the
        ``info`` scene and the others' velocities (exactly what ``mpc.act`` does) and this
        episode's generator.
    env : gymnasium.Env
        The environment (wrapped or not); it is reset here.
    seed : int or SeedSequence
        Episode seed; spawned into the environment's reset seed and the MPC's generator.
    record : bool
        Keep an :class:`~nmpc_gap.arena.episodes.EpisodeRecording` (poses, samples, costs,
        chosen waypoints per step) for :func:`nmpc_gap.arena.animation.save_episode_gif`.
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
    obs, info = env.reset(seed=env_seed, options=None if scene is None else {"scene": scene})
    scene = info["scene"]
    assert isinstance(scene, Scene)
    agent, others = _poses(env)
    start_distance = float(info["distance"])
    start_gap = nearest_distance(agent, others)
    tally = _Tally(scene, start_gap)
    recorder = EpisodeRecorder(agent, others, start_distance) if record else None
    times: list[float] = []
    steps = 0
    while True:
        t0 = time.perf_counter()
        state, others_now = mpc.planning_state(obs, info)
        sol = mpc.solve(state, info["scene"], others_now, rng=rng,
                        others_velocity=info.get("others_velocity"))
        times.append(time.perf_counter() - t0)
        obs, _reward, terminated, env_truncated, info = env.step(sol.control)
        steps += 1
        agent, others = _poses(env)
        tally.count(agent, others, bool(sol.fallback))
        if recorder is not None:
            recorder.step(sol)
            recorder.frame(agent, others, float(info["distance"]))
        terminated = bool(terminated)
        truncated = not terminated and bool(env_truncated
                                            or (max_steps is not None and steps >= max_steps))
        if terminated or truncated:
            break
    success = terminated and bool(info.get("reached_goal", False))
    collision = info.get("collision")
    termination = ("truncated" if truncated else "goal" if success
                   else str(collision) if collision else None)
    return EpisodeResult(
        index=index,
        success=success,
        steps=steps,
        truncated=truncated,
        termination=termination,
        **tally.counts(),
        step_times=np.array(times),
        final_distance=float(info["distance"]),
        min_agent_distance=tally.closest,
        start_distance=start_distance,
        recording=None if recorder is None else recorder.finish(
            scene, mpc.config, float(env.unwrapped.dt), mpc.certificate),
        start_contact=start_gap < COLLISION_DISTANCE,
    )


# --------------------------------------------------------------------------- many episodes
def build_controller(
    config: MPCConfig | None = None,
    certificate: CalibrationCertificate | str | Any | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    *,
    verify_key: Any = None,
) -> PercentileMPC:
    """The controller :func:`simulate` runs.

    With a certificate path (or object) and no ``config``, the controller is configured as the
    certificate says (as :meth:`PercentileMPC.from_certificate`); with both, ``config`` must match
    the certificate (otherwise :class:`~nmpc_gap.mpc.certificate.CertificateMismatchError`, a
    ``ValueError``, names the differing fields). Without a certificate the controller's scene
    distribution is the environment's (from ``env_kwargs``). A certificate is loaded with every
    check of :mod:`nmpc_gap.mpc.certificate`; with ``verify_key`` (a key file path or
    :class:`~nmpc_gap.mpc.signing.SigningKey`) its signature must verify.
    """
    if verify_key is not None and certificate is None:
        raise ValueError("verify_key is given but no certificate to verify")
    if config is not None and not isinstance(config, MPCConfig):
        raise TypeError(f"config must be an MPCConfig, got {type(config).__name__}")
    if certificate is None:
        kwargs = dict(env_kwargs or {})
        dist = SceneDistribution(**{k: kwargs[k] for k in SCENE_FIELDS if k in kwargs})
        return PercentileMPC(config=config or MPCConfig(), scene_distribution=dist)
    cert = (certificate if isinstance(certificate, CalibrationCertificate)
            else CalibrationCertificate.from_json(certificate, verify_key=verify_key))
    if config is None:
        config = MPCConfig.from_dict(cert.config["mpc"])
    dist = distribution_from_dict(cert.config.get("scene_distribution", {}))
    mpc = PercentileMPC(config=config, scene_distribution=dist)
    mpc.attach(cert, verify_key=verify_key)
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
    verify_key: Any = None,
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
    verify_key : key file path or SigningKey, optional
        The certificate's signature must verify with it (:mod:`nmpc_gap.mpc.signing`).
    env_kwargs : mapping, optional
        Keyword arguments of ``gymnasium.make("nmpc_gap/UnicycleGrid-v0", ...)`` (e.g.
        ``n_others``, ``others_motion``, ``max_episode_steps``).
    mpc : PercentileMPC, optional
        Use this controller instead of building one from ``config`` / ``certificate``.
    max_steps : int, optional
        Per-episode step limit below the environment's (counted as truncation).
    progress : bool
        Show a progress bar (:func:`nmpc_gap.reporting.progress`).
    episodes : sequence of int, optional
        Run only these episode indices (each with its own seed from the ``n_episodes`` spawn),
        e.g. to re-run the failures of a large run.
    """
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 1:
        raise ValueError(f"n_episodes must be a positive integer, got {n_episodes!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if mpc is None:
        mpc = build_controller(config, certificate, env_kwargs, verify_key=verify_key)
    elif config is not None or certificate is not None:
        raise ValueError("pass either mpc or config/certificate, not both")
    env_kw = dict(env_kwargs or {})
    seeds = episode_seeds(int(seed), n_episodes)
    indices = list(range(n_episodes)) if episodes is None else [int(i) for i in episodes]
    bad = [i for i in indices if not 0 <= i < n_episodes]
    if bad:
        raise ValueError(f"episodes must be indices in [0, {n_episodes - 1}], got {bad[:5]}")

    env = make_env(mpc, **env_kw)
    results: list[EpisodeResult] = []
    try:
        bar = progress_bar(indices, desc="simulate", unit="ep", enabled=progress, leave=True)
        for i in bar:
            results.append(run_episode(mpc, env, seed=seeds[i], max_steps=max_steps, index=i))
            if progress:
                bar.set_postfix(success=f"{sum(r.success for r in results)}/{len(results)}",
                                collisions=sum(r.agent_collisions + r.obstacle_entries
                                               + r.workspace_exits for r in results),
                                refresh=False)
        bar.close()
    finally:
        env.close()
    return SimulationSummary(results=tuple(results), seed=int(seed), config=mpc.config,
                             env_kwargs=env_kw, **certificate_fields(mpc.certificate))
