"""Plots of gap distributions with the certified bound (paper Fig. 4 analog).

* :func:`plot_gap_distribution` — one histogram with the bound and the empirical cutoff;
* :func:`plot_calibration` — per ``N_p``, the calibration gaps with the certified bound;
* :func:`plot_validation` — per certificate, the validation gaps, the bound, the empirical
  cutoff and the coverage ``P[gap <= bound]`` with its Clopper-Pearson interval;
* one page that summarises a calibration without its JSON is
  :func:`~nmpc_gap.calibration.summary_plot.plot_calibration_summary`.

Quantiles are :func:`~nmpc_gap.calibration.aggregate.gap_quantile` (numpy's
``method="higher"``), the definition of the certificates' ``gap_summary`` (``q99``), so the
plotted "99 %" line is the JSON's number. Matplotlib's object-oriented API only: functions take
``ax=`` / ``fig=`` and return the axes / figure; without one they build a standalone
:class:`matplotlib.figure.Figure` (Agg canvas, no pyplot, nothing is shown). Legends are placed
in headroom above the bars or outside the axes, never over the bars. Matplotlib is imported
inside the functions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from nmpc_gap.calibration.aggregate import QUANTILE_METHOD, gap_quantile

__all__ = ["plot_gap_distribution", "plot_validation", "plot_calibration", "new_figure",
           "quantile_label", "count_axis"]

_HEADROOM = 0.42
"""Share of a histogram's (log) height kept free of bars at the top, for the legend."""


def new_figure(figsize: tuple[float, float]) -> Any:
    """A standalone figure on an Agg canvas with constrained layout (no pyplot)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _figure(n_panels: int) -> tuple[Any, list[Any]]:
    fig = new_figure((4.8 * n_panels, 3.6))
    axes = fig.subplots(1, n_panels, squeeze=False)[0]
    return fig, list(axes)


def count_axis(axis: Any) -> None:
    """A log-scaled count axis labelled 1, 10, 100, ... (no minor labels like 6 x 10^0)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(base=10.0))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def quantile_label(epsilon: float) -> str:
    """Legend text of the empirical ``1 - epsilon`` quantile, naming its definition."""
    return f"empirical {100 * (1 - epsilon):.3g} % quantile (numpy '{QUANTILE_METHOD}')"


def plot_gap_distribution(
    gaps: Any,
    bound: float,
    *,
    cutoff: float | None = None,
    epsilon: float = 0.01,
    n_samples: int | None = None,
    ax: Any = None,
    bins: int = 60,
    xscale: str = "log",
    color: str = "tab:blue",
    title: str | None = None,
    units: str = "m",
) -> Any:
    """Histogram of ``gaps`` with the certified ``bound`` and the empirical cutoff as lines.

    Parameters
    ----------
    gaps : array_like
        Optimality gaps (in ``units``: metres of path for the arena); NaNs (failed
        environments) are dropped.
    bound : float
        The certified bound ``Gamma*_R`` (Theorem 3), drawn as a solid line.
    cutoff : float, optional
        Empirical ``1 - epsilon`` quantile; :func:`~nmpc_gap.calibration.aggregate.gap_quantile`
        of ``gaps`` if omitted. Dashed line.
    epsilon : float
        For the cutoff and the legend.
    n_samples : int, optional
        N_p, for the title.
    ax : matplotlib Axes, optional
        Where to draw; a new standalone figure otherwise.
    bins : int
        Number of histogram bins.
    xscale : {"log", "linear"}
        ``"log"`` (default) shows the bulk of small gaps, the bound and rare large gaps (an
        infeasible percentile solution has a gap near the infeasible cost 100) on one axis;
        gaps equal to 0 cannot be placed on it and are counted in the legend instead.
    units : str
        Units of the gaps in the labels (a certificate's ``units``: ``"m"`` for the arena).

    Returns
    -------
    matplotlib Axes
    """
    if xscale not in ("log", "linear"):
        raise ValueError(f"xscale must be 'log' or 'linear', got {xscale!r}")
    g = np.asarray(gaps, dtype=float)
    g = g[np.isfinite(g)]
    if ax is None:
        _, (ax,) = _figure(1)
    if cutoff is None and g.size:
        cutoff = float(gap_quantile(g, 1.0 - epsilon))
    hi = max(float(g.max()) if g.size else 0.0, bound, cutoff or 0.0) * 1.15 or 1e-3
    if xscale == "log":
        pos = g[g > 0]
        lo = min(float(pos.min()) if pos.size else 1e-6, bound if bound > 0 else 1.0,
                 cutoff if cutoff else 1.0) / 1.5
        edges = np.geomspace(max(lo, 1e-9), hi, bins + 1)
        n_zero = int(g.size - pos.size)
        label = f"gaps ({g.size}; {n_zero} equal to 0 not shown)"
        counts, _, _ = ax.hist(pos, bins=edges, color=color, alpha=0.75, label=label)
        ax.set_xscale("log")
    else:
        counts, _, _ = ax.hist(g, bins=np.linspace(0.0, hi, bins + 1), color=color, alpha=0.75,
                               label=f"gaps ({g.size})")
    # headroom: the bars stay in the lower part of the (log) height, the legend above them
    # (limits first: a histogram without positive counts then still has a valid log axis)
    top = max(float(np.max(counts)) if np.size(counts) else 1.0, 1.0)
    bottom = 0.7
    ax.set_ylim(bottom, bottom * (top / bottom) ** (1.0 / (1.0 - _HEADROOM)))
    ax.set_yscale("log")
    count_axis(ax.yaxis)
    ax.axvline(bound, color="tab:red", lw=2, label=f"certified bound {bound:.4g} {units}")
    if cutoff is not None:
        ax.axvline(cutoff, color="k", ls="--", lw=1.5,
                   label=f"{quantile_label(epsilon)} {cutoff:.4g} {units}")
    ax.set_xlabel(f"optimality gap J(s*) - J* [{units}]")
    ax.set_ylabel("environments")
    ax.set_title(title or (f"N_p = {n_samples}" if n_samples is not None else "gap distribution"),
                 fontsize="medium")
    ax.legend(fontsize="x-small", loc="upper left", framealpha=0.9)
    return ax


def _coverage_panel(ax: Any, result: Any) -> None:
    """``P[gap <= bound]`` with its Clopper-Pearson interval against ``1 - epsilon``."""
    frac, (lo, hi) = result.fraction_under, result.interval
    target = 1.0 - result.epsilon
    if math.isfinite(frac):
        ax.errorbar([frac], [0.0], xerr=[[frac - lo], [hi - frac]], fmt="o", color="tab:blue",
                    capsize=6, lw=2, label=f"P[gap <= bound] = {frac:.4f}, "
                    f"{100 * result.interval_level:.3g} % Clopper-Pearson [{lo:.4f}, {hi:.4f}]")
    ax.axvline(target, color="tab:red", ls="--", lw=1.5,
               label=f"1 - epsilon = {target:.4g} (Theorem 3: P >= 1 - epsilon)")
    left = min(lo, target)
    ax.set_xlim(max(0.0, left - 0.3 * (1.0 - left) - 1e-3), 1.0 + 0.05 * (1.0 - left) + 1e-4)
    ax.set_ylim(-1.0, 1.0)
    ax.set_yticks([])
    ax.set_xlabel("share of validation gaps at or under the certified bound")
    verdict = ("consistent with the certificate" if result.consistent
               else "the interval lies below 1 - epsilon: certificate REFUTED")
    ax.set_title(f"coverage: {verdict}", fontsize="small")
    ax.legend(fontsize="x-small", loc="upper center", bbox_to_anchor=(0.5, -0.55), ncol=1,
              frameon=False)


def plot_validation(results: Any, *, fig: Any = None) -> Any:
    """Per certificate (a column each): the validation gaps with the certified bound and the
    empirical cutoff (Fig. 4 analog), and below them the coverage with its interval.

    ``results`` is a :class:`~nmpc_gap.calibration.validation.ValidationResult` or a sequence of
    them (sorted by ``N_p``). Draws into ``fig`` (a new standalone figure by default) and
    returns it.
    """
    res = [results] if hasattr(results, "n_samples") else list(results)
    if not res:
        raise ValueError("results must hold at least one ValidationResult, got none")
    res = sorted(res, key=lambda r: r.n_samples)
    if fig is None:
        fig = new_figure((max(6.0, 5.2 * len(res)), 5.2))
    grid = fig.add_gridspec(2, len(res), height_ratios=(3.0, 1.0))
    for j, r in enumerate(res):
        top, bottom = fig.add_subplot(grid[0, j]), fig.add_subplot(grid[1, j])
        cover = "covers" if r.bound_covers_cutoff else "does NOT cover"
        plot_gap_distribution(r.gaps, r.bound, cutoff=r.cutoff, epsilon=r.epsilon,
                              n_samples=r.n_samples, ax=top, units=r.units,
                              title=f"N_p = {r.n_samples}: {r.n_environments} validation "
                                    f"environments\nthe bound {cover} the cutoff")
        _coverage_panel(bottom, r)
    fig.suptitle("Theorem 3 certificate checked on fresh environments", fontsize="medium")
    return fig


def plot_calibration(run: Any, *, axes: Sequence[Any] | None = None) -> Any:
    """Per N_p, the calibration gaps with the certified bound (the maximum) and their empirical
    ``1 - epsilon`` quantile (the certificate's ``gap_summary`` ``q99`` at epsilon = 0.01).

    ``run`` is a :class:`~nmpc_gap.calibration.run.CalibrationRun`. Returns the figure.
    """
    nps = list(run.spec.n_samples)
    gaps = run.gaps()
    if axes is None:
        fig, axes = _figure(len(nps))
    else:
        fig = axes[0].figure
    for k, (ax, n) in enumerate(zip(axes, nps, strict=False)):
        cert = run.certificates[n]
        plot_gap_distribution(gaps[k], cert.bound, epsilon=cert.epsilon, n_samples=n, ax=ax,
                              color="tab:green", units=cert.units,
                              title=f"N_p = {n}: R = {cert.n_environments} calibration "
                                    "environments")
    return fig
