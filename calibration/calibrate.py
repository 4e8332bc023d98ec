"""Offline calibration of the percentile MPC's per-step optimality gap (paper Theorem 3, Sec. IV-C).

Definition (optimality_gap_RV) made concrete: for environment ``i = 0 .. R-1``

1. draw a scene ``d`` with :meth:`nmpc_gap.arena.scene.SceneDistribution.sample` (the distribution
   ``env.reset`` uses);
2. pose the MPC problem (eq. NMPC-B) at the start pose (``states="start"``, the paper) or at a
   uniformly drawn step of a closed-loop episode of the controller in ``nmpc_gap/UnicycleGrid-v0``
   (``states="closed_loop"``, the states the controller actually meets; see
   :class:`ClosedLoopSettings`);
3. solve it with the controller itself, :meth:`nmpc_gap.arena.waypoint.PercentileMPC.solve` (i.e.
   :func:`nmpc_gap.percentile_minimize` with ``N_p`` samples), for every requested ``N_p``;
4. compute the reference optimum with :func:`nmpc_gap.calibration.reference_optimum` (shared by
   every ``N_p`` of the run) and the gap ``J(s*) - min(J*_ref, J(s*)) >= 0``, all values measured
   with the same numpy augmented cost ``J`` the controller minimises.

By Theorem 3 the largest of the R gaps bounds a fresh step's gap with probability ``1 - epsilon``
at confidence ``1 - (1 - epsilon)^R`` (:meth:`nmpc_gap.RepeatedGapCertificate.from_gaps`). The
result is one :class:`nmpc_gap.mpc.certificate.CalibrationCertificate` per ``N_p``, whose
``config`` is exactly ``PercentileMPC(config=MPCConfig(n_samples=N_p, ...),
scene_distribution=...).configuration()``, so :meth:`PercentileMPC.from_certificate` accepts it.

Randomness: environment ``i`` of a run with root seed ``seed`` uses
``np.random.SeedSequence(seed, spawn_key=(i,))`` — the same as
``np.random.SeedSequence(seed).spawn(R)[i]`` — and separate child streams
(``spawn_key=(i, stream, ...)``) for the scene (0), the reference search (1), the closed-loop
episode (2), the percentile solve of each ``N_p`` (``(3, N_p)``), the dense check (4) and the
closed-loop step draw (5). Results therefore depend on ``(seed, i)`` only, never on workers,
batches or executors, and the ``N_p = 300`` gaps of a run with ``n_samples=[200, 300, 500]``
equal those of a run with ``n_samples=300``. Validation (:mod:`nmpc_gap.calibration.validate`)
uses ``spawn_key=(2**31, j, ...)``, disjoint from every calibration environment.

Failures: an environment whose gap cannot be computed (an exception while drawing, solving or
referencing it, a non-finite cost) is recorded as ``[index, reason]``; the certificate counts
them and :meth:`CalibrationCertificate.check_usable` refuses it. An IPOPT failure alone is not an
environment failure (the other candidates still give a reference); it is counted in the
certificate's ``reference`` figures.
"""

from __future__ import annotations

import math
import os
import time
import traceback
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from nmpc_gap import __version__
from nmpc_gap.arena.scene import SceneDistribution
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC, WaypointProblem
from nmpc_gap.calibration.checkpoint import Checkpoint, key_hash
from nmpc_gap.calibration.executors import make_batches, open_executor, resolve_workers, run_batches
from nmpc_gap.calibration.reference import ReferenceSettings, dense_check, reference_optimum
from nmpc_gap.certify._validation import check_positive_int, check_probability
from nmpc_gap.certify.binomial import clopper_pearson_upper
from nmpc_gap.certify.repeated import RepeatedGapCertificate
from nmpc_gap.mpc.certificate import CalibrationCertificate, config_hash

__all__ = [
    "STATES",
    "ClosedLoopSettings",
    "DenseCheckSettings",
    "RunSpec",
    "CalibrationRun",
    "calibrate",
    "run_calibration",
    "compute_environment",
    "run_environments",
    "DENSE_THRESHOLD",
    "VALIDATION_KEY",
]

STATES = ("start", "closed_loop")
DENSE_THRESHOLD = 1e-4
"""A dense search "beats" a reference when it is lower by more than this (0.1 mm)."""
DENSE_TARGET = 0.01
"""Target: fewer than 1 % of environments beaten by the dense check."""
VALIDATION_KEY = 2**31
"""First spawn-key word of validation environments (calibration uses indices < 2**31)."""

_IPOPT_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

# child streams of an environment's SeedSequence
_SCENE, _REFERENCE, _EPISODE, _PERCENTILE, _DENSE, _STEP = range(6)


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

    def __post_init__(self) -> None:
        check_positive_int("max_steps", self.max_steps)
        if self.others_motion not in ("random_walk", "static"):
            raise ValueError(f"others_motion must be 'random_walk' or 'static', got "
                             f"{self.others_motion!r}")


@dataclass(frozen=True)
class DenseCheckSettings:
    """Reference-quality check: a dense uniform search on a subsample of environments."""

    fraction: float = 0.1
    """Share of environments checked (evenly spaced indices, see :meth:`checks`; 0 = none,
    1 = all)."""

    n_points: int = 200_000
    """Uniform waypoints per checked environment."""

    def __post_init__(self) -> None:
        f = self.fraction
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0.0 <= f <= 1.0:
            raise ValueError(f"dense check fraction must be in [0, 1], got {f!r}")
        check_positive_int("n_points", self.n_points)

    def checks(self, index: int) -> bool:
        """Whether environment ``index`` is checked: evenly spaced, ``floor(R * fraction)`` of
        the first R (``fraction = 0.1``: indices 9, 19, 29, ...), independent of R."""
        f = self.fraction
        return math.floor((index + 1) * f + 1e-9) > math.floor(index * f + 1e-9)


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs to compute environment ``i`` (picklable, hashable)."""

    n_environments: int
    n_samples: tuple[int, ...]
    seed: int
    states: str
    mpc: MPCConfig
    scene_distribution: SceneDistribution
    reference: ReferenceSettings
    dense: DenseCheckSettings
    closed_loop: ClosedLoopSettings
    kind: str = "calibration"

    def __post_init__(self) -> None:
        if self.kind not in ("calibration", "validation"):
            raise ValueError(f"kind must be 'calibration' or 'validation', got {self.kind!r}")
        if self.states not in STATES:
            raise ValueError(f"states must be one of {STATES}, got {self.states!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        check_positive_int("n_environments", self.n_environments)
        if self.n_environments >= VALIDATION_KEY:
            raise ValueError(f"n_environments must be < 2**31, got {self.n_environments}")

    @property
    def root_key(self) -> tuple[int, ...]:
        return (VALIDATION_KEY,) if self.kind == "validation" else ()

    def seed_sequence(self, index: int, *stream: int) -> np.random.SeedSequence:
        """``SeedSequence(seed, spawn_key=(root..., index, *stream))``."""
        return np.random.SeedSequence(self.seed, spawn_key=(*self.root_key, index, *stream))

    def generator(self, index: int, *stream: int) -> np.random.Generator:
        return np.random.default_rng(self.seed_sequence(index, *stream))

    def mpc_config(self, n_samples: int) -> MPCConfig:
        return replace(self.mpc, n_samples=int(n_samples))

    def controller_configuration(self, n_samples: int) -> dict[str, Any]:
        """What the certificate for ``N_p`` records (``PercentileMPC.configuration()``)."""
        return PercentileMPC(config=self.mpc_config(n_samples),
                             scene_distribution=self.scene_distribution).configuration()

    def key(self) -> dict[str, Any]:
        """The run's configuration, as the checkpoint header records it."""
        mpc = self.mpc.to_dict()
        mpc.pop("n_samples")
        return {
            "kind": self.kind,
            "n_environments": self.n_environments,
            "n_samples": list(self.n_samples),
            "seed": self.seed,
            "states": self.states,
            "mpc": mpc,
            "scene_distribution": self.scene_distribution.to_dict(),
            "reference": self.reference.to_dict(),
            "dense_check": asdict(self.dense),
            "closed_loop": asdict(self.closed_loop) if self.states == "closed_loop" else None,
            "package_version": __version__,
        }


# --------------------------------------------------------------------------- one environment
_ENVS: dict[Any, Any] = {}


def _environment(spec: RunSpec) -> Any:
    """A per-process ``nmpc_gap/UnicycleGrid-v0`` matching the run's scene distribution."""
    key = (spec.scene_distribution, spec.closed_loop)
    env = _ENVS.get(key)
    if env is None:
        import gymnasium as gym

        import nmpc_gap.envs  # noqa: F401 - registers the environment

        d = spec.scene_distribution
        env = gym.make("nmpc_gap/UnicycleGrid-v0", max_episode_steps=spec.closed_loop.max_steps,
                       n_obstacles=d.n_obstacles, n_goals=d.n_goals, n_others=d.n_others,
                       grid_shape=tuple(d.grid_shape), max_tries=d.max_tries,
                       min_separation=d.min_separation,
                       others_motion=spec.closed_loop.others_motion)
        _ENVS[key] = env
    return env


def _closed_loop_state(spec: RunSpec, index: int, scene: Any, n_samples: int) -> dict[str, Any]:
    env = _environment(spec)
    env_seed = int(spec.seed_sequence(index, _EPISODE).generate_state(1)[0])
    driver = PercentileMPC(config=spec.mpc_config(n_samples),
                           scene_distribution=spec.scene_distribution,
                           rng=spec.generator(index, _EPISODE, n_samples))
    obs, info = env.reset(seed=env_seed, options={"scene": scene})
    history = [(obs, info)]
    for _ in range(spec.closed_loop.max_steps):
        obs, _, terminated, truncated, info = env.step(driver.act(obs, info))
        if terminated or truncated:
            break
        history.append((obs, info))
    u = float(spec.generator(index, _STEP).random())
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


def _fl(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def compute_environment(spec: RunSpec, index: int) -> dict[str, Any]:
    """Gaps of environment ``index`` for every ``N_p`` of ``spec`` (a JSON-able record).

    Never raises for a problem with the environment itself: the record then has
    ``ok = False`` and the ``reason``.
    """
    t0 = time.perf_counter()
    n_np = len(spec.n_samples)
    rec: dict[str, Any] = {"index": int(index), "ok": False, "reason": None}
    try:
        scene = spec.scene_distribution.sample(spec.generator(index, _SCENE))
        if spec.states == "start":
            base = {"state": np.asarray(scene.agent, dtype=float),
                    "others": scene.other_positions, "others_velocity": None,
                    "step": None, "episode_length": None}
            posed = [base] * n_np
        else:
            posed = [_closed_loop_state(spec, index, scene, n) for n in spec.n_samples]
        shared = spec.states == "start"
        problems: list[WaypointProblem] = []
        refs = []
        for k in range(n_np):
            if shared and k > 0:
                problems.append(problems[0])
                refs.append(refs[0])
                continue
            p = posed[k]
            prob = WaypointProblem(scene, p["state"], p["others"], spec.mpc,
                                   others_velocity=p["others_velocity"])
            problems.append(prob)
            stream = (_REFERENCE,) if shared else (_REFERENCE, spec.n_samples[k])
            refs.append(reference_optimum(prob, settings=spec.reference,
                                          rng=spec.generator(index, *stream)))
        costs, gaps, references, sources, ref_x, pct_x = [], [], [], [], [], []
        for k, n in enumerate(spec.n_samples):
            p = posed[k]
            mpc = PercentileMPC(config=spec.mpc_config(n),
                                scene_distribution=spec.scene_distribution)
            sol = mpc.solve(p["state"], scene, p["others"],
                            rng=spec.generator(index, _PERCENTILE, n),
                            others_velocity=p["others_velocity"])
            j_star = float(sol.cost)
            j_check = float(problems[k].cost(np.asarray(sol.result.x)[None])[0])
            if not (math.isfinite(j_star) and abs(j_check - j_star) <= 1e-9):
                raise ValueError(f"controller cost {j_star!r} for N_p={n} differs from the "
                                 f"problem's J at its waypoint ({j_check!r})")
            ref = refs[k]
            ref_value = min(ref.search_value, j_star)
            if not math.isfinite(ref_value):
                raise ValueError(f"non-finite reference value {ref_value!r}")
            costs.append(j_star)
            references.append(ref_value)
            gaps.append(j_star - ref_value)
            sources.append("percentile" if j_star < ref.search_value else ref.source)
            ref_x.append((np.asarray(sol.result.x) if j_star < ref.search_value else ref.x)
                         .astype(float).tolist())
            pct_x.append(np.asarray(sol.result.x, dtype=float).tolist())
        rec.update(
            ok=True,
            percentile_cost=costs,
            reference=references,
            gap=gaps,
            search_value=[r.search_value for r in refs],
            best_sample=[r.best_sample_value for r in refs],
            source=sources,
            reference_x=ref_x,
            percentile_x=pct_x,
            reference_in_obstacle=[bool(scene.in_obstacle(np.asarray(x)[None])[0])
                                   for x in ref_x],
            ipopt_status=[[q.status for q in r.refinements] for r in refs],
            ipopt_iterations=[[q.iterations for q in r.refinements] for r in refs],
            ipopt_values=[[_fl(v) for v in r.refined_values.tolist()] for r in refs],
            n_evaluations=[r.n_evaluations for r in refs],
            step=[p["step"] for p in posed],
            episode_length=[p["episode_length"] for p in posed],
            state=[np.asarray(p["state"], dtype=float).tolist() for p in posed],
        )
        if spec.dense.checks(index):
            dense = []
            for k in range(n_np):
                if shared and k > 0:
                    dense.append(dense[0])
                    continue
                stream = (_DENSE,) if shared else (_DENSE, spec.n_samples[k])
                dc = dense_check(problems[k], refs[k].search_value,
                                 n_points=spec.dense.n_points,
                                 rng=spec.generator(index, *stream))
                dense.append({"n_points": dc.n_points, "best": _fl(dc.best_value),
                              "beaten_by": dc.beaten_by})
            rec["dense"] = dense
    except Exception as exc:  # noqa: BLE001 - recorded, never dropped
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
        rec.update(ok=False, reason=f"{type(exc).__name__}: {exc}{where}"[:500])
    rec["seconds"] = time.perf_counter() - t0
    return rec


def run_environments(spec: RunSpec, indices: Sequence[int]) -> list[dict[str, Any]]:
    """The task a worker runs: :func:`compute_environment` for a batch of indices."""
    return [compute_environment(spec, int(i)) for i in indices]


# --------------------------------------------------------------------------- aggregation
def _quantiles(g: np.ndarray) -> dict[str, Any]:
    if g.size == 0:
        return {"n": 0}
    q = np.quantile(g, [0.5, 0.9, 0.99])
    return {
        "n": int(g.size),
        "mean": float(g.mean()),
        "median": float(q[0]),
        "q90": float(q[1]),
        "q99": float(q[2]),
        "max": float(g.max()),
        "n_zero": int(np.sum(g == 0.0)),
    }


def reference_figures(records: Sequence[dict[str, Any]], k: int,
                      spec: RunSpec) -> dict[str, Any]:
    """Reference-quality figures for the ``k``-th ``N_p`` of a run (into ``certificate.reference``).

    ``improved``: how often and by how much the whole search beat the best of the
    ``n_samples`` uniform samples (the paper's starting point); ``ipopt``: refinement statuses,
    iterations, how many non-converged runs still ended within 0.1 mm of the reference (IPOPT
    cycles across the kinks of the piecewise-bilinear ``S`` until ``max_iter``), and how often
    IPOPT's best point beat the best sample; ``percentile_beat_search``:
    environments where the percentile solution itself was lower than the search (the reference
    then is the percentile solution, gap 0); ``dense_check``: the fraction of checked
    environments in which a dense uniform search beat the reference by more than 0.1 mm (target
    below 1 %), with its Clopper-Pearson 95 % upper limit.
    """
    ok = [r for r in records if r.get("ok")]
    sv = np.array([r["search_value"][k] for r in ok])
    bs = np.array([r["best_sample"][k] for r in ok])
    imp = bs - sv if ok else np.empty(0)
    statuses: dict[str, int] = {}
    iters: list[int] = []
    ipopt_beat = 0
    failed_at_reference = 0
    for r in ok:
        for st, v in zip(r["ipopt_status"][k], r["ipopt_values"][k], strict=True):
            key = st if not st.startswith("exception") else "exception"
            statuses[key] = statuses.get(key, 0) + 1
            if key not in _IPOPT_SUCCESS and v is not None and \
                    v <= r["search_value"][k] + DENSE_THRESHOLD:
                failed_at_reference += 1
        iters.extend(r["ipopt_iterations"][k])
        vals = [v for v in r["ipopt_values"][k] if v is not None]
        if vals and min(vals) < r["best_sample"][k] - 1e-12:
            ipopt_beat += 1
    n_skipped = sum(1 for r in ok if not r["ipopt_status"][k] and r["search_value"][k] == 0.0)
    n_solves = sum(statuses.values())
    n_fail = n_solves - statuses.get("Solve_Succeeded", 0) - \
        statuses.get("Solved_To_Acceptable_Level", 0)
    pct = np.array([r["percentile_cost"][k] for r in ok])
    beat = pct < sv
    sources: dict[str, int] = {}
    for r in ok:
        sources[r["source"][k]] = sources.get(r["source"][k], 0) + 1
    dense = [(r["index"], r["dense"][k]) for r in ok if r.get("dense")]
    beaten = [(i, d["beaten_by"]) for i, d in dense if d["beaten_by"] > DENSE_THRESHOLD]
    n_checked = len(dense)
    upper = None
    if n_checked:
        upper = clopper_pearson_upper(len(beaten), n_checked, 0.95)
    return {
        "settings": spec.reference.to_dict(),
        "closed_loop": asdict(spec.closed_loop) if spec.states == "closed_loop" else None,
        "method": "best of n_samples uniform samples and a polar grid of rim_points on the "
                  "outer rim; IPOPT from the top_k distinct candidates; exact-J local search "
                  "from the best local_candidates distinct points; value = min of the numpy J "
                  "over every point and the percentile solution",
        "n_environments": len(ok),
        "improved_fraction": float(np.mean(imp > 1e-12)) if ok else 0.0,
        "improved_by_more_than_0.1mm_fraction": float(np.mean(imp > DENSE_THRESHOLD))
        if ok else 0.0,
        "improvement_mean": float(imp.mean()) if ok else 0.0,
        "improvement_max": float(imp.max()) if ok else 0.0,
        "source_counts": dict(sorted(sources.items())),
        "ipopt": {
            "solves": n_solves,
            "environments_skipped_at_zero_cost": n_skipped,
            "failures": n_fail,
            "exceptions": statuses.get("exception", 0),
            "failures_ending_within_0.1mm_of_reference": failed_at_reference,
            "statuses": dict(sorted(statuses.items())),
            "iterations_mean": float(np.mean(iters)) if iters else 0.0,
            "iterations_max": int(max(iters)) if iters else 0,
            "beat_best_sample_fraction": ipopt_beat / len(ok) if ok else 0.0,
        },
        "percentile_beat_search": {
            "count": int(beat.sum()),
            "max_amount": float(np.max(sv[beat] - pct[beat])) if beat.any() else 0.0,
        },
        "dense_check": {
            "n_checked": n_checked,
            "fraction": spec.dense.fraction,
            "n_points": spec.dense.n_points,
            "threshold": DENSE_THRESHOLD,
            "beaten_count": len(beaten),
            "beaten_fraction": len(beaten) / n_checked if n_checked else None,
            "beaten_fraction_upper95": upper,
            "max_beaten_by": max((d["beaten_by"] for _, d in dense), default=0.0),
            "beaten_indices": [int(i) for i, _ in beaten],
            "target_fraction": DENSE_TARGET,
        },
    }


@dataclass(frozen=True, eq=False)
class CalibrationRun:
    """Everything a calibration run produced.

    Attributes
    ----------
    spec : RunSpec
    records : tuple of dict
        One JSON-able record per environment, ordered by index (see :func:`compute_environment`).
    certificates : dict
        ``N_p -> CalibrationCertificate``.
    epsilon : float
    timing : dict
    """

    spec: RunSpec
    records: tuple[dict[str, Any], ...]
    certificates: dict[int, CalibrationCertificate]
    epsilon: float
    timing: dict[str, Any] = field(default_factory=dict)

    @property
    def certificate(self) -> CalibrationCertificate:
        """The certificate when the run had a single ``N_p``."""
        if len(self.certificates) != 1:
            raise ValueError(f"the run has {len(self.certificates)} certificates (N_p = "
                             f"{sorted(self.certificates)}); use .certificates[N_p]")
        return next(iter(self.certificates.values()))

    def gaps(self) -> np.ndarray:
        """``(len(n_samples), R)`` gaps, NaN where an environment failed."""
        out = np.full((len(self.spec.n_samples), len(self.records)), np.nan)
        for j, r in enumerate(self.records):
            if r.get("ok"):
                out[:, j] = r["gap"]
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """Per-environment arrays (no object dtype, loadable with ``allow_pickle=False``)."""
        n = len(self.records)
        m = len(self.spec.n_samples)
        pct = np.full((m, n), np.nan)
        ref = np.full((m, n), np.nan)
        best = np.full((m, n), np.nan)
        for j, r in enumerate(self.records):
            if r.get("ok"):
                pct[:, j] = r["percentile_cost"]
                ref[:, j] = r["reference"]
                best[:, j] = r["best_sample"]
        return {
            "n_samples": np.array(self.spec.n_samples, dtype=np.int64),
            "index": np.array([r["index"] for r in self.records], dtype=np.int64),
            "gaps": self.gaps(),
            "percentile_cost": pct,
            "reference": ref,
            "best_sample": best,
            "failed": np.array([not r.get("ok") for r in self.records]),
            "bound": np.array([self.certificates[n].bound for n in self.spec.n_samples]),
            "config_hash": np.array([self.certificates[n].config_hash
                                     for n in self.spec.n_samples]),
            "seed": np.array(self.spec.seed, dtype=np.int64),
            "epsilon": np.array(self.epsilon),
            "states": np.array(self.spec.states),
        }

    def save(self, out_dir: str | os.PathLike[str], *, plot: bool = True) -> dict[str, Path]:
        """Write ``certificate_np{N_p}.json`` per N_p, ``gaps.npz`` and ``calibration_gaps.png``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths: dict[str, Path] = {}
        for n, cert in self.certificates.items():
            p = out / f"certificate_np{n}.json"
            cert.to_json(p)
            paths[f"certificate_np{n}"] = p
        p = out / "gaps.npz"
        tmp = out / "gaps.tmp.npz"
        np.savez(tmp, **self.arrays())
        os.replace(tmp, p)
        paths["gaps"] = p
        if plot:
            from nmpc_gap.calibration.plots import plot_calibration

            fig = plot_calibration(self)
            p = out / "calibration_gaps.png"
            fig.savefig(p, dpi=120)
            paths["plot"] = p
        return paths


def _certificates(spec: RunSpec, records: Sequence[dict[str, Any]], epsilon: float,
                  timing: dict[str, Any]) -> dict[int, CalibrationCertificate]:
    failed = [[int(r["index"]), str(r["reason"])] for r in records if not r.get("ok")]
    ok = [r for r in records if r.get("ok")]
    out = {}
    for k, n in enumerate(spec.n_samples):
        config = spec.controller_configuration(n)
        gaps = np.array([r["gap"][k] for r in ok])
        if gaps.size:
            rep = RepeatedGapCertificate.from_gaps(gaps, epsilon)
            bound, confidence, n_env = rep.bound, rep.confidence, rep.n_problems
        else:
            bound, confidence, n_env = 0.0, 0.0, 0
        summary = _quantiles(gaps)
        summary["n_failed"] = len(failed)
        # a consistency count: the controller scores waypoints inside obstacles as infeasible,
        # so a finite reference there would mean the reference and the controller disagree
        summary["reference_in_obstacle"] = int(sum(r["reference_in_obstacle"][k] for r in ok))
        if spec.states == "closed_loop":
            steps = np.array([r["step"][k] for r in ok])
            lengths = np.array([r["episode_length"][k] for r in ok])
            summary["closed_loop"] = {
                "mean_step": float(steps.mean()) if ok else 0.0,
                "mean_episode_length": float(lengths.mean()) if ok else 0.0,
            }
        out[n] = CalibrationCertificate(
            bound=float(bound),
            epsilon=float(epsilon),
            confidence=float(confidence),
            n_environments=int(n_env),
            n_samples=int(n),
            config_hash=config_hash(config),
            config=config,
            rank=1,
            states=spec.states,
            seed=spec.seed,
            package_version=__version__,
            failures=len(failed),
            failed=failed,
            gap_summary=summary,
            reference=reference_figures(records, k, spec),
            fairness=None,
            timing=dict(timing),
        )
    return out


# --------------------------------------------------------------------------- driver
def _n_samples_tuple(n_samples: int | Sequence[int]) -> tuple[int, ...]:
    if isinstance(n_samples, (int, np.integer)) and not isinstance(n_samples, bool):
        vals = (int(n_samples),)
    else:
        try:
            vals = tuple(n_samples)  # type: ignore[arg-type]
        except TypeError:
            raise TypeError(f"n_samples must be an integer or a sequence of integers, got "
                            f"{n_samples!r}") from None
        if not vals:
            raise ValueError("n_samples must not be empty")
    out = tuple(check_positive_int("n_samples", v) for v in vals)
    if len(set(out)) != len(out):
        raise ValueError(f"n_samples must not repeat a value, got {list(out)}")
    return out


def _default_batch_size(n_todo: int, n_workers: int) -> int:
    # ~16 batches per worker for load balance (the last batch of a worker is the wait of the
    # other), 8..256 environments each
    return int(min(256, max(8, math.ceil(n_todo / max(1, 16 * n_workers)))))


def execute(
    spec: RunSpec,
    *,
    workers: int | None = None,
    executor: Executor | None = None,
    scheduler: str | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
    resume: bool = True,
    progress: bool = True,
    batch_size: int | None = None,
    desc: str = "calibrate",
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Compute (or resume) every environment of ``spec``; return ``(records, timing)``."""
    t0 = time.perf_counter()
    ckpt = None
    done: dict[int, dict[str, Any]] = {}
    if checkpoint is not None:
        path = Path(checkpoint)
        if not resume and path.exists():
            path.unlink()
        ckpt = Checkpoint(path, spec.key(), spec.n_environments)
        done = dict(ckpt.records)
    todo = [i for i in range(spec.n_environments) if i not in done]
    n_workers = resolve_workers(workers) if executor is None and scheduler is None else 0
    bs = batch_size if batch_size is not None else _default_batch_size(len(todo),
                                                                       max(n_workers, 2))
    check_positive_int("batch_size", bs)
    batches = make_batches(todo, bs)
    results = dict(done)

    from tqdm.auto import tqdm

    n_failed = sum(not r.get("ok") for r in done.values())
    bar: Any = None

    def on_result(records: list[dict[str, Any]]) -> None:
        nonlocal n_failed
        if ckpt is not None:
            ckpt.append(records)
        for r in records:
            results[int(r["index"])] = r
            n_failed += not r.get("ok")
        bar.update(len(records))
        if n_failed:
            bar.set_postfix(failed=n_failed)

    def progress_bar() -> Any:
        return tqdm(total=spec.n_environments, initial=len(done), desc=desc, unit="env",
                    disable=not progress, dynamic_ncols=True, leave=True)

    description = "nothing to compute (all environments resumed)"
    if batches:
        # the executor first: a forked pool must not inherit the progress bar's thread
        with open_executor(workers, executor, scheduler) as (ex, description):
            bar = progress_bar()
            try:
                run_batches(run_environments, (spec,), batches, ex, on_result,
                            max_pending=4 * n_workers if n_workers > 1 else None)
            finally:
                bar.close()
    records = [results[i] for i in range(spec.n_environments)]
    wall = time.perf_counter() - t0
    computed = [results[i]["seconds"] for i in todo]
    timing = {
        "wall_seconds": wall,
        "executor": description,
        "batch_size": bs,
        "n_batches": len(batches),
        "environments_computed": len(todo),
        "environments_resumed": len(done),
        "seconds_per_environment": float(np.mean(computed)) if computed else None,
        "cpu_seconds_total": float(np.sum(computed)) if computed else 0.0,
        "run_key_hash": key_hash(spec.key()),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
    }
    return records, timing


def make_spec(
    n_environments: int,
    n_samples: int | Sequence[int],
    *,
    seed: int,
    states: str,
    config: MPCConfig | None,
    scene_distribution: SceneDistribution | None,
    reference: ReferenceSettings | None,
    dense_check: float | DenseCheckSettings,
    closed_loop: ClosedLoopSettings | None,
    kind: str = "calibration",
) -> RunSpec:
    """Validate the user-facing arguments into a :class:`RunSpec`."""
    if config is not None and not isinstance(config, MPCConfig):
        raise TypeError(f"config must be an MPCConfig, got {type(config).__name__}")
    if scene_distribution is not None and not isinstance(scene_distribution, SceneDistribution):
        raise TypeError(f"scene_distribution must be a SceneDistribution, got "
                        f"{type(scene_distribution).__name__}")
    dense = dense_check if isinstance(dense_check, DenseCheckSettings) else \
        DenseCheckSettings(fraction=dense_check)
    nps = _n_samples_tuple(n_samples)
    return RunSpec(
        n_environments=check_positive_int("n_environments", n_environments),
        n_samples=nps,
        seed=seed,
        states=states,
        mpc=config if config is not None else MPCConfig(),
        scene_distribution=scene_distribution or SceneDistribution(),
        reference=reference or ReferenceSettings(),
        dense=dense,
        closed_loop=closed_loop or ClosedLoopSettings(),
        kind=kind,
    )


def run_calibration(
    n_environments: int = 459,
    n_samples: int | Sequence[int] = 300,
    epsilon: float = 0.01,
    *,
    seed: int = 0,
    states: str = "start",
    workers: int | None = None,
    executor: Executor | None = None,
    scheduler: str | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
    resume: bool = True,
    progress: bool = True,
    config: MPCConfig | None = None,
    scene_distribution: SceneDistribution | None = None,
    reference: ReferenceSettings | None = None,
    dense_check: float | DenseCheckSettings = 0.1,
    closed_loop: ClosedLoopSettings | None = None,
    batch_size: int | None = None,
) -> CalibrationRun:
    """:func:`calibrate`, returning the whole :class:`CalibrationRun` (records, certificates)."""
    eps = check_probability("epsilon", epsilon)
    spec = make_spec(n_environments, n_samples, seed=seed, states=states, config=config,
                     scene_distribution=scene_distribution, reference=reference,
                     dense_check=dense_check, closed_loop=closed_loop)
    records, timing = execute(spec, workers=workers, executor=executor, scheduler=scheduler,
                              checkpoint=checkpoint, resume=resume, progress=progress,
                              batch_size=batch_size)
    certs = _certificates(spec, records, eps, timing)
    return CalibrationRun(spec=spec, records=tuple(records), certificates=certs, epsilon=eps,
                          timing=timing)


def calibrate(
    n_environments: int = 459,
    n_samples: int | Sequence[int] = 300,
    epsilon: float = 0.01,
    *,
    seed: int = 0,
    states: str = "start",
    workers: int | None = None,
    executor: Executor | None = None,
    checkpoint: str | os.PathLike[str] | None = None,
    progress: bool = True,
    scheduler: str | None = None,
    resume: bool = True,
    config: MPCConfig | None = None,
    scene_distribution: SceneDistribution | None = None,
    reference: ReferenceSettings | None = None,
    dense_check: float | DenseCheckSettings = 0.1,
    closed_loop: ClosedLoopSettings | None = None,
    batch_size: int | None = None,
) -> CalibrationCertificate | dict[int, CalibrationCertificate]:
    """Certify the percentile MPC's per-step optimality gap over R environments (Theorem 3).

    Parameters
    ----------
    n_environments : int
        R (paper: 459, which gives confidence 0.99 at epsilon 0.01).
    n_samples : int or sequence of int
        N_p of the controller; several values share environments and references.
    epsilon : float
        The certified gap holds with probability ``1 - epsilon``.
    seed : int
        Root seed; environment ``i`` uses ``SeedSequence(seed).spawn(R)[i]`` (module docstring).
    states : {"start", "closed_loop"}
        Pose problems at the start pose (paper) or at a uniformly drawn closed-loop step.
    workers : int, optional
        Process-pool size (``None``/1: in-process, -1: every CPU).
    executor : concurrent.futures.Executor, optional
        Any executor, e.g. ``dask.distributed.Client(...).get_executor()``.
    checkpoint : path, optional
        JSON-lines checkpoint; an existing compatible one is resumed (unless ``resume=False``),
        an incompatible or corrupted one is refused (:class:`CheckpointError`).
    progress : bool
        Show a tqdm progress bar.
    scheduler : str, optional
        Address of a Dask scheduler (alternative to ``executor``).
    config : MPCConfig, optional
        Controller settings other than N_p (paper defaults).
    scene_distribution : SceneDistribution, optional
        Environment distribution (paper defaults).
    reference : ReferenceSettings, optional
        How the reference optimum is searched.
    dense_check : float or DenseCheckSettings
        Share of environments whose reference is checked by a 200 000-point dense search.
    closed_loop : ClosedLoopSettings, optional
        Episode settings for ``states="closed_loop"``.
    batch_size : int, optional
        Environments per submitted task (default: ~8 batches per worker, 8..256 each).

    Returns
    -------
    CalibrationCertificate, or dict N_p -> CalibrationCertificate when ``n_samples`` is a
    sequence.

    Examples
    --------
    >>> from nmpc_gap.calibration import calibrate
    >>> cert = calibrate(12, 300, progress=False)          # doctest: +SKIP
    >>> cert.bound, cert.confidence                        # doctest: +SKIP
    """
    run = run_calibration(
        n_environments, n_samples, epsilon, seed=seed, states=states, workers=workers,
        executor=executor, scheduler=scheduler, checkpoint=checkpoint, resume=resume,
        progress=progress, config=config, scene_distribution=scene_distribution,
        reference=reference, dense_check=dense_check, closed_loop=closed_loop,
        batch_size=batch_size,
    )
    if isinstance(n_samples, (int, np.integer)) and not isinstance(n_samples, bool):
        return run.certificate
    return run.certificates
