"""Traveling-salesman validation of Theorem 2 (paper Section IV-A, Fig. tsp_examples).

Setup (paper Section IV-A): ``|W| = 10`` waypoints, closed tours, a percentile tour from
``N_p = 5000`` uniform tours (Theorem 1), the variance function ``V`` (eq. variance) on a subset
``D`` of the information set ``I_1``, the exact baseline probability ``p`` (eq. min_prob) and
``N_v`` verification samples chosen with ``epsilon = p`` in eq. prob_bound_gap.

What this module does:

* Nodes: 10 points uniform in the unit square from ``SeedSequence(seed)`` (the paper's node set
  is not published, so ``p`` and the gap differ from the paper's).
* Decision space: ``Permutations(10, fixed_first=0)``, uniform over the ``9!`` orderings that
  start at node 0. A closed tour's length is invariant under rotation and every tour has exactly
  10 rotations among the paper's ``10!`` orderings, so the tour-length distribution (and hence
  every probability in Theorems 1-2) is identical to the paper's uniform law over ``10!``.
* Exact optimum ``J*`` and exact ``p`` by enumerating all ``9! = 362,880`` tours (the cost
  model and the enumeration are in :mod:`nmpc_gap.experiments.tours`).
* ``D``: ``subset_rule="best"`` with ``subset=0.1`` (500 of the 5000 costs of ``I_1``); the paper
  does not say how ``D`` was built, only that ``chi = 0.1`` "proved most effective".
  ``p`` for other rules and sizes is reported as well.
* As in the paper, ``I_1``, the percentile tour and ``D`` stay fixed across trials; only the
  ``N_v`` verification samples are redrawn (the bound of one trial is
  ``max variance(J(samples), D)``, exactly what :func:`nmpc_gap.bound_gap` computes).
"""

from __future__ import annotations

import math
import pathlib
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from nmpc_gap import reporting
from nmpc_gap.certify.binomial import clopper_pearson
from nmpc_gap.certify.percentile import percentile_minimize
from nmpc_gap.certify.sample_size import confidence as theorem_confidence
from nmpc_gap.certify.sample_size import samples_needed
from nmpc_gap.certify.spaces import Permutations
from nmpc_gap.certify.subsets import subset_costs, variance
from nmpc_gap.experiments import report
from nmpc_gap.experiments.tours import TourLength, enumerate_tours, random_nodes

__all__ = ["TSPConfig", "run"]

TARGET = "tsp"

PAPER_VALUES: dict[str, Any] = {
    "n_nodes": 10,
    "n_orderings": math.factorial(10),
    "n_percentile": 5000,
    "p": 0.1083,
    "n_v": {"0.7": 11, "0.999": 61},
    "ratio_at_most": 1.12,
    "n_evaluated": 5061,
    "fraction_evaluated_below": 0.0014,
    "n_bound_trials": 100,
    "n_coverage_trials": 2000,
}

STAGES = ("enumerate + percentile", "bound trials", "coverage", "subset/seed sweep")
"""The stages of :func:`run`, as the progress bar shows them."""


@dataclass(frozen=True)
class TSPConfig:
    """Parameters of the TSP reproduction (defaults are the paper's)."""

    n_nodes: int = 10
    """``|W|``, the number of waypoints."""
    n_percentile: int = 5000
    """``N_p``, uniform tours for the percentile solution (Theorem 1)."""
    subset: float = 0.1
    """Fraction ``chi`` of ``I_1`` kept in ``D`` (eq. variance)."""
    subset_rule: str = "best"
    """How ``D`` is chosen from ``I_1`` (see :func:`nmpc_gap.certify.subsets.subset_costs`)."""
    confidences: tuple[float, ...] = (0.7, 0.999)
    """Confidences of the two scatter panels (eq. prob_bound_gap with ``epsilon = p``)."""
    n_bound_trials: int = 100
    """Trials per scatter panel."""
    coverage_confidence: float = 0.999
    """Confidence of the running-fraction experiment (bottom panel)."""
    n_coverage_trials: int = 2000
    """Trials of the running-fraction experiment."""
    n_extra_seeds: int = 4
    """Further instances (seeds ``seed+1..``) for which ``p`` and ``N_v`` are also reported."""
    subset_sweep: tuple[float, ...] = (1.0, 0.75, 0.5, 0.25, 0.1, 0.05, 0.01)
    """Subset fractions for the table of ``p`` by subset rule."""
    n_random_subsets: int = 5
    """Random-rule draws of ``D`` averaged in that table."""
    chunk_size: int = 65536
    """Rows per chunk when summing tour lengths."""

    @classmethod
    def quick(cls) -> TSPConfig:
        """The test-suite version: the full experiment (it is cheap) with fewer extra seeds."""
        return cls(n_extra_seeds=1, n_random_subsets=2)


# --------------------------------------------------------------------------- the experiment


def _instance(seed: int, config: TSPConfig) -> dict[str, Any]:
    """Percentile tour, exact optimum, ``D`` and exact ``p`` for the instance ``seed``."""
    g_percentile, g_bounds, g_coverage, g_subsets = report.spawn_generators(seed, 4)
    nodes = random_nodes(seed, config.n_nodes)
    cost = TourLength(nodes, config.chunk_size)
    space = Permutations(config.n_nodes, fixed_first=0)
    enum = enumerate_tours(cost)
    res = percentile_minimize(cost, space, config.n_percentile, rng=g_percentile)
    j_star = enum.optimum_length
    gap = res.cost - j_star
    d = subset_costs(res.costs, config.subset, config.subset_rule, g_subsets)
    v_all = variance(enum.lengths, d)
    p = float(np.mean(v_all > gap))
    p_ge = float(np.mean(v_all >= gap))
    n_ties = int(np.sum(v_all == gap))
    n_v = {}
    for c in (*config.confidences, config.coverage_confidence):
        n_v[c] = samples_needed(p, c) if p > 0 else None
    return {
        "seed": seed,
        "nodes": nodes,
        "cost": cost,
        "space": space,
        "enum": enum,
        "result": res,
        "gap": gap,
        "subset": d,
        "p": p,
        "p_ge": p_ge,
        "n_ties": n_ties,
        "n_v": n_v,
        "rngs": (g_bounds, g_coverage, g_subsets),
    }


def _bounds(inst: dict[str, Any], n_v: int, n_trials: int, g: np.random.Generator) -> np.ndarray:
    """``n_trials`` values of ``V*_{N_v}`` with ``I_1`` and ``D`` fixed (fresh verification)."""
    samples = inst["space"].sample(n_trials * n_v, g)
    values = inst["cost"](samples)
    return variance(values, inst["subset"]).reshape(n_trials, n_v).max(axis=1)


def _p_by_subset(inst: dict[str, Any], config: TSPConfig) -> list[dict[str, Any]]:
    costs = inst["result"].costs
    lengths = inst["enum"].lengths
    gap = inst["gap"]
    g = inst["rngs"][2]
    rows = []
    for frac in config.subset_sweep:
        for rule in ("best", "random"):
            draws = 1 if rule == "best" or frac >= 1.0 else config.n_random_subsets
            ps, size = [], 0
            for _ in range(draws):  # loop over draws of D; each p is vectorised over all tours
                d = subset_costs(costs, frac, rule, g)
                size = int(d.size)
                ps.append(float(np.mean(variance(lengths, d) > gap)))
            rows.append(
                {
                    "rule": rule,
                    "fraction": frac,
                    "size": size,
                    "p": float(np.mean(ps)),
                    "p_min": float(np.min(ps)),
                    "p_max": float(np.max(ps)),
                    "draws": draws,
                }
            )
    return rows


def _figure(
    out_dir: pathlib.Path,
    gap: float,
    panels: list[dict[str, Any]],
    coverage: dict[str, Any],
    running: np.ndarray,
    p: float,
) -> pathlib.Path:
    fig, axes = report.new_figure((10.0, 11.0), 3, 1)
    top = 1.3 * max(float(np.max(panel["bounds"])) for panel in panels)
    for ax, panel in zip(axes[:2, 0], panels, strict=True):
        b = np.asarray(panel["bounds"])
        trial = np.arange(1, b.size + 1)
        above = b >= gap
        ax.scatter(trial[above], b[above], marker="x", color="tab:red", s=28,
                   label=f"bound >= gap ({above.sum()} of {b.size})")
        ax.scatter(trial[~above], b[~above], marker="o", facecolors="none",
                   edgecolors="tab:blue", s=30, label=f"bound < gap ({(~above).sum()} of {b.size})")
        ax.axhline(gap, color="black", ls="--", lw=1.3,
                   label=f"true gap J(s*) - J* = {gap:.4f}")
        ax.set_title(
            f"({'ab'[panels.index(panel)]}) {b.size} bounds at confidence {panel['confidence']}: "
            f"N_v = {panel['n_v']} samples (epsilon = p = {p:.4f})"
        )
        ax.set_xlabel("trial")
        ax.set_ylabel(r"bound $V^*_{N_v}$ (tour length, unit-square units)")
        ax.set_xlim(0, b.size + 1)
        ax.set_ylim(0, top)
        ax.legend(loc="upper right", fontsize=8, ncol=3, framealpha=0.95)
        ax.grid(alpha=0.3)
    ax = axes[2, 0]
    n = running.size
    ax.plot(np.arange(1, n + 1), running, color="tab:red", lw=1.5,
            label="running fraction of trials with bound >= gap")
    ax.axhline(coverage["confidence"], color="black", ls="--", lw=1.3,
               label=f"nominal confidence {coverage['confidence']}")
    ax.axhline(coverage["exact_success_probability"], color="tab:green", ls=":", lw=1.5,
               label=f"exact success probability {coverage['exact_success_probability']:.5f}")
    lo, hi = coverage["clopper_pearson_95"]
    ax.set_title(
        f"(c) {n} trials at confidence {coverage['confidence']} (N_v = {coverage['n_v']}): "
        f"final fraction {coverage['fraction']:.4f}, 95 % CI [{lo:.4f}, {hi:.4f}]"
    )
    ax.set_xlabel("trial")
    ax.set_ylabel("fraction of trials (-)")
    ymin = min(float(running.min()), coverage["confidence"]) - 0.002
    ax.set_ylim(max(0.0, ymin), 1.0008)
    ax.set_xlim(1, n)
    ax.legend(loc="lower right", fontsize=8, framealpha=0.95)
    ax.grid(alpha=0.3)
    fig.suptitle("TSP with 10 nodes: Theorem 2 bounds on the percentile tour's optimality gap\n"
                 "(cf. paper Fig. tsp_examples; I_1, the percentile tour and D fixed, "
                 "verification samples redrawn per trial)")
    return report.save_figure(fig, out_dir / "tsp.png")


def _panel(inst: dict[str, Any], confidence: float, config: TSPConfig,
           g: np.random.Generator) -> dict[str, Any]:
    """One scatter panel: ``n_bound_trials`` bounds at ``confidence`` (``epsilon = p``)."""
    n_v = inst["n_v"][confidence]
    gap = inst["gap"]
    b = _bounds(inst, n_v, config.n_bound_trials, g)
    return {
        "confidence": confidence,
        "n_v": n_v,
        "theorem_confidence": theorem_confidence(n_v, inst["p"]),
        "n_trials": config.n_bound_trials,
        "bounds": b,
        "n_at_or_above_gap": int(np.sum(b >= gap)),
        "fraction_at_or_above_gap": float(np.mean(b >= gap)),
        "median_bound_over_gap": float(np.median(b) / gap) if gap > 0 else None,
    }


def _coverage(inst: dict[str, Any], config: TSPConfig, g: np.random.Generator) -> dict[str, Any]:
    """The running-fraction experiment: ``n_coverage_trials`` bounds at the coverage level."""
    c_cov = config.coverage_confidence
    n_v_cov = inst["n_v"][c_cov]
    hits = _bounds(inst, n_v_cov, config.n_coverage_trials, g) >= inst["gap"]
    k = int(hits.sum())
    return {
        "confidence": c_cov,
        "n_v": n_v_cov,
        "n_trials": config.n_coverage_trials,
        "successes": k,
        "fraction": k / hits.size,
        "clopper_pearson_95": clopper_pearson(k, hits.size, 0.95),
        "theorem_lower_bound": theorem_confidence(n_v_cov, inst["p"]),
        "exact_success_probability": theorem_confidence(n_v_cov, inst["p_ge"]),
        "running_fraction": np.cumsum(hits) / np.arange(1, hits.size + 1),
    }


def run(
    out_dir: pathlib.Path, *, quick: bool = False, seed: int = 0, progress: bool = True
) -> dict[str, Any]:
    """Reproduce Fig. tsp_examples; write ``tsp.md``, ``tsp.json``, ``tsp.png`` to ``out_dir``.

    Returns the JSON-able numbers (see ``tsp.json``).
    """
    job, config = report.Job.start(out_dir, TARGET, TSPConfig, quick=quick, seed=seed)
    bar = reporting.progress(desc="tsp", total=len(STAGES), enabled=progress)
    bar.set_postfix_str(STAGES[0])
    inst = _instance(seed, config)
    if inst["p"] <= 0:
        raise ValueError(
            f"fairness (Assumption fairness) fails for seed={seed}: no tour has a variance above "
            f"the gap with subset_rule={config.subset_rule!r}, subset={config.subset}"
        )
    g_bounds, g_coverage, _ = inst["rngs"]
    bar.update()
    bar.set_postfix_str(STAGES[1])
    panels = [_panel(inst, c, config, g_bounds) for c in config.confidences]
    bar.update()
    bar.set_postfix_str(STAGES[2])
    coverage = _coverage(inst, config, g_coverage)
    bar.update()
    bar.set_postfix_str(STAGES[3])
    sweep_rows = _p_by_subset(inst, config)
    seeds = [_seed_summary(inst, config)]
    for s in reporting.progress(
        range(seed + 1, seed + 1 + config.n_extra_seeds), desc="tsp seeds", enabled=progress,
        total=config.n_extra_seeds,
    ):
        seeds.append(_seed_summary(_instance(s, config), config))
    bar.update()
    bar.close()
    fig_path = _figure(job.out_dir, inst["gap"], panels, coverage, coverage["running_fraction"],
                       inst["p"])
    data = _data(inst, config, panels, coverage, sweep_rows, seeds)
    data["figures"] = [fig_path.name]
    data["paper"] = PAPER_VALUES
    return job.finish(markdown=_markdown(data), data=data)


def _data(inst: dict[str, Any], config: TSPConfig, panels: list[dict[str, Any]],
          coverage: dict[str, Any], sweep_rows: list[dict[str, Any]],
          seeds: list[dict[str, Any]]) -> dict[str, Any]:
    """The numbers of ``tsp.json`` (without the figure list and the paper's values)."""
    res, enum, gap = inst["result"], inst["enum"], inst["gap"]
    j_star = enum.optimum_length
    n_eval = config.n_percentile + coverage["n_v"]
    return {
        "config": asdict(config),
        "instance": {
            "seed": inst["seed"],
            "n_nodes": config.n_nodes,
            "nodes": inst["nodes"],
            "space": f"Permutations({config.n_nodes}, fixed_first=0)",
            "n_tours_enumerated": int(enum.lengths.size),
            "n_orderings": math.factorial(config.n_nodes),
        },
        "optimum": {"length": j_star, "tour": enum.optimum_tour},
        "percentile": {
            "n_samples": res.n_samples,
            "length": res.cost,
            "tour": res.x,
            "ratio_to_optimum": res.cost / j_star,
            "gap": gap,
            "fraction_strictly_shorter": float(np.mean(enum.lengths < res.cost)),
            "confidence_99_9_percentile": theorem_confidence(res.n_samples, 1e-3),
        },
        "subset": {
            "rule": config.subset_rule,
            "fraction": config.subset,
            "size": int(inst["subset"].size),
            "max_cost_in_subset": float(inst["subset"].max()),
        },
        "p": inst["p"],
        "p_at_least": inst["p_ge"],
        "n_tours_variance_equal_gap": inst["n_ties"],
        "n_v": {str(c): inst["n_v"][c] for c in config.confidences},
        "bound_trials": panels,
        "coverage": coverage,
        "evaluated": {
            "n_evaluated": n_eval,
            "fraction_of_orderings": n_eval / math.factorial(config.n_nodes),
            "fraction_of_tours_node0_first": n_eval / enum.lengths.size,
        },
        "p_by_subset": sweep_rows,
        "seeds": seeds,
    }


def _seed_summary(inst: dict[str, Any], config: TSPConfig) -> dict[str, Any]:
    res, enum = inst["result"], inst["enum"]
    return {
        "seed": inst["seed"],
        "optimum": enum.optimum_length,
        "percentile_length": res.cost,
        "ratio_to_optimum": res.cost / enum.optimum_length,
        "gap": inst["gap"],
        "fraction_strictly_shorter": float(np.mean(enum.lengths < res.cost)),
        "p": inst["p"],
        "n_v": {str(c): inst["n_v"][c] for c in (*config.confidences,
                                                  config.coverage_confidence)},
    }


def _closest_subset(rows: list[dict[str, Any]], target: float) -> dict[str, Any]:
    return min(rows, key=lambda r: abs(math.log(max(r["p"], 1e-12) / target)))


def _main_table(d: dict[str, Any]) -> str:
    """Paper versus ours, quantity by quantity."""
    pv = PAPER_VALUES
    perc, cov, sub, ev = d["percentile"], d["coverage"], d["subset"], d["evaluated"]
    p07, p999 = d["bound_trials"]
    lo, hi = cov["clopper_pearson_95"]
    rows = [
        ("nodes", "10 (coordinates not published)",
         f"10 uniform in the unit square, seed {d['instance']['seed']}"),
        ("decision space", f"all 10! = {pv['n_orderings']:,} orderings",
         f"{d['instance']['n_tours_enumerated']:,} orderings with node 0 first "
         "(same tour-length law)"),
        ("N_p", pv["n_percentile"], perc["n_samples"]),
        ("percentile tour length / optimum", "<= 1.12", perc["ratio_to_optimum"]),
        ("tours strictly shorter than the percentile tour",
         "(claimed: 99.9 %-ile with 99 % confidence)",
         f"{100 * perc['fraction_strictly_shorter']:.4f} %"),
        ("subset D of I_1", "not stated (chi = 0.1 'most effective')",
         f"rule '{sub['rule']}', fraction {sub['fraction']}, |D| = {sub['size']}"),
        ("p (eq. min_prob), exact", pv["p"], d["p"]),
        ("N_v at confidence 0.7", pv["n_v"]["0.7"], p07["n_v"]),
        ("N_v at confidence 0.999", pv["n_v"]["0.999"], p999["n_v"]),
        ("bounds >= gap, 100 trials at 0.7", "most ('a few dip below')",
         f"{p07['n_at_or_above_gap']}/{p07['n_trials']}"),
        ("bounds >= gap, 100 trials at 0.999", "all", f"{p999['n_at_or_above_gap']}/"
         f"{p999['n_trials']}"),
        (f"running fraction after {cov['n_trials']} trials at 0.999",
         "converges to 0.999",
         f"{cov['fraction']:.4f} (95 % CP [{lo:.4f}, {hi:.4f}])"),
        ("exact success probability 1-(1-p)^N_v", "—", cov["exact_success_probability"]),
        ("tours evaluated (N_p + N_v)", pv["n_evaluated"], ev["n_evaluated"]),
        ("fraction of the 10! orderings evaluated", "< 0.14 %",
         f"{100 * ev['fraction_of_orderings']:.3f} %"),
    ]
    return reporting.markdown_table(["quantity", "paper", "ours"], rows)


def _sweep_table(d: dict[str, Any]) -> str:
    """``p`` and the ``N_v`` it needs, by subset fraction and rule."""
    fmt = reporting.fmt
    sweep_rows = []
    by_frac: dict[float, dict[str, dict[str, Any]]] = {}
    for r in d["p_by_subset"]:
        by_frac.setdefault(r["fraction"], {})[r["rule"]] = r
    for frac, rr in by_frac.items():
        rnd = rr["random"]
        rnd_s = fmt(rnd["p"]) if rnd["draws"] == 1 else (
            f"{fmt(rnd['p'])} [{fmt(rnd['p_min'])}, {fmt(rnd['p_max'])}]"
        )
        n_best = samples_needed(rr["best"]["p"], 0.999) if rr["best"]["p"] > 0 else "—"
        n_rnd = samples_needed(rnd["p"], 0.999) if rnd["p"] > 0 else "—"
        sweep_rows.append((frac, rr["best"]["size"], rr["best"]["p"], n_best, rnd_s, n_rnd))
    return reporting.markdown_table(
        ["chi", "|D|", "p, best", "N_v(0.999), best", "p, random (mean [min, max])",
         "N_v(0.999), random"],
        sweep_rows,
    )


def _seeds_table(d: dict[str, Any]) -> str:
    """The other instances' optimum, ``p`` and ``N_v``."""
    seed_rows = [
        (s["seed"], s["optimum"], s["ratio_to_optimum"], s["fraction_strictly_shorter"], s["p"],
         s["n_v"]["0.7"], s["n_v"]["0.999"])
        for s in d["seeds"]
    ]
    return reporting.markdown_table(
        ["seed", "J* (optimum)", "ratio", "fraction shorter", "p", "N_v(0.7)", "N_v(0.999)"],
        seed_rows,
    )


def _coverage_verdict(cov: dict[str, Any]) -> str:
    """Where the exact success probability lies with respect to the observed interval."""
    lo, hi = cov["clopper_pearson_95"]
    exact = cov["exact_success_probability"]
    if lo <= exact <= hi:
        return "contains the exact value: Theorem 2 holds here as predicted"
    if hi < exact:
        return "lies below the exact value: an unlucky run or an error (check the seed)"
    return "lies above the exact value (an unusually lucky run)"


def _markdown(d: dict[str, Any]) -> str:
    cfg = d["config"]
    perc, cov, sub, ev = d["percentile"], d["coverage"], d["subset"], d["evaluated"]
    p07, p999 = d["bound_trials"]
    lo, hi = cov["clopper_pearson_95"]
    main, sweep, seeds = _main_table(d), _sweep_table(d), _seeds_table(d)
    close = _closest_subset(d["p_by_subset"], PAPER_VALUES["p"])
    verdict = _coverage_verdict(cov)
    return f"""## Traveling salesman (Fig. tsp_examples, Theorem 2)

Setup as in paper Section IV-A: 10 nodes, closed tours, a percentile tour from N_p =
{cfg['n_percentile']} uniform tours (Theorem 1), the variance function V (eq. variance) on a
subset D of I_1, and N_v verification samples from eq. prob_bound_gap with epsilon = p. Tours are
drawn by `Permutations(10, fixed_first=0)`, uniform over the 9! orderings starting at node 0;
since a closed tour's length does not change under rotation and each tour has exactly 10
rotations among the paper's 10! orderings, this is the same tour-length distribution as the
paper's uniform law over 10! orderings. The exact optimum J* and the exact p are computed by
enumerating all {d['instance']['n_tours_enumerated']:,} tours. As in the paper, I_1, the
percentile tour and D are fixed across the trials; each trial redraws only the N_v verification
tours. D: subset rule **'{sub['rule']}'**, fraction {sub['fraction']} (|D| = {sub['size']}, the
lowest costs of I_1; the paper does not say how D was chosen).

{main}

![TSP bounds and running fraction](tsp.png)

*p for other choices of D on the same instance and I_1* (random: {cfg['n_random_subsets']} draws
of D; N_v is what eq. prob_bound_gap would then need at confidence 0.999):

{sweep}

*Other instances* (seeds {d['seeds'][0]['seed']}..{d['seeds'][-1]['seed']}, same rule for D):

{seeds}

**Where we differ from the paper, and why.**

- *The instance.* The paper's node coordinates are not published, so J*, the gap and p cannot
  match; our percentile tour is {perc['ratio_to_optimum']:.3f} times the optimum (paper: at most
  1.12), and {100 * perc['fraction_strictly_shorter']:.4f} % of all tours are strictly shorter
  (Theorem 1 with N_p = 5000 promises at most 0.1 % with confidence
  {perc['confidence_99_9_percentile']:.4f}).
- *p depends on D, which the paper does not specify.* With the best-10 % rule our p =
  {d['p']:.4f} is much larger than the paper's 0.1083, so far fewer verification samples are needed
  (N_v = {p07['n_v']} and {p999['n_v']} instead of 11 and 61) and the evaluated fraction is
  {100 * ev['fraction_of_orderings']:.3f} % of the 10! orderings (paper: 5061 tours, < 0.14 %).
  The table above shows that p is governed by the choice of D: the entry closest to the paper's
  p on our instance is rule '{close['rule']}' with chi = {close['fraction']} (p =
  {close['p']:.4f}); a random 10 % subset gives a p far below 0.1 (V is then small almost
  everywhere because D is spread over the whole cost range).
- *Coverage.* With epsilon = p, Theorem 2 promises success probability at least
  {cov['theorem_lower_bound']:.6f} at N_v = {cov['n_v']} (more than the nominal
  {cov['confidence']} because N_v is rounded up). The exact success probability on this instance
  is 1-(1-P[V >= gap])^N_v = {cov['exact_success_probability']:.6f}; it can only be larger,
  because the {d['n_tours_variance_equal_gap']} tour(s) whose V equals the gap exactly count as
  successes but not in p (with the best rule, min D = J(s*), so the optimal tour has V = J(s*) -
  J* exactly). The observed fraction {cov['fraction']:.4f} over {cov['n_trials']} trials has the
  95 % Clopper-Pearson interval [{lo:.4f}, {hi:.4f}], which {verdict}; the paper's curve likewise
  ends near 0.999 (its p and N_v differ, see above).
"""
