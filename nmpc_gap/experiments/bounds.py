"""Side by side: coverage and tightness of every gap bound (``nmpc-gap reproduce bounds``).

Per-instance bounds on the percentile solution's gap ``J(s*_{N_p}) - J*``, each on the *same*
percentile solutions (``N_p = 300``; trials vectorised with
:func:`nmpc_gap.percentile_minimize_batch`), on the six benchmark functions of
:mod:`nmpc_gap.experiments.functions` and the 10-node TSP instance of
:mod:`nmpc_gap.experiments.tsp`:

========================== ================================================ ===========  =======
bound                      what                                             extra evals  nominal
========================== ================================================ ===========  =======
``thm2_best``              Theorem 2, best 10 % of ``I_1`` as ``D`` (paper)  ``N_v``      0.951
``thm2_random``            Theorem 2, random 10 % subset                     ``N_v``      0.951
``thm2_all``               Theorem 2, ``D = I_1``                            ``N_v``      0.951
``evt_smooth``             EVT interval, ``alpha = dim/2``, pooled           ``N_v``      0.95*
``evt_conservative``       EVT interval, ``alpha = dim``, pooled             ``N_v``      0.95*
``evt_conservative_i1``    EVT interval, ``alpha = dim``, ``I_1`` only       0            0.95*
========================== ================================================ ===========  =======

(* asymptotic; see :mod:`nmpc_gap.certify.extreme_value`.) Theorem 2 uses ``epsilon = 0.01`` and
``N_v = 300`` (``1 - 0.99**300 = 0.951``); the pooled EVT bounds use the same budget, ``N_p +
N_v = 600`` evaluations, with ``k = 10`` and ``delta = 0.05``. For each bound: coverage = the
fraction of trials with bound >= true gap (Clopper-Pearson 95 % interval) and tightness = the
median over trials of bound / true gap. For the Theorem 2 rows the fairness diagnostic of
:mod:`nmpc_gap.certify.fairness` is run on held-out samples as well (median ``p_hat``, share of
trials it warns on, coverage with and without a warning), with the very subset ``D`` of each
trial's bound (``GapBatch.subsets``).
A bound counts as *valid* when its coverage is not significantly below nominal (the 95 %
Clopper-Pearson interval reaches the nominal level) and as *tight* when the median ratio is
below ``tightness_target`` (3x).

Repeated problems (Theorem 3, Definition optimality_gap_RV): a pool of percentile gaps per
problem is the gap law; each trial draws ``R`` gaps from it and computes the max bound
(Theorem 3), the Wilks order-statistic bound and the Hoeffding / empirical-Bernstein mean-gap
bounds (:mod:`nmpc_gap.certify.mean_gap`, with ``B`` an analytic bound on any gap).

NMPC row: a pool of percentile-MPC gaps from :func:`nmpc_gap.calibration.bounds_data` (see
:func:`nmpc_calibration_data`).

The settings, bounds and problems are in :mod:`nmpc_gap.experiments.bounds_setup`, the write-up
in :mod:`nmpc_gap.experiments.bounds_report`.
"""

from __future__ import annotations

import pathlib
from collections.abc import Iterable
from dataclasses import asdict
from typing import Any

import numpy as np

from nmpc_gap import reporting
from nmpc_gap.certify import sample_size
from nmpc_gap.certify.binomial import clopper_pearson
from nmpc_gap.certify.extreme_value import evt_bound_gap_batch, tail_index
from nmpc_gap.certify.fairness import estimate_p_batch
from nmpc_gap.certify.gap import bound_gap_batch
from nmpc_gap.certify.mean_gap import mean_gap_bound
from nmpc_gap.certify.percentile import percentile_minimize_batch
from nmpc_gap.experiments import report
from nmpc_gap.experiments.bounds_report import figure, markdown
from nmpc_gap.experiments.bounds_setup import (
    BOUNDS,
    BoundsConfig,
    BoundSpec,
    Problem,
    benchmark_problems,
    nominal,
    tsp_problem,
)

__all__ = [
    "BoundsConfig",
    "BOUNDS",
    "Problem",
    "benchmark_problems",
    "gap_pool",
    "nmpc_calibration_data",
    "run",
    "run_problem",
    "run_repeated",
    "tsp_problem",
    "wilks_rank",
]

TARGET = "bounds"


def nmpc_calibration_data(*, quick: bool, seed: int) -> tuple[dict[str, Any], str]:
    """The NMPC row's data and note, from :func:`nmpc_gap.calibration.bounds_data`.

    ``"gaps"``: 1-D array of true gaps ``J(w*) - J*`` of percentile MPC steps on i.i.d. sampled
    scenes (Definition optimality_gap_RV), >= ``2 R`` of them; ``"gap_range"``: a bound ``B`` on
    any gap (the infeasibility penalty); ``"label"``, ``"note"``: text for the table.
    """
    from nmpc_gap.calibration import bounds_data

    data = bounds_data(quick=quick, seed=seed)
    return data, data["note"]


# --------------------------------------------------------------------------- per-instance bounds


def _chunks(total: int, size: int) -> Iterable[int]:
    done = 0
    while done < total:
        t = min(size, total - done)
        yield t
        done += t


def _chunk_bounds(problem: Problem, batch: Any, fresh: np.ndarray, config: BoundsConfig,
                  g_bound: list[np.random.Generator], g_fair: np.random.Generator,
                  out: dict[str, dict[str, list[np.ndarray]]]) -> None:
    """Every bound of :data:`BOUNDS` (and the fairness estimate of the Theorem 2 rows) on one
    chunk of trials, appended to ``out["bounds"]``, ``out["p_hat"]``, ``out["p_ok"]``."""
    for spec, g in zip(BOUNDS, g_bound, strict=True):
        if spec.kind == "thm2":
            gb = bound_gap_batch(problem.cost, problem.space, batch, config.n_verify,
                                 subset=config.subset, subset_rule=spec.rule,
                                 epsilon=config.epsilon, rng=g)
            out["bounds"][spec.key].append(gb.bounds)
            fb = estimate_p_batch(problem.cost, problem.space, batch, problem.minimum,
                                  config.fairness_samples, subset=config.subset,
                                  subset_rule=spec.rule, confidence=config.fairness_confidence,
                                  rng=g_fair, subsets=gb.subsets)
            out["p_hat"][spec.key].append(fb.p_hat)
            out["p_ok"][spec.key].append(fb.supports(config.epsilon))
        else:
            alpha = tail_index(problem.space.dim, spec.tail)
            fc = fresh if spec.pooled else fresh[:, :0]
            out["bounds"][spec.key].append(evt_bound_gap_batch(
                problem.cost, problem.space, batch, fc.shape[1], alpha=alpha,
                k=config.evt_k, confidence=config.evt_confidence, fresh_costs=fc))


def run_problem(problem: Problem, config: BoundsConfig, seed: int) -> dict[str, Any]:
    """Every bound of :data:`BOUNDS` on ``n_trials`` percentile solutions of ``problem``."""
    gens = report.spawn_generators([seed, report.stream_key(problem.name)], 4 + len(BOUNDS))
    g_i1, g_fresh, g_fair, _, *g_bound = gens  # the fourth stream is reserved
    thm2 = [b.key for b in BOUNDS if b.kind == "thm2"]
    out: dict[str, dict[str, list[np.ndarray]]] = {
        "bounds": {b.key: [] for b in BOUNDS}, "p_hat": {k: [] for k in thm2},
        "p_ok": {k: [] for k in thm2},
    }
    gaps = []
    sweep = {(tail, k): [] for tail in ("smooth", "conservative") for k in config.evt_k_sweep}
    n_v = config.n_verify
    for t in _chunks(config.n_trials, config.trial_chunk):
        batch = percentile_minimize_batch(problem.cost, problem.space, config.n_percentile, t,
                                          rng=g_i1)
        gaps.append(batch.cost - problem.minimum)
        fresh = np.asarray(problem.cost(problem.space.sample(n_v * t, g_fresh)),
                           dtype=float).reshape(t, n_v)
        _chunk_bounds(problem, batch, fresh, config, g_bound, g_fair, out)
        for tail, k in sweep:
            sweep[tail, k].append(evt_bound_gap_batch(
                problem.cost, problem.space, batch, n_v, alpha=tail, k=k,
                confidence=config.evt_confidence, fresh_costs=fresh))
    gap = np.concatenate(gaps)
    rows = {}
    for spec in BOUNDS:
        b = np.concatenate(out["bounds"][spec.key])
        row = _summarise(spec, b, gap, config)
        if spec.key in out["p_hat"]:
            ph = np.concatenate(out["p_hat"][spec.key])
            ok = np.concatenate(out["p_ok"][spec.key])
            row.update(p_hat_median=float(np.median(ph)),
                       p_hat_q10=float(np.quantile(ph, 0.1)),
                       fairness_warned=float(1.0 - ok.mean()),
                       coverage_when_supported=_masked_coverage(b, gap, ok),
                       coverage_when_warned=_masked_coverage(b, gap, ~ok))
        rows[spec.key] = row
    k_rows = []
    for (tail, k), parts in sweep.items():
        spec = BoundSpec(f"evt_{tail}_k{k}", f"EVT {tail}, k={k}", "evt", tail=tail)
        k_rows.append({"tail": tail, "k": k,
                       **_summarise(spec, np.concatenate(parts), gap, config)})
    return {"problem": problem.name, "label": problem.label, "dim": int(problem.space.dim),
            "minimum": problem.minimum, "median_gap": float(np.median(gap)),
            "note": problem.note, "bounds": rows, "evt_k_sweep": k_rows}


def _masked_coverage(b: np.ndarray, gap: np.ndarray, mask: np.ndarray) -> float | None:
    return float(np.mean(b[mask] >= gap[mask])) if mask.any() else None


def _summarise(spec: BoundSpec, b: np.ndarray, gap: np.ndarray,
               config: BoundsConfig) -> dict[str, Any]:
    ok = b >= gap
    k, n = int(ok.sum()), int(b.size)
    lo, hi = clopper_pearson(k, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(gap > 0, b / np.where(gap > 0, gap, 1.0), np.inf)
    level = nominal(spec, config)
    tight = float(np.median(ratio))
    valid = hi >= level
    return {
        "bound": spec.key, "label": spec.label, "nominal": level, "n_trials": n,
        "successes": k, "coverage": k / n, "clopper_pearson_95": [lo, hi],
        "tightness_median": tight,
        "tightness_q10_q90": [float(np.quantile(ratio, 0.1)), float(np.quantile(ratio, 0.9))],
        "median_bound": float(np.median(b)),
        "valid": bool(valid), "tight": bool(tight < config.tightness_target),
        "asymptotic": spec.kind == "evt",
    }


# --------------------------------------------------------------------------- repeated problems


def gap_pool(problem: Problem, config: BoundsConfig, seed: int) -> np.ndarray:
    """``gap_pool`` i.i.d. percentile gaps of ``problem`` (the law of Gamma(N_p))."""
    g = report.spawn_generators([seed, report.stream_key(problem.name), 1], 1)[0]
    out = []
    for t in _chunks(config.gap_pool, config.trial_chunk):
        batch = percentile_minimize_batch(problem.cost, problem.space, config.n_percentile, t,
                                          rng=g)
        out.append(batch.cost - problem.minimum)
    return np.maximum(np.concatenate(out), 0.0)


def wilks_rank(n: int, epsilon: float, confidence: float) -> int:
    """Largest ``r`` with ``P[Bin(n, epsilon) >= r] >= confidence`` (1 if none)."""
    r = 1
    while r < n and sample_size.confidence(n, epsilon, rank=r + 1) >= confidence:
        r += 1
    return r


def run_repeated(name: str, label: str, pool: np.ndarray, gap_range: float,
                 config: BoundsConfig, seed: int) -> dict[str, Any]:
    """Theorem 3 (max), Wilks (r-th largest) and mean bounds, resampling ``R`` gaps from ``pool``.

    Sampling with replacement from the pool is i.i.d. sampling from the pool's (empirical) law,
    so the pool's exact quantile and mean are the truth each certificate is checked against.
    """
    R, eps = config.n_problems, config.repeated_epsilon
    g = report.spawn_generators([seed, report.stream_key(name), 2], 1)[0]
    draws = pool[g.integers(0, pool.size, size=(config.n_repeated_trials, R))]
    srt = -np.sort(-draws, axis=1)
    r = wilks_rank(R, eps, config.repeated_confidence)
    true_mean = float(pool.mean())
    true_q = float(np.quantile(pool, 1 - eps, method="higher"))
    rows = {}

    def quantile_row(key: str, lbl: str, bound: np.ndarray, level: float) -> dict[str, Any]:
        exceed = np.mean(pool[None, :] > bound[:, None], axis=1) if pool.size <= 5000 else \
            1.0 - np.searchsorted(np.sort(pool), bound, side="right") / pool.size
        return _repeated_summary(key, lbl, exceed <= eps, bound / true_q, bound, level, config)

    rows["thm3_max"] = quantile_row("thm3_max", "Thm 3, max of R", srt[:, 0],
                                    sample_size.confidence(R, eps))
    rows["thm3_wilks"] = quantile_row("thm3_wilks", f"Wilks, {r}-th largest of R", srt[:, r - 1],
                                      sample_size.confidence(R, eps, rank=r))
    for method in ("hoeffding", "bernstein"):
        b = mean_gap_bound(draws, gap_range=gap_range, confidence=config.repeated_confidence,
                           method=method)
        rows[f"mean_{method}"] = _repeated_summary(
            f"mean_{method}", f"mean gap, {method.capitalize()}", b >= true_mean,
            b / true_mean if true_mean > 0 else np.full_like(b, np.inf), b,
            config.repeated_confidence, config)
    return {"problem": name, "label": label, "pool_size": int(pool.size), "R": R,
            "epsilon": eps, "wilks_rank": r, "true_quantile": true_q, "true_mean": true_mean,
            "gap_range": gap_range, "bounds": rows}


def _repeated_summary(key: str, label: str, ok: np.ndarray, ratio: np.ndarray, b: np.ndarray,
                      nominal: float, config: BoundsConfig) -> dict[str, Any]:
    k, n = int(np.sum(ok)), int(ok.size)
    lo, hi = clopper_pearson(k, n)
    tight = float(np.median(ratio))
    return {"bound": key, "label": label, "nominal": nominal, "n_trials": n, "successes": k,
            "coverage": k / n, "clopper_pearson_95": [lo, hi], "tightness_median": tight,
            "median_bound": float(np.median(b)), "valid": bool(hi >= nominal),
            "tight": bool(tight < config.tightness_target)}


# --------------------------------------------------------------------------- entry point


def run(out_dir: pathlib.Path, *, quick: bool = False, seed: int = 0,
        progress: bool = True) -> dict[str, Any]:
    """Run the comparison; write ``bounds.md``, ``bounds.json`` and ``bounds.png``."""
    job, config = report.Job.start(out_dir, TARGET, BoundsConfig, quick=quick, seed=seed)
    problems = [*benchmark_problems(), tsp_problem(seed, config.tsp_nodes)]
    nmpc, nmpc_note = nmpc_calibration_data(quick=quick, seed=seed)
    notes = [nmpc_note]
    bar = reporting.progress(desc="bounds", total=len(problems) + 1, enabled=progress)
    results, repeated = [], []
    for p in problems:
        bar.set_postfix_str(p.name)
        results.append(run_problem(p, config, seed))
        repeated.append(run_repeated(p.name, p.label, gap_pool(p, config, seed), p.gap_range,
                                     config, seed))
        bar.update()
    bar.set_postfix_str("nmpc")
    pool = np.asarray(nmpc["gaps"], dtype=float)
    if pool.size >= 2 * config.n_problems:
        repeated.append(run_repeated("nmpc", nmpc["label"], np.maximum(pool, 0.0),
                                     float(nmpc["gap_range"]), config, seed))
    else:
        notes.append(f"NMPC repeated-problem row skipped: {pool.size} gaps < 2 R = "
                     f"{2 * config.n_problems}")
    bar.update()
    bar.close()
    fig = figure(job.out_dir, results, config)
    data = {"config": asdict(config), "bounds": [asdict(b) for b in BOUNDS],
            "per_instance": results, "repeated": repeated, "notes": notes,
            "figures": [fig.name]}
    return job.finish(markdown=markdown(results, repeated, notes, config), data=data)
