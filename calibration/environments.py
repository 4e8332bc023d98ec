"""Per-environment work of a calibration run (Definition optimality_gap_RV made concrete).

For environment ``i`` of a :class:`~nmpc_gap.calibration.spec.RunSpec`:

1. draw a scene ``d`` with :meth:`nmpc_gap.arena.scene.SceneDistribution.sample` (the distribution
   ``env.reset`` uses);
2. pose the MPC problem (eq. NMPC-B) at the start pose (``states="start"``, the paper) or at a
   uniformly drawn step of a closed-loop episode of the controller in ``nmpc_gap/UnicycleGrid-v0``
   (``states="closed_loop"``, see :class:`~nmpc_gap.calibration.spec.ClosedLoopSettings`);
3. solve it with the controller itself, :meth:`nmpc_gap.arena.waypoint.PercentileMPC.solve` (i.e.
   :func:`nmpc_gap.percentile_minimize` with ``N_p`` samples), for every requested ``N_p``;
4. compute the reference optimum with :func:`nmpc_gap.calibration.reference_optimum` (shared by
   every ``N_p`` at start poses) and the gap ``J(s*) - min(J*_ref, J(s*)) >= 0``, all values
   measured with the same numpy augmented cost ``J`` the controller minimises.

The result is one JSON-able record per environment (:func:`compute_environment`). An environment
whose gap cannot be computed (an exception while drawing, solving or referencing it, a non-finite
cost) gives a record with ``ok = False`` and the ``reason``; an IPOPT failure alone is not an
environment failure (the other candidates still give a reference).
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from nmpc_gap.arena.scene import Scene
from nmpc_gap.arena.waypoint import PercentileMPC, WaypointProblem
from nmpc_gap.calibration.family_environments import family_record
from nmpc_gap.calibration.reference import ReferenceResult, dense_check, reference_optimum
from nmpc_gap.calibration.spec import (
    DENSE_STREAM,
    EPISODE_STREAM,
    PERCENTILE_STREAM,
    REFERENCE_STREAM,
    SCENE_STREAM,
    STEP_STREAM,
    RunSpec,
)

__all__ = ["compute_environment", "run_environments", "closed_loop_state", "episode_env"]

_ENVS: dict[Any, Any] = {}
_SOLVERS: dict[Any, PercentileMPC] = {}

_T = TypeVar("_T")


def episode_env(spec: RunSpec, driver: PercentileMPC) -> Any:
    """A per-process ``nmpc_gap/UnicycleGrid-v0`` for the run's scene distribution and episodes.

    Made by :func:`nmpc_gap.envs.simulation.make_env` once per process and settings (Gymnasium
    is imported then, not with this module).
    """
    key = (spec.scene_distribution, spec.closed_loop)
    env = _ENVS.get(key)
    if env is None:
        from nmpc_gap.envs.simulation import make_env

        env = make_env(driver, max_episode_steps=spec.closed_loop.max_steps,
                       others_motion=spec.closed_loop.others_motion)
        _ENVS[key] = env
    return env


def _solver(spec: RunSpec, n_samples: int) -> PercentileMPC:
    """The run's ``N_p = n_samples`` controller, made once per process and settings; every
    :meth:`~PercentileMPC.solve` gets its own generator, so sharing it changes nothing."""
    key = (spec.mpc, spec.scene_distribution, int(n_samples))
    mpc = _SOLVERS.get(key)
    if mpc is None:
        mpc = _SOLVERS[key] = spec.controller(n_samples)
    return mpc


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


def closed_loop_state(spec: RunSpec, index: int, scene: Scene, n_samples: int
                      ) -> dict[str, Any]:
    """The state of a uniformly drawn step of the ``N_p = n_samples`` controller's episode."""
    driver = spec.controller(n_samples, rng=spec.generator(index, EPISODE_STREAM, n_samples))
    env = episode_env(spec, driver)
    env_seed = int(spec.seed_sequence(index, EPISODE_STREAM).generate_state(1)[0])
    history = _acted_states(env, driver, env_seed, scene, spec.closed_loop.max_steps)
    u = float(spec.generator(index, STEP_STREAM).random())
    t = min(int(u * len(history)), len(history) - 1)
    obs, info = history[t]
    return {
        "state": np.asarray(obs["agent"], dtype=float),
        "others": np.asarray(obs["others"], dtype=float)[:, :2],
        "others_velocity": np.asarray(info.get("others_velocity",
                                               np.zeros((len(obs["others"]), 2))), dtype=float),
        "step": t,
        "episode_length": len(history),
    }


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _posed_states(spec: RunSpec, index: int, scene: Scene) -> list[dict[str, Any]]:
    """The state each ``N_p`` poses its problem at (shared at start poses)."""
    if spec.states == "start":
        base = {"state": np.asarray(scene.agent, dtype=float),
                "others": scene.other_positions, "others_velocity": None,
                "step": None, "episode_length": None}
        return [base] * len(spec.n_samples)
    return [closed_loop_state(spec, index, scene, n) for n in spec.n_samples]


def _shared_per_problem(spec: RunSpec, make: Callable[[int, tuple[int, ...]], _T]) -> list[_T]:
    """``make(k, stream_suffix)`` per ``N_p``; at start poses one value serves every ``N_p``."""
    if spec.states == "start":
        return [make(0, ())] * len(spec.n_samples)
    return [make(k, (n,)) for k, n in enumerate(spec.n_samples)]


def _references(spec: RunSpec, index: int, scene: Scene, posed: list[dict[str, Any]]
                ) -> tuple[list[WaypointProblem], list[ReferenceResult]]:
    """Each ``N_p``'s problem and its reference optimum."""

    def make(k: int, suffix: tuple[int, ...]) -> tuple[WaypointProblem, ReferenceResult]:
        p = posed[k]
        prob = WaypointProblem(scene, p["state"], p["others"], spec.mpc,
                               others_velocity=p["others_velocity"])
        ref = reference_optimum(prob, settings=spec.reference,
                                rng=spec.generator(index, REFERENCE_STREAM, *suffix))
        return prob, ref

    pairs = _shared_per_problem(spec, make)
    return [p for p, _ in pairs], [r for _, r in pairs]


def _gaps(spec: RunSpec, index: int, scene: Scene, posed: list[dict[str, Any]],
          problems: list[WaypointProblem], refs: list[ReferenceResult]) -> dict[str, list[Any]]:
    """Percentile solve, reference value and gap of every ``N_p`` (lists in ``N_p`` order)."""
    out: dict[str, list[Any]] = {key: [] for key in ("percentile_cost", "reference", "gap",
                                                     "source", "reference_x", "percentile_x")}
    for k, n in enumerate(spec.n_samples):
        p = posed[k]
        sol = _solver(spec, n).solve(p["state"], scene, p["others"],
                                     rng=spec.generator(index, PERCENTILE_STREAM, n),
                                     others_velocity=p["others_velocity"])
        x = np.asarray(sol.result.x)
        j_star = float(sol.cost)
        j_check = float(problems[k].cost(x[None])[0])
        if not (math.isfinite(j_star) and abs(j_check - j_star) <= 1e-9):
            raise ValueError(f"controller cost {j_star!r} for N_p={n} differs from the "
                             f"problem's J at its waypoint ({j_check!r})")
        ref = refs[k]
        ref_value = min(ref.search_value, j_star)
        if not math.isfinite(ref_value):
            raise ValueError(f"non-finite reference value {ref_value!r}")
        beat = j_star < ref.search_value
        out["percentile_cost"].append(j_star)
        out["reference"].append(ref_value)
        out["gap"].append(j_star - ref_value)
        out["source"].append("percentile" if beat else ref.source)
        out["reference_x"].append((x if beat else ref.x).astype(float).tolist())
        out["percentile_x"].append(np.asarray(sol.result.x, dtype=float).tolist())
    return out


def _dense(spec: RunSpec, index: int, problems: list[WaypointProblem],
           refs: list[ReferenceResult]) -> list[dict[str, Any]]:
    """The dense check of each ``N_p``'s reference."""

    def make(k: int, suffix: tuple[int, ...]) -> dict[str, Any]:
        dc = dense_check(problems[k], refs[k].search_value, n_points=spec.dense.n_points,
                         rng=spec.generator(index, DENSE_STREAM, *suffix))
        return {"n_points": dc.n_points, "best": _finite_or_none(dc.best_value),
                "beaten_by": dc.beaten_by}

    return _shared_per_problem(spec, make)


def _failure_reason(exc: Exception) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"[:500]


def compute_environment(spec: RunSpec, index: int) -> dict[str, Any]:
    """Gaps of environment ``index`` for every ``N_p`` of ``spec`` (a JSON-able record).

    Never raises for a problem with the environment itself: the record then has
    ``ok = False`` and the ``reason``. For a family other than the arena the fields are those
    of :func:`~nmpc_gap.calibration.family_environments.family_record`.
    """
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"index": int(index), "ok": False, "reason": None}
    try:
        if spec.family is not None:  # a family other than the arena (family_environments)
            rec.update(family_record(spec, index), ok=True)
            rec["seconds"] = time.perf_counter() - t0
            return rec
        scene = spec.scene_distribution.sample(spec.generator(index, SCENE_STREAM))
        posed = _posed_states(spec, index, scene)
        problems, refs = _references(spec, index, scene, posed)
        gaps = _gaps(spec, index, scene, posed, problems, refs)
        rec.update(
            ok=True,
            percentile_cost=gaps["percentile_cost"],
            reference=gaps["reference"],
            gap=gaps["gap"],
            search_value=[r.search_value for r in refs],
            best_sample=[r.best_sample_value for r in refs],
            source=gaps["source"],
            reference_x=gaps["reference_x"],
            percentile_x=gaps["percentile_x"],
            reference_in_obstacle=[bool(v) for v in scene.in_obstacle(
                np.asarray(gaps["reference_x"], dtype=float).reshape(-1, 2))],
            ipopt_status=[[q.status for q in r.refinements] for r in refs],
            ipopt_iterations=[[q.iterations for q in r.refinements] for r in refs],
            ipopt_values=[[_finite_or_none(v) for v in r.refined_values.tolist()]
                          for r in refs],
            n_evaluations=[r.n_evaluations for r in refs],
            step=[p["step"] for p in posed],
            episode_length=[p["episode_length"] for p in posed],
            state=[np.asarray(p["state"], dtype=float).tolist() for p in posed],
        )
        if spec.dense.checks(index):
            rec["dense"] = _dense(spec, index, problems, refs)
    except Exception as exc:  # noqa: BLE001 - recorded, never dropped
        rec.update(ok=False, reason=_failure_reason(exc))
    rec["seconds"] = time.perf_counter() - t0
    return rec


def run_environments(spec: RunSpec, indices: Sequence[int]) -> list[dict[str, Any]]:
    """The task a worker runs: :func:`compute_environment` for a batch of indices."""
    return [compute_environment(spec, int(i)) for i in indices]
