"""Plots of gap distributions with the certified bound (paper Fig. 4 analog).

Matplotlib's object-oriented API only: functions take ``ax=`` (or ``axes=``) and return the
axes / figure; without one they build a standalone :class:`matplotlib.figure.Figure` (Agg
canvas, no pyplot, nothing is shown). Matplotlib is imported inside the functions.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["plot_gap_distribution", "plot_validation", "plot_calibration"]


def _figure(n_panels: int) -> tuple[Any, list[Any]]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.2 * n_panels, 3.4), layout="constrained")
    axes = fig.subplots(1, n_panels, squeeze=False)[0]
    return fig, list(axes)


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
) -> Any:
    """Histogram of ``gaps`` with the certified ``bound`` and the empirical cutoff as lines.

    Parameters
    ----------
    gaps : array_like
        Optimality gaps (metres of path); NaNs (failed environments) are dropped.
    bound : float
        The certified bound ``Gamma*_R`` (Theorem 3), drawn as a solid line.
    cutoff : float, optional
        Empirical ``1 - epsilon`` quantile; computed from ``gaps`` if omitted. Dashed line.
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
        cutoff = float(np.quantile(g, 1.0 - epsilon, method="higher"))
    hi = max(float(g.max()) if g.size else 0.0, bound, cutoff or 0.0) * 1.15 or 1e-3
    if xscale == "log":
        pos = g[g > 0]
        lo = min(float(pos.min()) if pos.size else 1e-6, bound if bound > 0 else 1.0,
                 cutoff if cutoff else 1.0) / 1.5
        edges = np.geomspace(max(lo, 1e-9), hi, bins + 1)
        n_zero = int(g.size - pos.size)
        label = f"gaps ({g.size}; {n_zero} equal to 0 not shown)"
        ax.hist(pos, bins=edges, color=color, alpha=0.75, label=label)
        ax.set_xscale("log")
    else:
        ax.hist(g, bins=np.linspace(0.0, hi, bins + 1), color=color, alpha=0.75,
                label=f"gaps ({g.size})")
    ax.set_yscale("log")
    ax.axvline(bound, color="tab:red", lw=2, label=f"certified bound {bound:.4f} m")
    if cutoff is not None:
        ax.axvline(cutoff, color="k", ls="--", lw=1.5,
                   label=f"empirical {100 * (1 - epsilon):.3g} % cutoff {cutoff:.4f} m")
    ax.set_xlabel("optimality gap J(s*) - J* (m)")
    ax.set_ylabel("environments")
    ax.set_title(title or (f"N_p = {n_samples}" if n_samples is not None else "gap distribution"))
    ax.legend(fontsize="x-small", loc="upper left")
    return ax


def plot_validation(results: Sequence[Any], *, axes: Sequence[Any] | None = None) -> Any:
    """Fig. 4 analog: one panel per N_p of validation gaps, certified bound and 99 % cutoff.

    ``results`` are :class:`~nmpc_gap.calibration.validation.ValidationResult` objects. Returns the
    figure (``axes[0].figure`` when ``axes`` are given).
    """
    res = sorted(results, key=lambda r: r.n_samples)
    if axes is None:
        fig, axes = _figure(len(res))
    else:
        fig = axes[0].figure
    for ax, r in zip(axes, res, strict=False):
        plot_gap_distribution(r.gaps, r.bound, cutoff=r.cutoff, epsilon=r.epsilon,
                              n_samples=r.n_samples, ax=ax,
                              title=f"N_p = {r.n_samples}: {r.n_environments} validation "
                                    f"environments")
    return fig


def plot_calibration(run: Any, *, axes: Sequence[Any] | None = None) -> Any:
    """Per N_p, the calibration gaps with the certified bound (the maximum) and their 99 % point.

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
                              color="tab:green",
                              title=f"N_p = {n}: R = {cert.n_environments} calibration "
                                    "environments")
    return fig
