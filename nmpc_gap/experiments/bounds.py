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
trials
it warns on, coverage with and without a warning), with the very subset ``D`` of each trial's
bound (``GapBatch.subsets``).
A bound counts as *valid* when its coverage is not significantly below nominal (the 95 %
Clopper-Pearson interval reaches the nominal level) and as *tight* when the median ratio is
below ``tightness_target`` (3x, the issue's target).

Repeated problems (Theorem 3, Definition optimality_gap_RV): a pool of percentile gaps per
problem is the gap law; each trial draws ``R`` gaps from it and computes the max bound
(Theorem 3), the Wilks order-statistic bound and the Hoeffding / empirical-Bernstein mean-gap
bounds (:mod:`nmpc_gap.certify.mean_gap`, with ``B`` an analytic bound on any gap).

NMPC calibration row: see :func:`nmpc_calibration_data` (the hook).
"""

from __future__ import annotations

import importlib
import math
import pathlib
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from nmpc_gap.certify import sample_size
from nmpc_gap.certify.extreme_value import evt_bound_gap, evt_bound_gap_batch, tail_index
from nmpc_gap.certify.fairness import estimate_p_batch
from nmpc_gap.certify.gap import bound_gap, bound_gap_batch
from nmpc_gap.certify.mean_gap import mean_gap_bound
from nmpc_gap.certify.percentile import percentile_minimize, percentile_minimize_batch
from nmpc_gap.certify.spaces import Permutations, Space
from nmpc_gap.experiments import _report
from nmpc_gap.experiments.functions import BENCHMARKS, BenchmarkFunction

__all__ = ["BoundsConfig", "BOUNDS", "Problem", "nmpc_calibration_data", "run"]

TARGET = "bounds"


@dataclass(frozen=True)
class BoundsConfig:
    """Parameters of the side-by-side experiment."""

    n_percentile: int = 300
    """``N_p`` of every percentile solution."""
    n_verify: int = 300
    """``N_v``: fresh samples of Theorem 2, and the fresh part of the pooled EVT bounds."""
    subset: float = 0.1
    """Fraction ``chi`` of ``I_1`` in ``D`` (Theorem 2 rows)."""
    epsilon: float = 0.01
    """Theorem 2's assumed lower bound on ``p`` (paper: 0.01)."""
    evt_k: int = 10
    """Order statistics used by the EVT interval."""
    evt_confidence: float = 0.95
    """Asymptotic coverage of the EVT interval."""
    n_trials: int = 2000
    """Trials (independent percentile solutions) per problem."""
    trial_chunk: int = 1000
    """Trials per batched cost call."""
    fairness_samples: int = 300
    """Held-out samples per fairness estimate (Theorem 2 rows)."""
    fairness_confidence: float = 0.95
    """Level of the Clopper-Pearson lower bound ``p_lower``."""
    tsp_nodes: int = 10
    """Nodes of the TSP instance (``tsp.random_nodes(seed)``)."""
    n_problems: int = 200
    """``R``, gaps per repeated-problem certificate."""
    repeated_epsilon: float = 0.05
    """Theorem 3's ``epsilon`` (quantile level ``1 - epsilon``)."""
    repeated_confidence: float = 0.95
    """Confidence targeted by the Wilks rank and the mean bounds."""
    gap_pool: int = 20000
    """Percentile gaps per problem forming the reference gap law."""
    n_repeated_trials: int = 2000
    """Repeated-problem certificates per problem."""
    tightness_target: float = 3.0
    """The issue's target: median bound / true gap below this."""
    evt_k_sweep: tuple[int, ...] = (3, 5, 10, 20, 40)
    """``k`` values of the EVT sensitivity table (pooled, same trials)."""

    @classmethod
    def quick(cls) -> BoundsConfig:
        """The test-suite version (seconds)."""
        return cls(n_trials=100, trial_chunk=100, gap_pool=2000, n_repeated_trials=200)


@dataclass(frozen=True)
class BoundSpec:
    key: str
    label: str
    kind: str  # "thm2" | "evt"
    rule: str | None = None
    tail: str | None = None
    pooled: bool = True


BOUNDS: tuple[BoundSpec, ...] = (
    BoundSpec("thm2_best", "Thm 2, best 10 % (paper)", "thm2", rule="best"),
    BoundSpec("thm2_random", "Thm 2, random 10 %", "thm2", rule="random"),
    BoundSpec("thm2_all", "Thm 2, D = I_1", "thm2", rule="all"),
    BoundSpec("evt_smooth", "EVT, alpha = dim/2, pooled", "evt", tail="smooth"),
    BoundSpec("evt_conservative", "EVT, alpha = dim, pooled", "evt", tail="conservative"),
    BoundSpec("evt_conservative_i1", "EVT, alpha = dim, I_1 only", "evt", tail="conservative",
              pooled=False),
)
"""The per-instance bounds compared."""


@dataclass(frozen=True, eq=False)
class Problem:
    """One row of the comparison: a cost, its space, the exact optimum and a gap range."""

    name: str
    label: str
    cost: Callable[[np.ndarray], np.ndarray]
    space: Space
    minimum: float
    gap_range: float
    """A-priori bound ``B`` on any gap (``sup J - J*``) for the mean-gap bounds."""
    note: str = ""


# --------------------------------------------------------------------------- problems


def _benchmark_gap_range(f: BenchmarkFunction) -> float:
    """Analytic ``sup J - J*`` over the function's box (crude but valid, for Hoeffding's B)."""
    a = np.maximum(np.abs(f.space.low), np.abs(f.space.high))
    name = f.name
    if name.startswith("rastrigin"):
        sup = float(np.sum(a * a + 20.0))  # x^2 + 10 - 10 cos <= x^2 + 20
    elif name.startswith("ackley"):
        sup = 20.0 + math.e  # -20 exp(.) <= 0, -exp(mean cos) < 0
    elif name == "beale":
        x, y = a
        sup = (1.5 + x + x * y) ** 2 + (2.25 + x + x * y**2) ** 2 + (2.625 + x + x * y**3) ** 2
    elif name == "levi13":
        x, y = a
        sup = 1.0 + 2.0 * (x + 1.0) ** 2 + 2.0 * (y + 1.0) ** 2
    elif name == "himmelblau":
        x, y = a
        sup = (x * x + y + 11.0) ** 2 + (x + y * y + 7.0) ** 2
    else:  # unknown function: a dense-sample estimate, inflated (not a proof)
        g = np.random.default_rng(0)
        sup = 1.5 * float(np.max(f.cost(f.space.sample(200_000, g))))
    return float(sup - f.minimum)


def benchmark_problems() -> list[Problem]:
    """The six benchmark functions of :data:`nmpc_gap.experiments.functions.BENCHMARKS`."""
    return [Problem(f.name, f.label, f.cost, f.space, f.minimum, _benchmark_gap_range(f))
            for f in BENCHMARKS.values()]


def tsp_problem(seed: int, n_nodes: int = 10) -> Problem:
    """The TSP instance of :mod:`nmpc_gap.experiments.tsp` (same node set for ``seed``)."""
    from nmpc_gap.experiments import tsp

    cost = tsp.TourLength(tsp.random_nodes(seed, n_nodes))
    enum = tsp.enumerate_tours(cost)
    lengths = enum.lengths
    return Problem(
        "tsp", f"TSP-{n_nodes}", cost, Permutations(n_nodes, fixed_first=0),
        float(lengths.min()), float(lengths.max() - lengths.min()),
        note=f"exact J* and B by enumerating {lengths.size:,} tours",
    )


# --------------------------------------------------------------------------- the NMPC hook

NMPC_HOOK = "nmpc_gap.calibration:bounds_data"
"""Where the NMPC calibration row comes from (``module:function``)."""


def nmpc_calibration_data(*, quick: bool, seed: int) -> tuple[dict[str, Any] | None, str]:
    """HOOK for the NMPC calibration row; returns ``(data or None, note)``.

    If :mod:`nmpc_gap.calibration` defines ``bounds_data(*, quick: bool, seed: int) -> dict``,
    its result is used. Keys:

    * ``"gaps"`` (required): 1-D array of true gaps ``J(w*) - J*_CasADi`` of percentile MPC
      steps on i.i.d. sampled scenes (Definition optimality_gap_RV), >= ``2 R`` of them;
    * ``"gap_range"`` (required): a bound ``B`` on any gap (e.g. the infeasibility penalty);
    * ``"problems"`` (optional): an iterable of ``(cost, space, reference_value)`` MPC steps,
      one per trial of the per-instance bounds;
    * ``"label"``, ``"note"`` (optional): text for the table.

    Otherwise the row is skipped and the note says why.
    """
    modname, func = NMPC_HOOK.split(":")
    try:
        module = importlib.import_module(modname)
    except ImportError as exc:
        return None, f"NMPC row skipped: {modname} cannot be imported ({exc})"
    provider = getattr(module, func, None)
    if not callable(provider):
        return None, (f"NMPC row skipped: {modname} does not provide {func}(*, quick, seed) yet "
                      "(the calibration module will supply the gaps)")
    data = provider(quick=quick, seed=seed)
    if data is None:
        return None, f"NMPC row skipped: {NMPC_HOOK} returned no data"
    if "gaps" not in data or "gap_range" not in data:
        raise ValueError(f"{NMPC_HOOK} must return a dict with 'gaps' and 'gap_range', got "
                         f"keys {sorted(data)}")
    return data, data.get("note", f"NMPC gaps from {NMPC_HOOK}")


# --------------------------------------------------------------------------- per-instance bounds


def _chunks(total: int, size: int) -> Iterable[int]:
    done = 0
    while done < total:
        t = min(size, total - done)
        yield t
        done += t


def _thm2_confidence(config: BoundsConfig) -> float:
    return sample_size.confidence(config.n_verify, config.epsilon)


def _nominal(spec: BoundSpec, config: BoundsConfig) -> float:
    return _thm2_confidence(config) if spec.kind == "thm2" else config.evt_confidence


def run_problem(problem: Problem, config: BoundsConfig, seed: int) -> dict[str, Any]:
    """Every bound of :data:`BOUNDS` on ``n_trials`` percentile solutions of ``problem``."""
    gens = _report.spawn_generators([seed, _report.stream_key(problem.name)], 4 + len(BOUNDS))
    g_i1, g_fresh, g_fair, g_pool, *g_bound = gens
    gaps, bounds = [], {b.key: [] for b in BOUNDS}
    p_hat = {b.key: [] for b in BOUNDS if b.kind == "thm2"}
    p_ok = {b.key: [] for b in BOUNDS if b.kind == "thm2"}
    sweep = {(tail, k): [] for tail in ("smooth", "conservative") for k in config.evt_k_sweep}
    n_v = config.n_verify
    for t in _chunks(config.n_trials, config.trial_chunk):
        batch = percentile_minimize_batch(problem.cost, problem.space, config.n_percentile, t,
                                          rng=g_i1)
        gaps.append(batch.cost - problem.minimum)
        fresh = np.asarray(problem.cost(problem.space.sample(n_v * t, g_fresh)),
                           dtype=float).reshape(t, n_v)
        for spec, g in zip(BOUNDS, g_bound, strict=True):
            if spec.kind == "thm2":
                gb = bound_gap_batch(problem.cost, problem.space, batch, n_v,
                                     subset=config.subset, subset_rule=spec.rule,
                                     epsilon=config.epsilon, rng=g)
                bounds[spec.key].append(gb.bounds)
                d_used = gb.subsets
                fb = estimate_p_batch(problem.cost, problem.space, batch, problem.minimum,
                                      config.fairness_samples, subset=config.subset,
                                      subset_rule=spec.rule,
                                      confidence=config.fairness_confidence, rng=g_fair,
                                      subsets=d_used)
                p_hat[spec.key].append(fb.p_hat)
                p_ok[spec.key].append(fb.supports(config.epsilon))
            else:
                alpha = tail_index(problem.space.dim, spec.tail)
                fc = fresh if spec.pooled else fresh[:, :0]
                bounds[spec.key].append(evt_bound_gap_batch(
                    problem.cost, problem.space, batch, fc.shape[1], alpha=alpha,
                    k=config.evt_k, confidence=config.evt_confidence, fresh_costs=fc))
        for tail, k in sweep:
            sweep[tail, k].append(evt_bound_gap_batch(
                problem.cost, problem.space, batch, n_v, alpha=tail, k=k,
                confidence=config.evt_confidence, fresh_costs=fresh))
    gap = np.concatenate(gaps)
    rows = {}
    for spec in BOUNDS:
        b = np.concatenate(bounds[spec.key])
        row = _summarise(spec, b, gap, config)
        if spec.key in p_hat:
            ph = np.concatenate(p_hat[spec.key])
            ok = np.concatenate(p_ok[spec.key])
            row.update(p_hat_median=float(np.median(ph)),
                       p_hat_q10=float(np.quantile(ph, 0.1)),
                       fairness_warned=float(1.0 - ok.mean()),
                       coverage_when_supported=_masked_coverage(b, gap, ok),
                       coverage_when_warned=_masked_coverage(b, gap, ~ok))
        rows[spec.key] = row
    k_rows = []
    for (tail, k), parts in sweep.items():
        b = np.concatenate(parts)
        spec = BoundSpec(f"evt_{tail}_k{k}", f"EVT {tail}, k={k}", "evt", tail=tail)
        k_rows.append({"tail": tail, "k": k, **_summarise(spec, b, gap, config)})
    return {"problem": problem.name, "label": problem.label, "dim": int(problem.space.dim),
            "minimum": problem.minimum, "median_gap": float(np.median(gap)),
            "note": problem.note, "bounds": rows, "evt_k_sweep": k_rows}


def _masked_coverage(b: np.ndarray, gap: np.ndarray, mask: np.ndarray) -> float | None:
    return float(np.mean(b[mask] >= gap[mask])) if mask.any() else None


def _summarise(spec: BoundSpec, b: np.ndarray, gap: np.ndarray,
               config: BoundsConfig) -> dict[str, Any]:
    ok = b >= gap
    k, n = int(ok.sum()), int(b.size)
    lo, hi = _report.clopper_pearson(k, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(gap > 0, b / np.where(gap > 0, gap, 1.0), np.inf)
    nominal = _nominal(spec, config)
    tight = float(np.median(ratio))
    valid = hi >= nominal
    return {
        "bound": spec.key, "label": spec.label, "nominal": nominal, "n_trials": n,
        "successes": k, "coverage": k / n, "clopper_pearson_95": [lo, hi],
        "tightness_median": tight,
        "tightness_q10_q90": [float(np.quantile(ratio, 0.1)), float(np.quantile(ratio, 0.9))],
        "median_bound": float(np.median(b)),
        "valid": bool(valid), "tight": bool(tight < config.tightness_target),
        "asymptotic": spec.kind == "evt",
    }


def run_problem_list(name: str, label: str, problems: Iterable[tuple[Any, Space, float]],
                     config: BoundsConfig, seed: int) -> dict[str, Any]:
    """Per-instance bounds when each trial is a different problem (the NMPC hook's form)."""
    g = _report.spawn_generators([seed, _report.stream_key(name)], 1)[0]
    gaps, bounds = [], {b.key: [] for b in BOUNDS}
    for cost, space, ref in problems:
        res = percentile_minimize(cost, space, config.n_percentile, rng=g)
        gaps.append(res.cost - float(ref))
        for spec in BOUNDS:
            if spec.kind == "thm2":
                c = bound_gap(cost, space, res, config.n_verify, subset=config.subset,
                              subset_rule=spec.rule, epsilon=config.epsilon, rng=g)
            else:
                c = evt_bound_gap(cost, space, res, config.n_verify if spec.pooled else 0,
                                  alpha=spec.tail, k=config.evt_k,
                                  confidence=config.evt_confidence, rng=g)
            bounds[spec.key].append(c.bound)
    gap = np.asarray(gaps)
    rows = {s.key: _summarise(s, np.asarray(bounds[s.key]), gap, config) for s in BOUNDS}
    return {"problem": name, "label": label, "dim": None, "minimum": None,
            "median_gap": float(np.median(gap)), "note": "one trial per calibration instance",
            "bounds": rows}


# --------------------------------------------------------------------------- repeated problems


def gap_pool(problem: Problem, config: BoundsConfig, seed: int) -> np.ndarray:
    """``gap_pool`` i.i.d. percentile gaps of ``problem`` (the law of Gamma(N_p))."""
    g = _report.spawn_generators([seed, _report.stream_key(problem.name), 1], 1)[0]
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
    g = _report.spawn_generators([seed, _report.stream_key(name), 2], 1)[0]
    draws = pool[g.integers(0, pool.size, size=(config.n_repeated_trials, R))]
    srt = -np.sort(-draws, axis=1)
    r = wilks_rank(R, eps, config.repeated_confidence)
    true_mean = float(pool.mean())
    true_q = float(np.quantile(pool, 1 - eps, method="higher"))
    rows = {}

    def quantile_row(key: str, lbl: str, bound: np.ndarray, nominal: float) -> dict[str, Any]:
        exceed = np.mean(pool[None, :] > bound[:, None], axis=1) if pool.size <= 5000 else \
            1.0 - np.searchsorted(np.sort(pool), bound, side="right") / pool.size
        return _repeated_summary(key, lbl, exceed <= eps, bound / true_q, bound, nominal, config)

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
    lo, hi = _report.clopper_pearson(k, n)
    tight = float(np.median(ratio))
    return {"bound": key, "label": label, "nominal": nominal, "n_trials": n, "successes": k,
            "coverage": k / n, "clopper_pearson_95": [lo, hi], "tightness_median": tight,
            "median_bound": float(np.median(b)), "valid": bool(hi >= nominal),
            "tight": bool(tight < config.tightness_target)}


# --------------------------------------------------------------------------- report


def _cell(row: dict[str, Any]) -> str:
    mark = " ✓" if row["valid"] and row["tight"] else ""
    t = row["tightness_median"]
    ts = "∞" if not math.isfinite(t) else (f"{t:.3g}x" if t < 1e4 else f"{t:.2e}x")
    warn = "" if row["valid"] else " ✗"
    return f"{100 * row['coverage']:.1f} % / {ts}{mark}{warn}"


def _figure(out_dir: pathlib.Path, results: list[dict[str, Any]],
            config: BoundsConfig) -> pathlib.Path:
    fig, axes = _report.new_figure((10.0, 6.0))
    ax = axes[0, 0]
    markers = "osD^vP*X"
    colors = [f"C{i}" for i in range(len(BOUNDS))]
    for j, res in enumerate(results):
        for i, spec in enumerate(BOUNDS):
            row = res["bounds"][spec.key]
            t = row["tightness_median"]
            if not math.isfinite(t):
                continue
            ax.scatter(t, 100 * row["coverage"], color=colors[i], marker=markers[j % 8], s=40,
                       label=spec.label if j == 0 else None, alpha=0.85)
    ax.axhline(100 * _thm2_confidence(config), color="k", ls="--", lw=1,
               label="nominal 95 %")
    ax.axvline(config.tightness_target, color="gray", ls=":", lw=1.2,
               label=f"tightness target {config.tightness_target:g}x")
    ax.set_xscale("log")
    ax.set_xlabel("median of bound / true gap (log scale)")
    ax.set_ylabel("coverage: trials with bound >= true gap (%)")
    handles, labels = ax.get_legend_handles_labels()
    from matplotlib.lines import Line2D

    handles += [Line2D([], [], color="gray", marker=markers[j % 8], ls="", label=r["label"])
                for j, r in enumerate(results)]
    ax.legend(handles=handles, fontsize=7, loc="center right", ncol=2, framealpha=0.95)
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3, which="both")
    ax.set_title("Gap bounds side by side: valid (top) and tight (left) is what users need")
    return _report.save_figure(fig, out_dir / "bounds.png")


def _markdown(results: list[dict[str, Any]], repeated: list[dict[str, Any]],
              notes: list[str], config: BoundsConfig) -> str:
    labels = [r["label"] for r in results]
    main_rows = []
    for spec in BOUNDS:
        nominal = _nominal(spec, config)
        main_rows.append([spec.label, f"{nominal:.3f}{'*' if spec.kind == 'evt' else ''}",
                          *[_cell(r["bounds"][spec.key]) for r in results]])
    main = _report.markdown_table(["bound", "nominal", *labels], main_rows)

    detail_rows = []
    for r in results:
        for spec in BOUNDS:
            b = r["bounds"][spec.key]
            lo, hi = b["clopper_pearson_95"]
            q10, q90 = b["tightness_q10_q90"]
            detail_rows.append([
                r["label"], spec.label, f"{b['coverage']:.4f} [{lo:.4f}, {hi:.4f}]",
                b["tightness_median"], f"[{_report.fmt(q10, 3)}, {_report.fmt(q90, 3)}]",
                b.get("p_hat_median"), _pct(b.get("fairness_warned")),
                _pct(b.get("coverage_when_supported")), _pct(b.get("coverage_when_warned")),
            ])
    detail = _report.markdown_table(
        ["problem", "bound", "coverage [95 % CI]", "median bound/gap", "q10-q90",
         "median p̂", "fairness warned", "coverage if not warned", "coverage if warned"],
        detail_rows)

    rep_rows = []
    for rr in repeated:
        for key, b in rr["bounds"].items():
            lo, hi = b["clopper_pearson_95"]
            truth = rr["true_quantile"] if key.startswith("thm3") else rr["true_mean"]
            rep_rows.append([rr["label"], b["label"], f"{b['nominal']:.5f}",
                             f"{b['coverage']:.4f} [{lo:.4f}, {hi:.4f}]", truth,
                             b["median_bound"], b["tightness_median"],
                             "✓" if b["valid"] and b["tight"] else ("✗" if not b["valid"]
                                                                     else "loose")])
    rep = _report.markdown_table(
        ["problem", "bound", "nominal", "coverage [95 % CI]", "truth", "median bound",
         "median bound/truth", f"valid & < {config.tightness_target:g}x"], rep_rows)

    verdict = _verdict(results, config.tightness_target)
    sweep_rows = []
    for r in results:
        for tail in ("smooth", "conservative"):
            cells = {row["k"]: row for row in r.get("evt_k_sweep", []) if row["tail"] == tail}
            if cells:
                sweep_rows.append([r["label"], "dim/2" if tail == "smooth" else "dim",
                                   *[_cell(cells[k]) for k in config.evt_k_sweep]])
    sweep = _report.markdown_table(
        ["problem", "alpha", *[f"k = {k}" for k in config.evt_k_sweep]], sweep_rows)
    some_k = [r["label"] for r in results
              if any(row["valid"] and row["tight"] for row in r.get("evt_k_sweep", []))]
    no_k = [r["label"] for r in results
            if r.get("evt_k_sweep") and r["label"] not in some_k]
    sweep_verdict = (f"Some (alpha, k) is valid and under {config.tightness_target:g}x on: "
                     f"{_list(some_k)}; none is on: {_list(no_k)}.")
    note_lines = "\n".join(f"- {n}" for n in notes) if notes else "- none"
    wr = repeated[0]["wilks_rank"] if repeated else "r"
    return f"""## Gap bounds side by side: coverage and tightness

Beyond the paper: every bound the package offers, on the *same* percentile solutions (N_p =
{config.n_percentile}, {config.n_trials} independent trials per problem). **Coverage** is the
fraction of trials whose bound is at least the true gap J(s*) - J* (known minima; the TSP
optimum by enumeration), **tightness** the median over trials of bound / true gap. Budget: the
Theorem 2 rows draw N_v = {config.n_verify} fresh samples (epsilon = {config.epsilon}, nominal
{_thm2_confidence(config):.3f}); the pooled EVT rows use the same {config.n_verify} fresh
samples together with I_1 (total {config.n_percentile + config.n_verify} evaluations, equal to
Theorem 2's), k = {config.evt_k}, nominal {config.evt_confidence} *asymptotic* (*); "I_1 only"
costs no evaluation beyond the percentile run. D is {100 * config.subset:g} % of I_1.

Cell: coverage / median bound÷gap; ✓ = coverage not significantly below nominal (the 95 %
Clopper-Pearson interval reaches it) **and** tightness < {config.tightness_target:g}x; ✗ =
coverage significantly below nominal.

{main}

![coverage versus tightness](bounds.png)

**Which bound achieves what.**

{verdict}

*Details* (p̂: held-out estimate of p, eq. min_prob, from {config.fairness_samples} samples per
trial; "fairness warned": share of trials where `FairnessWarning` fires, i.e. epsilon >= the
{config.fairness_confidence} Clopper-Pearson lower bound on p):

{detail}

*Sensitivity of the pooled EVT bound to k* (same trials; coverage / median bound÷gap; k =
{config.evt_k} is the default above, fixed before this table was made, not tuned on it).
Smaller k buys coverage with width. {sweep_verdict}

{sweep}

### Repeated problems: Theorem 3, its Wilks form and the mean gap

For each problem a pool of {config.gap_pool} percentile gaps (N_p = {config.n_percentile}) is
the gap law of Definition optimality_gap_RV (for the benchmark functions and the TSP instance
the "instance distribution" is a point mass, only the sampling is random). Each of
{config.n_repeated_trials} trials draws R = {config.n_problems} gaps from the pool. Theorem 3's
max and the Wilks bound ({wr}-th largest, the largest rank whose confidence P[Bin(R, epsilon) >= r]
is still >= {config.repeated_confidence}) target the (1 - {config.repeated_epsilon}) quantile
(success: at most {config.repeated_epsilon} of the pool above the bound); the mean bounds target
the pool mean, with B an analytic bound on sup J - J* (TSP: exact longest minus shortest tour).

{rep}

*Notes.*

{note_lines}
- (*) The EVT interval is asymptotic (N -> inf with k fixed) under a power-law lower tail of the
  cost distribution; with {config.n_percentile + config.n_verify} samples the smallest costs of
  multi-basin functions are not yet in that regime, which is where it under-covers. On the
  TSP (a finite space) "dim" is the number of nodes and alpha has no geometric meaning.
- Theorem 2's coverage says nothing about tightness: its bound is driven by the largest fresh
  costs (V(s) = J(s) - max D for s above D), i.e. by the cost range, not by the gap.
"""


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.1f} %"


def _verdict(results: list[dict[str, Any]], target: float) -> str:
    lines = []
    for spec in BOUNDS:
        both = [r["label"] for r in results if r["bounds"][spec.key]["valid"]
                and r["bounds"][spec.key]["tight"]]
        valid_only = [r["label"] for r in results if r["bounds"][spec.key]["valid"]
                      and not r["bounds"][spec.key]["tight"]]
        fails = [r["label"] for r in results if not r["bounds"][spec.key]["valid"]]
        lines.append(f"- *{spec.label}*: valid and tight on {_list(both)}; valid but loose on "
                     f"{_list(valid_only)}; under-covers on {_list(fails)}.")
    counts = {spec.label: sum(r["bounds"][spec.key]["valid"] and r["bounds"][spec.key]["tight"]
                              for r in results) for spec in BOUNDS}
    top = max(counts.values())
    best = " and ".join(label for label, c in counts.items() if c == top)
    always_valid = [spec.label for spec in BOUNDS
                    if all(r["bounds"][spec.key]["valid"] for r in results)]
    lines.append(f"- Valid on every problem: {_list(always_valid)}. The most problems one bound "
                 f"is valid and under {target:g}x on: {top} of {len(results)} ({best}). "
                 "Picking the bound per problem after the fact needs the true gap, which a user "
                 "does not have.")
    nobody = [r["label"] for r in results
              if not any(b["valid"] and b["tight"] for b in r["bounds"].values())]
    lines.append(f"- **No bound is both valid and under {target:g}x on: {_list(nobody)}.**"
                 if nobody else
                 f"- Every problem has at least one bound that is valid and under {target:g}x.")
    return "\n".join(lines)


def _list(items: list[str]) -> str:
    return ", ".join(items) if items else "none"


# --------------------------------------------------------------------------- entry point


def run(out_dir: pathlib.Path, *, quick: bool = False, seed: int = 0,
        progress: bool = True) -> dict[str, Any]:
    """Run the comparison; write ``bounds.md``, ``bounds.json`` and ``bounds.png``."""
    timer = _report.Timer()
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    config = BoundsConfig.quick() if quick else BoundsConfig()
    problems = [*benchmark_problems(), tsp_problem(seed, config.tsp_nodes)]
    nmpc, nmpc_note = nmpc_calibration_data(quick=quick, seed=seed)
    notes = [nmpc_note]
    stages = _report.Stages("bounds", [p.name for p in problems] + ["nmpc"], progress)
    results, repeated = [], []
    for p in problems:
        stages.start(p.name)
        results.append(run_problem(p, config, seed))
        repeated.append(run_repeated(p.name, p.label, gap_pool(p, config, seed), p.gap_range,
                                     config, seed))
    stages.start("nmpc")
    if nmpc is not None:  # HOOK: the NMPC calibration row (see nmpc_calibration_data)
        label = nmpc.get("label", "NMPC")
        pool = np.asarray(nmpc["gaps"], dtype=float)
        if nmpc.get("problems") is not None:
            results.append(run_problem_list("nmpc", label, nmpc["problems"], config, seed))
        if pool.size >= 2 * config.n_problems:
            repeated.append(run_repeated("nmpc", label, np.maximum(pool, 0.0),
                                         float(nmpc["gap_range"]), config, seed))
        else:
            notes.append(f"NMPC repeated-problem row skipped: {pool.size} gaps < 2 R = "
                         f"{2 * config.n_problems}")
    stages.close()
    fig = _figure(out_dir, results, config)
    data = {"config": asdict(config), "bounds": [asdict(b) for b in BOUNDS],
            "per_instance": results, "repeated": repeated, "notes": notes,
            "figures": [fig.name]}
    md = _markdown(results, repeated, notes, config)
    return _report.write_outputs(out_dir, TARGET, markdown=md, data=data, quick=quick,
                                 seed=seed, elapsed=timer.elapsed)
