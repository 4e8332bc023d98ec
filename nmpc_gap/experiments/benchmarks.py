"""Benchmark-function validation of Theorem 2 (paper Section IV-B, Table benchmark data).

For each benchmark (2-D and 10-D Rastrigin, Ackley, Beale, Levi N.13, Himmelblau on the domains
of :mod:`nmpc_gap.experiments.functions`): a percentile solution from ``N_p = 300`` uniform samples
(Theorem 1), the variance function (eq. variance) on a 10 % subset ``D`` of ``I_1``, and the
bound ``V*_{N_v}`` from ``N_v = 300`` fresh samples. With the paper's assumption ``p >= 0.01``
(eq. min_prob) Theorem 2 gives the expected success probability ``1 - 0.99**300 = 0.951``
(eq. prob_bound_gap). Over many trials we measure

* the true success probability: the fraction of trials with bound >= true gap
  ``J(x*) - J*`` (known minima), with a Clopper-Pearson interval;
* the runtime of one trial (one :func:`nmpc_gap.percentile_minimize` plus one
  :func:`nmpc_gap.bound_gap` call), median over single-call trials;
* the tightness, median of bound / true gap;
* ``p`` itself, estimated by Monte Carlo for a subset of the trials, which explains failures:
  Theorem 2 only promises 0.951 when ``p >= epsilon``.

Both subset rules are run on the *same* ``I_1`` (the same percentile solutions and gaps), so
"best" and "random" differ only in ``D`` and in the verification samples. The many-trial
statistics use :func:`nmpc_gap.percentile_minimize_batch` / :func:`nmpc_gap.bound_gap_batch`
(statistically identical to single calls, one cost call per chunk of trials).

An extra row (not in the paper's table) runs Ackley on the wide domain ``[-32.768, 32.768]^2``
of other collections; :mod:`nmpc_gap.experiments.functions` uses Wikipedia's ``[-5, 5]^2`` (the
list the paper's names come from), and the extra row shows that the domain changes the outcome
qualitatively.
"""

from __future__ import annotations

import pathlib
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from nmpc_gap import reporting
from nmpc_gap.certify.binomial import clopper_pearson
from nmpc_gap.certify.gap import bound_gap, bound_gap_batch
from nmpc_gap.certify.percentile import percentile_minimize, percentile_minimize_batch
from nmpc_gap.certify.sample_size import confidence as theorem_confidence
from nmpc_gap.certify.spaces import Box
from nmpc_gap.certify.subsets import subset_costs, variance
from nmpc_gap.experiments import report
from nmpc_gap.experiments.functions import BENCHMARKS, BenchmarkFunction, ackley

__all__ = ["BenchmarkConfig", "EXTRA_FUNCTIONS", "run", "run_function"]

TARGET = "benchmarks"

PAPER_ROWS: dict[str, dict[str, Any]] = {
    "rastrigin2": {"label": "R-2", "runtime_ms": 5.18},
    "rastrigin10": {"label": "R-10", "runtime_ms": 5.17},
    "ackley": {"label": "Ack", "runtime_ms": 5.28},
    "beale": {"label": "Ble", "runtime_ms": 5.17},
    "levi13": {"label": "Levi", "runtime_ms": 5.31},
    "himmelblau": {"label": "Himm", "runtime_ms": 5.30},
}
"""Table benchmark data: N_p = N_v = 300, expected 0.95, true "~ 1" for every row."""

REFERENCE: dict[str, dict[str, float]] = {
    "rastrigin2": {"best_tightness": 20.0},
    "rastrigin10": {"best_tightness": 1.4, "random_success": 0.005},
    "ackley": {"best_tightness": 4.0, "random_success": 0.58},
    "beale": {"best_tightness": 1.2e6},
    "levi13": {"best_tightness": 361.0},
    "himmelblau": {"best_tightness": 1070.0},
}
"""Figures of a reference implementation of the same procedure (2000 trials per function; see
the ``bound_gap`` docstring): best-10 % held in 99.6-100 % of trials on every function."""

EXTRA_FUNCTIONS: dict[str, BenchmarkFunction] = {
    "ackley_wide": BenchmarkFunction(
        "ackley_wide", "Ack wide", ackley, Box([-32.768, -32.768], [32.768, 32.768]), 0.0,
        (0.0, 0.0),
    ),
}
"""Extra rows beyond :data:`nmpc_gap.experiments.functions.BENCHMARKS` (not part of the paper's
table)."""


@dataclass(frozen=True)
class BenchmarkConfig:
    """Parameters of the benchmark-table reproduction (defaults are the paper's)."""

    functions: tuple[str, ...] = (
        "rastrigin2", "rastrigin10", "ackley", "beale", "levi13", "himmelblau", "ackley_wide",
    )
    """Benchmarks to run (names of ``BENCHMARKS`` or ``EXTRA_FUNCTIONS``)."""
    n_percentile: int = 300
    """``N_p``."""
    n_verify: int = 300
    """``N_v``."""
    subset: float = 0.1
    """Fraction of ``I_1`` kept in ``D``."""
    rules: tuple[str, ...] = ("best", "random")
    """Subset rules compared."""
    epsilon: float = 0.01
    """Assumed lower bound on ``p``."""
    n_trials: int = 5000
    """Trials per function and rule for the success probability and tightness."""
    trial_chunk: int = 1000
    """Trials per batched cost call (bounds memory: chunk * N * dim floats)."""
    n_timing: int = 200
    """Single-call trials timed per function and rule (median reported)."""
    n_p_trials: int = 100
    """Trials whose ``p`` is estimated by Monte Carlo."""
    n_p_samples: int = 20000
    """Uniform samples per ``p`` estimate."""

    @classmethod
    def quick(cls) -> BenchmarkConfig:
        """The test-suite version (a few seconds)."""
        return cls(n_trials=200, trial_chunk=200, n_timing=20, n_p_trials=20, n_p_samples=4000)


def _function(name: str) -> BenchmarkFunction:
    if name in EXTRA_FUNCTIONS:
        return EXTRA_FUNCTIONS[name]
    if name in BENCHMARKS:
        return BENCHMARKS[name]
    raise ValueError(
        f"function must be one of {sorted({*BENCHMARKS, *EXTRA_FUNCTIONS})}, got {name!r}"
    )


def _time_single_calls(
    f: BenchmarkFunction, config: BenchmarkConfig, rule: str, g: np.random.Generator
) -> np.ndarray:
    """Wall-clock ms of ``percentile_minimize`` + ``bound_gap``, one trial per call pair."""
    kw = {"subset": config.subset, "subset_rule": rule, "epsilon": config.epsilon}
    res = percentile_minimize(f.cost, f.space, config.n_percentile, rng=g)  # warm-up
    bound_gap(f.cost, f.space, res, config.n_verify, rng=g, **kw)
    out = np.empty(config.n_timing)
    for i in range(config.n_timing):
        t0 = time.perf_counter()
        res = percentile_minimize(f.cost, f.space, config.n_percentile, rng=g)
        bound_gap(f.cost, f.space, res, config.n_verify, rng=g, **kw)
        out[i] = (time.perf_counter() - t0) * 1e3
    return out


def _trials(
    f: BenchmarkFunction, config: BenchmarkConfig, g_i1: np.random.Generator,
    g_p_samples: np.random.Generator, g_verify: dict[str, np.random.Generator],
    g_p: dict[str, np.random.Generator],
) -> dict[str, Any]:
    """``n_trials`` percentile solutions, each rule's bounds on them and the ``p`` estimates."""
    gaps_all: list[np.ndarray] = []
    max_i1: list[np.ndarray] = []
    max_best_d: list[np.ndarray] = []
    bounds: dict[str, list[np.ndarray]] = {r: [] for r in config.rules}
    subset_size: dict[str, int] = {}
    p_hat: dict[str, list[float]] = {r: [] for r in config.rules}
    # one shared Monte Carlo sample for every p estimate of this function
    mc_values = f.cost(f.space.sample(config.n_p_samples, g_p_samples))
    done = 0
    while done < config.n_trials:
        t = min(config.trial_chunk, config.n_trials - done)
        batch = percentile_minimize_batch(f.cost, f.space, config.n_percentile, t, rng=g_i1)
        gaps = batch.cost - f.minimum
        gaps_all.append(gaps)
        max_i1.append(batch.costs.max(axis=1))
        max_best_d.append(subset_costs(batch.costs, config.subset, "best")[:, -1])
        for rule in config.rules:
            gb = bound_gap_batch(
                f.cost, f.space, batch, config.n_verify, subset=config.subset,
                subset_rule=rule, epsilon=config.epsilon, rng=g_verify[rule],
            )
            bounds[rule].append(gb.bounds)
            subset_size[rule] = gb.subset_size
            n_est = max(0, min(t, config.n_p_trials - done))
            for i in range(n_est):  # loop over trials; each estimate is vectorised
                d = subset_costs(batch.costs[i], config.subset, rule, g_p[rule])
                p_hat[rule].append(float(np.mean(variance(mc_values, d) > gaps[i])))
        done += t
    return {
        "gaps": np.concatenate(gaps_all),
        "max_i1": np.concatenate(max_i1),
        "max_best_d": np.concatenate(max_best_d),
        "bounds": {r: np.concatenate(b) for r, b in bounds.items()},
        "subset_size": subset_size,
        "p_hat": {r: np.asarray(p) for r, p in p_hat.items()},
    }


def _row(f: BenchmarkFunction, config: BenchmarkConfig, rule: str, trials: dict[str, Any],
         ratio: np.ndarray, ms: np.ndarray) -> dict[str, Any]:
    """The JSON row of one function and rule (``ratio``: bound / gap where the gap is > 0)."""
    gaps, b, ph = trials["gaps"], trials["bounds"][rule], trials["p_hat"][rule]
    k = int(np.sum(b >= gaps))
    lo, hi = clopper_pearson(k, b.size)
    return {
        "function": f.name,
        "label": f.label,
        "dim": f.dim,
        "domain": [float(f.space.low[0]), float(f.space.high[0])],
        "minimum": f.minimum,
        "rule": rule,
        "n_percentile": config.n_percentile,
        "n_verify": config.n_verify,
        "subset": config.subset,
        "subset_size": trials["subset_size"][rule],
        "epsilon": config.epsilon,
        "expected_success_probability": theorem_confidence(config.n_verify, config.epsilon),
        "n_trials": int(b.size),
        "successes": k,
        "true_success_probability": k / b.size,
        "clopper_pearson_95": [lo, hi],
        "runtime_ms_median": float(np.median(ms)),
        "runtime_ms_mean": float(np.mean(ms)),
        "runtime_n_calls": int(ms.size),
        "median_gap": float(np.median(gaps)),
        "median_bound": float(np.median(b)),
        "median_max_cost_I1": float(np.median(trials["max_i1"])),
        "median_max_D_best": float(np.median(trials["max_best_d"])),
        "tightness_median": float(np.median(ratio)),
        "tightness_q10_q90": [float(np.quantile(ratio, 0.1)), float(np.quantile(ratio, 0.9))],
        "p_estimate_trials": int(ph.size),
        "p_estimate_samples": config.n_p_samples,
        "p_median": float(np.median(ph)) if ph.size else None,
        "p_below_epsilon_fraction": float(np.mean(ph < config.epsilon)) if ph.size else None,
    }


def run_function(
    name: str, config: BenchmarkConfig, seed: int
) -> tuple[list[dict[str, Any]], dict[str, dict[str, np.ndarray]]]:
    """All rules for one benchmark; returns JSON rows and raw arrays (ratios, p estimates)."""
    f = _function(name)
    g_i1, g_p_samples, *g_rest = report.spawn_generators(
        [seed, report.stream_key(name)], 2 + 3 * len(config.rules)
    )
    g_verify = dict(zip(config.rules, g_rest[0::3], strict=True))
    g_p = dict(zip(config.rules, g_rest[1::3], strict=True))
    g_time = dict(zip(config.rules, g_rest[2::3], strict=True))
    trials = _trials(f, config, g_i1, g_p_samples, g_verify, g_p)
    pos = trials["gaps"] > 0
    rows, raw = [], {}
    for rule in config.rules:
        ratio = trials["bounds"][rule][pos] / trials["gaps"][pos]
        ms = _time_single_calls(f, config, rule, g_time[rule])
        rows.append(_row(f, config, rule, trials, ratio, ms))
        raw[rule] = {"ratio": ratio, "p_hat": trials["p_hat"][rule]}
    return rows, raw


_STYLE = {"best": ("tab:red", "o", -0.15), "random": ("tab:blue", "s", 0.15)}
"""Colour, marker and x offset of each subset rule in the figure."""


def _style(rule: str) -> tuple[str, str, float]:
    return _STYLE.get(rule, ("gray", "^", 0.0))


def _rule_boxes(ax: Any, x: np.ndarray, data_of: Any, config: BenchmarkConfig,
                fliers: bool) -> None:
    """One box per function and rule; ``data_of(rule)`` gives the per-function arrays."""
    for rule in config.rules:
        color, _, dx = _style(rule)
        extra = {"flierprops": {"markersize": 3, "markeredgecolor": color}} if fliers else {}
        bp = ax.boxplot(data_of(rule), positions=x + dx, widths=0.25, showfliers=fliers,
                        patch_artist=True, manage_ticks=False, **extra)
        for box in bp["boxes"]:
            box.set(facecolor=color, alpha=0.45)
        for med in bp["medians"]:
            med.set(color="black")
        ax.plot([], [], color=color, lw=6, alpha=0.45, label=f"'{rule}'")


def _label_axis(ax: Any, x: np.ndarray, labels: list[str], ylabel: str, title: str,
                ncol: int) -> None:
    ax.set_xticks(x, labels, rotation=20)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=ncol, fontsize=8)


def _figure(
    out_dir: pathlib.Path, rows: list[dict[str, Any]], raw: dict[str, Any],
    config: BenchmarkConfig,
) -> pathlib.Path:
    fig, axes = report.new_figure((15.0, 5.8), 1, 3)
    names = list(config.functions)
    labels = [_function(n).label for n in names]
    x = np.arange(len(names))
    by = {(r["function"], r["rule"]): r for r in rows}

    ax = axes[0, 0]
    for rule in config.rules:
        color, marker, dx = _style(rule)
        y = np.array([by[(n, rule)]["true_success_probability"] for n in names])
        ci = np.array([by[(n, rule)]["clopper_pearson_95"] for n in names])
        ax.errorbar(x + dx, y, yerr=[y - ci[:, 0], ci[:, 1] - y], fmt=marker, color=color,
                    capsize=3, label=f"subset rule '{rule}' (95 % CI)")
    expected = rows[0]["expected_success_probability"]
    ax.axhline(expected, color="black", ls="--", lw=1.2,
               label=f"expected 1-(1-eps)^N_v = {expected:.3f}")
    ax.set_ylim(-0.03, 1.05)
    _label_axis(ax, x, labels, "true success probability P[bound >= gap] (-)",
                f"(a) Success over {rows[0]['n_trials']} trials per row", 2)
    ax.grid(alpha=0.3)

    ax = axes[0, 1]
    _rule_boxes(ax, x, lambda rule: [np.log10(raw[n][rule]["ratio"]) for n in names], config,
                fliers=False)
    ax.axhline(0.0, color="black", ls="--", lw=1.2, label="bound = true gap")
    _label_axis(ax, x, labels, "log10(bound / true gap) (-)",
                "(b) Tightness (box: quartiles, whiskers: 1.5 IQR)", 3)
    ax.grid(alpha=0.3)

    ax = axes[0, 2]
    floor = 1.0 / config.n_p_samples
    _rule_boxes(ax, x, lambda rule: [np.maximum(raw[n][rule]["p_hat"], floor) for n in names],
                config, fliers=True)
    ax.axhline(config.epsilon, color="black", ls="--", lw=1.2,
               label=f"epsilon = {config.epsilon} (assumed p lower bound)")
    ax.set_yscale("log")
    _label_axis(ax, x, labels,
                f"p, Monte Carlo ({config.n_p_samples} samples; 0 shown at 1/M) (-)",
                f"(c) Baseline probability p (eq. min_prob), {config.n_p_trials} trials", 3)
    ax.grid(alpha=0.3, which="major")
    fig.suptitle(
        f"Benchmark functions, N_p = {config.n_percentile}, N_v = {config.n_verify}, "
        f"{100 * config.subset:.0f} % subset, epsilon = {config.epsilon} "
        "(cf. paper Table benchmark data)"
    )
    return report.save_figure(fig, out_dir / "benchmarks.png")


def run(
    out_dir: pathlib.Path, *, quick: bool = False, seed: int = 0, progress: bool = True
) -> dict[str, Any]:
    """Reproduce Table benchmark data; write ``benchmarks.md/.json/.png`` to ``out_dir``."""
    job, config = report.Job.start(out_dir, TARGET, BenchmarkConfig, quick=quick, seed=seed)
    rows: list[dict[str, Any]] = []
    raw: dict[str, Any] = {}
    for name in reporting.progress(config.functions, desc="benchmarks", enabled=progress,
                                   total=len(config.functions)):
        r, a = run_function(name, config, seed)
        rows += r
        raw[name] = a
    fig_path = _figure(job.out_dir, rows, raw, config)
    data = {
        "config": asdict(config),
        "rows": rows,
        "paper": {"rows": PAPER_ROWS, "n_trials": 5000, "expected": 0.95,
                  "true_success_probability": "approx. 1"},
        "reference_implementation": REFERENCE,
        "figures": [fig_path.name],
    }
    return job.finish(markdown=_markdown(rows, config), data=data)


def _success(r: dict[str, Any]) -> str:
    lo, hi = r["clopper_pearson_95"]
    return f"{r['true_success_probability']:.4f} [{lo:.4f}, {hi:.4f}]"


def _success_table(by: dict[tuple[str, str], dict[str, Any]], config: BenchmarkConfig) -> str:
    """The paper's table with our success probabilities and runtimes beside it."""
    t1 = []
    for n in config.functions:
        best, rnd = by[(n, "best")], by[(n, "random")]
        f = _function(n)
        paper = PAPER_ROWS.get(n)
        t1.append((
            f.label + ("" if paper else " (extra)"),
            f"[{f.space.low[0]:g}, {f.space.high[0]:g}]^{f.dim}",
            best["n_percentile"], best["n_verify"],
            f"{best['expected_success_probability']:.3f}",
            "0.95" if paper else "—",
            _success(best), _success(rnd), "≈ 1" if paper else "—",
            f"{best['runtime_ms_median']:.3f} / {rnd['runtime_ms_median']:.3f}",
            f"{paper['runtime_ms']:.2f}" if paper else "—",
        ))
    return reporting.markdown_table(
        ["name", "domain", "N_p", "N_v", "expected (ours)", "expected (paper)",
         "true, 'best' [95 % CI]", "true, 'random' [95 % CI]", "true (paper)",
         "runtime ms, best / random (median)", "runtime ms (paper)"],
        t1,
    )


def _tightness_table(by: dict[tuple[str, str], dict[str, Any]], config: BenchmarkConfig) -> str:
    """Tightness and ``p`` per function and rule, with the reference implementation's figures."""
    fmt = reporting.fmt
    t2 = []
    for n in config.functions:
        ref = REFERENCE.get(n, {})
        for rule in config.rules:
            r = by[(n, rule)]
            q10, q90 = r["tightness_q10_q90"]
            ref_s = "—"
            if rule == "best" and "best_tightness" in ref:
                ref_s = f"{fmt(ref['best_tightness'], 3)}x"
            if rule == "random" and "random_success" in ref:
                ref_s = f"success {100 * ref['random_success']:g} %"
            t2.append((
                _function(n).label, rule, r["median_gap"],
                f"{fmt(r['tightness_median'], 3)}x",
                f"[{fmt(q10, 3)}, {fmt(q90, 3)}]",
                fmt(r["p_median"], 3),
                f"{100 * r['p_below_epsilon_fraction']:.0f} %",
                f"{r['runtime_ms_mean']:.3f}",
                ref_s,
            ))
    return reporting.markdown_table(
        ["name", "rule", "median true gap", "median bound/gap", "10-90 % of bound/gap",
         "median p (MC)", "trials with p < epsilon", "runtime ms (mean)",
         "reference impl."],
        t2,
    )


def _below_expected(by: dict[tuple[str, str], dict[str, Any]], names: list[str],
                    rule: str) -> str:
    """The rows of ``rule`` whose 95 % interval lies entirely below the expected value."""
    fmt = reporting.fmt
    rs = [by[(n, rule)] for n in names
          if by[(n, rule)]["clopper_pearson_95"][1] < by[(n, rule)]["expected_success_probability"]]
    return ", ".join(f"{r['label']} ({r['true_success_probability']:.3f}, median p "
                     f"{fmt(r['p_median'], 2)})" for r in rs) or "none"


def _ackley_text(ack: dict[str, Any] | None, wide: dict[str, Any] | None) -> str:
    """The note on Ackley's two domains (empty without both rows)."""
    if ack is None or wide is None:
        return ""
    fmt = reporting.fmt
    return f"""
- *Ackley's domain matters.* `nmpc_gap.experiments.functions` searches Ackley on [-5, 5]^2
  (Wikipedia's list of test functions, which the paper's names "Levi N.13" and "Himmelblau"
  point to); there the best rule held in {100 * ack['true_success_probability']:.1f} % of
  trials (tightness {fmt(ack['tightness_median'], 3)}x, reference implementation 4x). On the
  wider [-32.768, 32.768]^2 of other collections (extra row "Ack wide") Ackley is a plateau near
  20-22 with a narrow funnel. A bound can be at most about max J - max D; there the best-10 %
  subset reaches up to {wide['median_max_D_best']:.1f} while J stays below ~22.3 (median max of
  I_1 {wide['median_max_cost_I1']:.1f}), so the bound (median {wide['median_bound']:.2f})
  usually cannot reach the gap (median {wide['median_gap']:.2f}): p falls below epsilon (median
  p {fmt(wide['p_median'], 2)}) and the bound held in only
  {100 * wide['true_success_probability']:.1f} % of trials. The paper's "≈ 1" for Ackley is
  consistent with [-5, 5]^2 only."""


def _markdown(rows: list[dict[str, Any]], config: BenchmarkConfig) -> str:
    fmt = reporting.fmt
    by = {(r["function"], r["rule"]): r for r in rows}
    names = list(config.functions)
    n_trials = rows[0]["n_trials"]
    table1, table2 = _success_table(by, config), _tightness_table(by, config)
    paper_best = [by[(n, "best")] for n in names if n in PAPER_ROWS]
    lo_best = min(r["true_success_probability"] for r in paper_best)
    hi_best = max(r["true_success_probability"] for r in paper_best)
    med_ms = float(np.median([by[(n, "best")]["runtime_ms_median"] for n in names]))
    ack_text = _ackley_text(by.get(("ackley", "best")), by.get(("ackley_wide", "best")))
    tight_text = "; ".join(
        f"{by[(n, 'best')]['label']} median bound {fmt(by[(n, 'best')]['median_bound'], 3)}"
        f" vs median max D {fmt(by[(n, 'best')]['median_max_D_best'], 3)} and gap "
        f"{fmt(by[(n, 'best')]['median_gap'], 3)}"
        for n in names if n in ("beale", "himmelblau", "levi13")
    ) or "see the table"
    return f"""## Benchmark functions (Table benchmark data, Theorem 2)

Setup as in paper Section IV-B: N_p = {config.n_percentile} uniform samples for the percentile
solution, the variance function on a {100 * config.subset:.0f} % subset D of I_1
(|D| = {rows[0]['subset_size']}), N_v = {config.n_verify} verification samples, epsilon =
{config.epsilon}, so Theorem 2 promises success probability 1-(1-0.01)^300 =
{rows[0]['expected_success_probability']:.4f} if p >= epsilon. {n_trials} trials per function and
subset rule; both rules use the same percentile solutions (same I_1 and true gaps). Domains are
those of `nmpc_gap.experiments.functions` (global minimum 0 for all). "true" = fraction of trials
with bound >= true gap, with a 95 % Clopper-Pearson interval. Runtime = one `percentile_minimize`
plus one `bound_gap` call, median over {config.n_timing} single-call trials on this machine (the
{n_trials}-trial statistics themselves use the batched functions).

{table1}

*Tightness and the baseline probability p* (p estimated by Monte Carlo with
{config.n_p_samples} uniform samples for the first {config.n_p_trials} trials; "reference impl."
= a reference implementation of the same procedure, 2000 trials, which held in 99.6-100 % of
trials with the best rule):

{table2}

![Benchmark success probabilities, tightness and p](benchmarks.png)

**Where we differ from the paper, and why.**

- *Runtime.* Ours is {med_ms:.2f} ms per trial (median over functions, best rule) against the
  paper's ~5.2 ms: 600 vectorised numpy evaluations plus a sort and a binary search; the paper's
  implementation and hardware are not stated.
- *True success probability, best rule.* Paper functions: {lo_best:.4f} to {hi_best:.4f}.
  Rows whose 95 % interval lies entirely below the expected
  {rows[0]['expected_success_probability']:.3f}: {_below_expected(by, names, "best")}.
  Everywhere else the bound held (nearly) always, as in the paper's "≈ 1":
  with the lowest costs in D, V is large wherever J is far above the best samples, so p is far
  above epsilon (median p in the table) and 300 samples almost surely find such a point.
- *Random rule.* Rows below the expected value: {_below_expected(by, names, "random")}. A
  random 10 % of I_1 spreads D over the whole cost range, V is then small almost everywhere and
  p can fall below epsilon = 0.01, which voids Theorem 2's premise (Assumption fairness with
  p >= epsilon); the paper's table is reproduced only by the best rule.{ack_text}
- *Tightness* (not reported by the paper). With the best rule the bound is essentially the
  largest sampled cost minus max D, i.e. it measures the cost range rather than the gap, so it
  is valid but loose where the range is large compared with the gap: {tight_text}. Only 10-D
  Rastrigin, whose gap is itself a large part of the range, gets a tight bound.
"""
