"""Subset study: the baseline probability ``p`` versus the size of ``D`` (paper Fig. changing_V).

Paper Section IV-B: 2-D Rastrigin (eq. rastigrin_example) on ``[-5.12, 5.12]^2``, a percentile
solution from ``N_p = 100`` samples (Theorem 1), and variance functions (eq. variance) built
from subsets ``D`` of ``I_1`` that hold a fraction ``chi`` of its elements, ``chi`` in
``{1, 0.5, 0.25, 0.1, 0.05}``. For each ``chi`` the decisions whose variance exceeds the
percentile solution's true gap are shown in orange and ``p`` (eq. min_prob) is their area
fraction. The paper's claim: ``p`` grows as ``chi`` shrinks, because for ``D_1 ⊂ D_2`` the
minimum in eq. variance is over fewer points, so ``V_1 >= V_2`` everywhere.

Which elements of ``I_1`` go into ``D`` for ``chi < 1`` is not stated in the paper. We use
``subset_rule="best"`` (the ``ceil(chi N_p)`` lowest costs) for the figure's main row: these
subsets are nested, so ``p`` is non-decreasing as ``chi`` decreases by construction. The
``"random"`` rule (uniform subsets of the same size, not nested) is reported too, averaged over
several draws, with its first draw shown in the second row of the figure.

``p`` is measured on a dense grid of cell centres (default ``1000 x 1000``), i.e. as the area
fraction of the orange region up to the grid resolution.
"""

from __future__ import annotations

import pathlib
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from nmpc_gap import reporting
from nmpc_gap.certify.percentile import percentile_minimize
from nmpc_gap.certify.sample_size import samples_needed
from nmpc_gap.certify.subsets import subset_costs, variance
from nmpc_gap.experiments import report
from nmpc_gap.experiments.functions import get_benchmark

__all__ = ["SubsetConfig", "grid_points", "run"]

TARGET = "subset"


@dataclass(frozen=True)
class SubsetConfig:
    """Parameters of the subset study (defaults are the paper's)."""

    function: str = "rastrigin2"
    """Benchmark from :mod:`nmpc_gap.experiments.functions` (must be 2-D)."""
    n_percentile: int = 100
    """``N_p``."""
    fractions: tuple[float, ...] = (1.0, 0.5, 0.25, 0.1, 0.05)
    """Subset fractions ``chi`` (one panel each)."""
    grid: int = 1000
    """Grid points per axis for measuring ``p``."""
    n_random_draws: int = 20
    """Draws of ``D`` averaged for the ``"random"`` rule."""

    @classmethod
    def quick(cls) -> SubsetConfig:
        """The test-suite version (a coarser grid, fewer random draws)."""
        return cls(grid=250, n_random_draws=4)


def grid_points(low: np.ndarray, high: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Cell centres of an ``n x n`` grid over the box ``[low, high]``.

    Returns ``(points, axes)``: ``points`` is ``(n*n, 2)`` in row-major order (``x_2`` slow,
    ``x_1`` fast, so ``values.reshape(n, n)`` is an image with ``x_1`` along columns) and
    ``axes`` is ``(2, n)``, the centre coordinates along each axis.
    """
    low = np.asarray(low, dtype=float)
    high = np.asarray(high, dtype=float)
    ax = low[:, None] + (np.arange(n) + 0.5)[None, :] * ((high - low) / n)[:, None]
    x1, x2 = np.meshgrid(ax[0], ax[1])
    return np.column_stack([x1.ravel(), x2.ravel()]), ax


def _members(costs: np.ndarray, subset: np.ndarray) -> np.ndarray:
    """Indices of the ``I_1`` elements whose costs form ``D`` (for plotting)."""
    return np.flatnonzero(np.isin(costs, subset))


def _figure(
    out_dir: pathlib.Path,
    config: SubsetConfig,
    f: Any,
    res: Any,
    rows: list[dict[str, Any]],
    masks: dict[tuple[str, float], np.ndarray],
    members: dict[tuple[str, float], np.ndarray],
) -> pathlib.Path:
    from matplotlib.colors import ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    n_cols = len(config.fractions)
    fig, axes = report.new_figure((3.6 * n_cols, 8.4), 2, n_cols, sharex=True, sharey=True)
    cmap = ListedColormap(["#ececec", "#ff8c00"])
    lo, hi = f.space.low, f.space.high
    extent = (lo[0], hi[0], lo[1], hi[1])
    by = {r["fraction"]: r for r in rows}
    for r_i, rule in enumerate(("best", "random")):
        for c_i, chi in enumerate(config.fractions):
            ax = axes[r_i, c_i]
            ax.imshow(masks[(rule, chi)], origin="lower", extent=extent, cmap=cmap, vmin=0,
                      vmax=1, interpolation="nearest", aspect="equal")
            ax.scatter(res.samples[:, 0], res.samples[:, 1], s=6, color="0.35", lw=0)
            d_idx = members[(rule, chi)]
            ax.scatter(res.samples[d_idx, 0], res.samples[d_idx, 1], s=22, facecolors="none",
                       edgecolors="black", lw=0.9)
            ax.plot(*res.x, marker="*", ms=12, color="tab:blue", mec="white", mew=0.6)
            ax.plot(*f.minimizer, marker="+", ms=11, color="black", mew=1.6)
            row = by[chi]
            p = row["p_best"] if rule == "best" else row["p_random_draws"][0]
            note = "" if rule == "best" else " (this draw)"
            ax.set_title(f"chi = {chi:g} (|D| = {row['size']}): p = {p:.4f}{note}",
                         fontsize=10)
            if r_i == 1:
                ax.set_xlabel("x_1 (-)")
            if c_i == 0:
                ax.set_ylabel(f"subset rule '{rule}'\nx_2 (-)")
    handles = [
        Patch(facecolor="#ff8c00", label="V(x) > gap of the percentile solution"),
        Patch(facecolor="#ececec", label="V(x) <= gap"),
        Line2D([], [], ls="", marker="o", ms=3, color="0.35",
               label=f"I_1 ({res.n_samples} samples)"),
        Line2D([], [], ls="", marker="o", ms=5, mfc="none", mec="black",
               label="D (subset of I_1)"),
        Line2D([], [], ls="", marker="*", ms=10, color="tab:blue", label="percentile solution"),
        Line2D([], [], ls="", marker="+", ms=9, mew=1.6, color="black",
               label="global minimum (0, 0)"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=6, fontsize=9)
    gap = res.cost - f.minimum
    fig.suptitle(
        f"2-D Rastrigin, N_p = {res.n_samples}, true gap of the percentile solution = {gap:.3f}: "
        "decisions whose variance exceeds the gap (orange), p = their area fraction\n"
        "(cf. paper Fig. changing_V; top row: D = the best chi of I_1, bottom row: one random "
        "subset of the same size)",
        fontsize=11,
    )
    return report.save_figure(fig, out_dir / "subset.png")


def run(
    out_dir: pathlib.Path, *, quick: bool = False, seed: int = 0, progress: bool = True
) -> dict[str, Any]:
    """Reproduce Fig. changing_V; write ``subset.md/.json/.png`` to ``out_dir``."""
    job, config = report.Job.start(out_dir, TARGET, SubsetConfig, quick=quick, seed=seed)
    f = get_benchmark(config.function)
    if f.dim != 2:
        raise ValueError(f"function must be 2-D for the subset study, got {f.name} ({f.dim}-D)")
    g_percentile, g_random = report.spawn_generators([seed, report.stream_key(TARGET)], 2)
    res = percentile_minimize(f.cost, f.space, config.n_percentile, rng=g_percentile)
    gap = res.cost - f.minimum
    points, _ = grid_points(f.space.low, f.space.high, config.grid)
    grid_costs = f.cost(points)
    shape = (config.grid, config.grid)

    rows: list[dict[str, Any]] = []
    masks: dict[tuple[str, float], np.ndarray] = {}
    members: dict[tuple[str, float], np.ndarray] = {}
    for chi in reporting.progress(config.fractions, desc="subset", enabled=progress,
                                  total=len(config.fractions)):
        d_best = subset_costs(res.costs, chi, "best")
        above = variance(grid_costs, d_best) > gap
        masks[("best", chi)] = above.reshape(shape)
        members[("best", chi)] = _members(res.costs, d_best)
        p_best = float(above.mean())
        p_rand = []
        for draw in range(config.n_random_draws):  # loop over draws; each is vectorised
            d_rand = subset_costs(res.costs, chi, "random", g_random)
            above_r = variance(grid_costs, d_rand) > gap
            p_rand.append(float(above_r.mean()))
            if draw == 0:
                masks[("random", chi)] = above_r.reshape(shape)
                members[("random", chi)] = _members(res.costs, d_rand)
        rows.append(
            {
                "fraction": chi,
                "size": int(d_best.size),
                "p_best": p_best,
                "n_v_0999_best": samples_needed(p_best, 0.999) if p_best > 0 else None,
                "p_random_mean": float(np.mean(p_rand)),
                "p_random_min": float(np.min(p_rand)),
                "p_random_max": float(np.max(p_rand)),
                "p_random_draws": p_rand,
            }
        )
    p_seq = [r["p_best"] for r in rows]
    rnd_seq = [r["p_random_mean"] for r in rows]
    fig_path = _figure(job.out_dir, config, f, res, rows, masks, members)
    data = {
        "config": asdict(config),
        "function": {"name": f.name, "domain": [f.space.low, f.space.high],
                     "minimum": f.minimum, "minimizer": f.minimizer},
        "percentile": {"n_samples": res.n_samples, "x": res.x, "cost": res.cost, "gap": gap},
        "grid": {"points_per_axis": config.grid, "n_points": int(grid_costs.size)},
        "subset_rule_figure": "best",
        "rows": rows,
        "p_best_nondecreasing_as_chi_decreases": bool(np.all(np.diff(p_seq) >= 0)),
        "p_random_mean_nondecreasing_as_chi_decreases": bool(np.all(np.diff(rnd_seq) >= 0)),
        "figures": [fig_path.name],
        "paper": {"claim": "p increases as chi decreases", "n_percentile": 100,
                  "fractions": [1, 0.5, 0.25, 0.1, 0.05],
                  "p_values": "given only in the figure titles, not in the text"},
    }
    return job.finish(markdown=_markdown(data, config), data=data)


def _markdown(d: dict[str, Any], config: SubsetConfig) -> str:
    rows = d["rows"]
    table = reporting.markdown_table(
        ["chi", "|D|", "p, best (figure)", "N_v(0.999) for that p",
         f"p, random (mean [min, max] of {config.n_random_draws} draws)", "paper"],
        [
            (r["fraction"], r["size"], f"{r['p_best']:.4f}",
             r["n_v_0999_best"] if r["n_v_0999_best"] is not None else "— (p = 0)",
             f"{r['p_random_mean']:.4f} [{r['p_random_min']:.4f}, {r['p_random_max']:.4f}]",
             "p grows as chi shrinks" if i == 0 else "")
            for i, r in enumerate(rows)
        ],
    )
    first, last = rows[0], rows[-1]
    mono = d["p_best_nondecreasing_as_chi_decreases"]
    mono_r = d["p_random_mean_nondecreasing_as_chi_decreases"]
    perc = d["percentile"]
    fair = (
        f"With D = I_1 (chi = 1) p = {first['p_best']:.4f}"
        + (": Assumption fairness fails (no decision has a variance above the gap), so Theorem 2 "
           "cannot be used with the full information set, which is the paper's reason for "
           "using a subset." if first["p_best"] == 0 else
           f", so Theorem 2 would need N_v = {first['n_v_0999_best']} samples at confidence "
           f"0.999, against {last['n_v_0999_best']} at chi = {last['fraction']:g}.")
    )
    return f"""## Subset study (Fig. changing_V)

Setup as in paper Section IV-B: 2-D Rastrigin on [-5.12, 5.12]^2, a percentile solution from
N_p = {perc['n_samples']} uniform samples (cost {perc['cost']:.4f}, which is also its true gap
since J* = 0), and the variance function on subsets D of I_1 holding a fraction chi of its
elements. p (eq. min_prob) is the area fraction of decisions whose variance exceeds the gap,
measured on a {config.grid} x {config.grid} grid of cell centres. The paper does not say which
elements form D for chi < 1; the figure's top row (and the column "p, best") uses the
ceil(chi N_p) lowest costs (`subset_rule="best"`), the bottom row one uniform random subset of
the same size (`"random"`).

{table}

![p versus the subset fraction chi](subset.png)

**Where we differ from the paper, and why.**

- *The claim holds.* With the best rule p is {'non-decreasing' if mono else 'NOT monotone'} as
  chi decreases ({first['p_best']:.4f} at chi = 1 to {last['p_best']:.4f} at chi =
  {last['fraction']:g}); this is guaranteed for nested subsets, since a minimum over fewer points
  of I_1 can only be larger. The random-rule means are
  {'also non-decreasing' if mono_r else 'not monotone'}: random subsets of different sizes are
  not nested, so the claim holds for them only on average.
- *Numbers.* The paper gives its p values only in the figure titles (not in the text) and its
  I_1 is not published, so we can compare only the trend. {fair}
- *Subset rule.* The best rule puts all of D at the low end of the cost range, so V is large
  wherever J is far above the best samples (most of the domain for chi <= 0.1); a random D of the
  same size is spread over the whole range and leaves much smaller orange regions.
"""
