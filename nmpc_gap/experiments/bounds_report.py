"""The write-up of ``nmpc-gap reproduce bounds``: ``bounds.md`` and ``bounds.png``."""

from __future__ import annotations

import math
import pathlib
from typing import Any

from nmpc_gap import reporting
from nmpc_gap.experiments import report
from nmpc_gap.experiments.bounds_setup import BOUNDS, BoundsConfig, nominal, thm2_confidence

__all__ = ["figure", "markdown"]


def _cell(row: dict[str, Any]) -> str:
    mark = " ✓" if row["valid"] and row["tight"] else ""
    t = row["tightness_median"]
    ts = "∞" if not math.isfinite(t) else (f"{t:.3g}x" if t < 1e4 else f"{t:.2e}x")
    warn = "" if row["valid"] else " ✗"
    return f"{100 * row['coverage']:.1f} % / {ts}{mark}{warn}"


def figure(out_dir: pathlib.Path, results: list[dict[str, Any]],
           config: BoundsConfig) -> pathlib.Path:
    """``bounds.png``: coverage against tightness, one marker per problem and bound."""
    fig, axes = report.new_figure((10.0, 6.0))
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
    ax.axhline(100 * thm2_confidence(config), color="k", ls="--", lw=1,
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
    return report.save_figure(fig, out_dir / "bounds.png")


def _main_table(results: list[dict[str, Any]], config: BoundsConfig) -> str:
    """Coverage / tightness of every bound on every problem."""
    main_rows = []
    for spec in BOUNDS:
        level = nominal(spec, config)
        main_rows.append([spec.label, f"{level:.3f}{'*' if spec.kind == 'evt' else ''}",
                          *[_cell(r["bounds"][spec.key]) for r in results]])
    return reporting.markdown_table(["bound", "nominal", *[r["label"] for r in results]],
                                    main_rows)


def _detail_table(results: list[dict[str, Any]]) -> str:
    """Coverage intervals, tightness quantiles and the fairness diagnostic per bound."""
    fmt = reporting.fmt
    detail_rows = []
    for r in results:
        for spec in BOUNDS:
            b = r["bounds"][spec.key]
            lo, hi = b["clopper_pearson_95"]
            q10, q90 = b["tightness_q10_q90"]
            detail_rows.append([
                r["label"], spec.label, f"{b['coverage']:.4f} [{lo:.4f}, {hi:.4f}]",
                b["tightness_median"], f"[{fmt(q10, 3)}, {fmt(q90, 3)}]",
                b.get("p_hat_median"), _pct(b.get("fairness_warned")),
                _pct(b.get("coverage_when_supported")), _pct(b.get("coverage_when_warned")),
            ])
    return reporting.markdown_table(
        ["problem", "bound", "coverage [95 % CI]", "median bound/gap", "q10-q90",
         "median p̂", "fairness warned", "coverage if not warned", "coverage if warned"],
        detail_rows)


def _repeated_table(repeated: list[dict[str, Any]], config: BoundsConfig) -> str:
    """Theorem 3, Wilks and the mean-gap bounds against the pool's truth."""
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
    return reporting.markdown_table(
        ["problem", "bound", "nominal", "coverage [95 % CI]", "truth", "median bound",
         "median bound/truth", f"valid & < {config.tightness_target:g}x"], rep_rows)


def _sweep(results: list[dict[str, Any]], config: BoundsConfig) -> tuple[str, str]:
    """The EVT ``k`` sensitivity table and its one-line verdict."""
    sweep_rows = []
    for r in results:
        for tail in ("smooth", "conservative"):
            cells = {row["k"]: row for row in r.get("evt_k_sweep", []) if row["tail"] == tail}
            if cells:
                sweep_rows.append([r["label"], "dim/2" if tail == "smooth" else "dim",
                                   *[_cell(cells[k]) for k in config.evt_k_sweep]])
    sweep = reporting.markdown_table(
        ["problem", "alpha", *[f"k = {k}" for k in config.evt_k_sweep]], sweep_rows)
    some_k = [r["label"] for r in results
              if any(row["valid"] and row["tight"] for row in r.get("evt_k_sweep", []))]
    no_k = [r["label"] for r in results
            if r.get("evt_k_sweep") and r["label"] not in some_k]
    return sweep, (f"Some (alpha, k) is valid and under {config.tightness_target:g}x on: "
                   f"{_list(some_k)}; none is on: {_list(no_k)}.")


def markdown(results: list[dict[str, Any]], repeated: list[dict[str, Any]],
             notes: list[str], config: BoundsConfig) -> str:
    """``bounds.md``: the tables, the verdicts and the notes."""
    main, detail = _main_table(results, config), _detail_table(results)
    rep = _repeated_table(repeated, config)
    verdict = _verdict(results, config.tightness_target)
    sweep, sweep_verdict = _sweep(results, config)
    note_lines = "\n".join(f"- {n}" for n in notes) if notes else "- none"
    wr = repeated[0]["wilks_rank"] if repeated else "r"
    return f"""## Gap bounds side by side: coverage and tightness

Beyond the paper: every bound the package offers, on the *same* percentile solutions (N_p =
{config.n_percentile}, {config.n_trials} independent trials per problem). **Coverage** is the
fraction of trials whose bound is at least the true gap J(s*) - J* (known minima; the TSP
optimum by enumeration), **tightness** the median over trials of bound / true gap. Budget: the
Theorem 2 rows draw N_v = {config.n_verify} fresh samples (epsilon = {config.epsilon}, nominal
{thm2_confidence(config):.3f}); the pooled EVT rows use the same {config.n_verify} fresh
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
