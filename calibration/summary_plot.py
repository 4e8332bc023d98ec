"""One page that summarises a calibration run (:func:`plot_calibration_summary`).

Readable without the JSON: the certificates (bound, confidence, gap statistics) as a table, the
gap distributions with their bounds, the bound against its rank (the k-th largest gap certifies
with confidence ``P[Bin(R, epsilon) >= k]``, Theorem 3's rank-k form,
:meth:`nmpc_gap.RepeatedGapCertificate.from_gaps`), the reference-quality figures and the timing.
A standalone :class:`matplotlib.figure.Figure` (Agg canvas, no pyplot); matplotlib is imported
inside the functions.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nmpc_gap.calibration.aggregate import DENSE_THRESHOLD, QUANTILE_METHOD, gap_quantile
from nmpc_gap.calibration.plots import count_axis, new_figure, quantile_label
from nmpc_gap.certify.repeated import RepeatedGapCertificate

__all__ = ["plot_calibration_summary", "bounds_by_rank"]

_COLORS = ("tab:green", "tab:blue", "tab:purple", "tab:orange", "tab:brown", "tab:cyan")


def bounds_by_rank(gaps: Any, epsilon: float, max_rank: int = 20
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(ranks, bounds, confidences)``: the k-th largest gap for ``k = 1..max_rank`` and the
    confidence each certifies ``P[gap <= bound] >= 1 - epsilon`` with (Theorem 3, rank k)."""
    g = np.asarray(gaps, dtype=float)
    g = g[np.isfinite(g)]
    ranks = np.arange(1, min(int(max_rank), g.size) + 1)
    certs = [RepeatedGapCertificate.from_gaps(g, epsilon, rank=int(k)) for k in ranks]
    return (ranks, np.array([c.bound for c in certs]), np.array([c.confidence for c in certs]))


def _table(ax: Any, rows: list[list[str]], columns: list[str], title: str,
           fontsize: float = 8.0, first: float | None = None) -> None:
    """A table filling the width of ``ax`` (the first column ``first`` of it, if given)."""
    ax.set_axis_off()
    n = len(columns)
    widths = [1.0 / n] * n if first is None else [first] + [(1.0 - first) / (n - 1)] * (n - 1)
    table = ax.table(cellText=rows, colLabels=columns, loc="upper center", cellLoc="center",
                     colLoc="center", colWidths=widths)
    table.auto_set_font_size(False)
    table.set_fontsize(fontsize)
    table.scale(1.0, 1.3)
    for (r, _), cell in table.get_celld().items():
        cell.set_edgecolor("#b0b0b0")
        if r == 0:
            cell.set_facecolor("#eeeeee")
    ax.set_title(title, fontsize="medium", loc="left")


def _units(run: Any) -> str:
    """The units of the run's gaps (its certificates' ``units``: ``"m"`` for the arena)."""
    return next(iter(run.certificates.values())).units


def _certificate_rows(run: Any) -> tuple[list[list[str]], list[str]]:
    u = _units(run)
    columns = ["N_p", f"bound [{u}]", "P >= 1 - eps", "confidence", "R (failed)", f"mean [{u}]",
               f"median [{u}]", f"q99 [{u}]", f"max [{u}]", "gaps = 0"]
    rows = []
    for n in run.spec.n_samples:
        c = run.certificates[n]
        s = c.gap_summary
        rows.append([str(n), f"{c.bound:.4g}", f"{1 - c.epsilon:.3g}", f"{c.confidence:.4f}",
                     f"{c.n_environments} ({c.failures})",
                     *(f"{s[k]:.3g}" if s.get(k) is not None else "-"
                       for k in ("mean", "median", "q99", "max")),
                     str(s.get("n_zero", "-"))])
    return rows, columns


def _reference_rows(run: Any) -> tuple[list[list[str]], list[str]]:
    columns = ["", *(f"N_p = {n}" for n in run.spec.n_samples)]
    refs = [run.certificates[n].reference for n in run.spec.n_samples]
    u = _units(run)
    threshold = f"{DENSE_THRESHOLD:g} {u}" + (" (0.1 mm)" if u == "m" else "")

    def row(name: str, fmt: Any) -> list[str]:
        cells = []
        for ref in refs:
            try:
                cells.append(fmt(ref))
            except (KeyError, TypeError, ValueError):
                cells.append("-")
        return [name, *cells]

    def dense(ref: dict[str, Any]) -> str:
        d = ref["dense_check"]
        return f"{d['beaten_count']} / {d['n_checked']}" if d["n_checked"] else "not run"

    def dense_upper(ref: dict[str, Any]) -> str:
        d = ref["dense_check"]
        return f"{100 * d['beaten_fraction_upper95']:.2g} %" if d["n_checked"] else "-"

    sources = sorted({k for ref in refs for k in ref.get("source_counts", {})})
    solver = [
        row("IPOPT runs / not converged",
            lambda r: f"{r['ipopt']['solves']} / {r['ipopt']['failures']}"),
        row(f"  not converged, within {threshold} of J*",
            lambda r: str(r["ipopt"]["failures_ending_within_0.1mm_of_reference"])),
        row("IPOPT beat best sample",
            lambda r: f"{100 * r['ipopt']['beat_best_sample_fraction']:.1f} %"),
    ] if all("ipopt" in ref for ref in refs) else [  # a family's default reference: scipy
        row("polish runs / converged",
            lambda r: f"{r['polish']['runs']} / {r['polish']['converged']}"),
    ]
    rows = [
        row("search beat best uniform sample", lambda r: f"{100 * r['improved_fraction']:.1f} %"),
        row(f"improvement mean / max [{u}]",
            lambda r: f"{r['improvement_mean']:.2g} / {r['improvement_max']:.2g}"),
        *solver,
        row(f"dense check beat J* by > {threshold}", dense),
        row("  its 95 % upper limit (target < 1 %)", dense_upper),
        row("percentile solution beat search",
            lambda r: str(r["percentile_beat_search"]["count"])),
        row("J* found by " + " / ".join(sources),
            lambda r: " / ".join(str(r["source_counts"].get(k, 0)) for k in sources)),
    ]
    return rows, columns


def _gaps_panel(ax: Any, run: Any) -> None:
    gaps = run.gaps()
    u = _units(run)
    finite = gaps[np.isfinite(gaps)]
    pos = finite[finite > 0]
    bounds = [run.certificates[n].bound for n in run.spec.n_samples]
    lo = max(float(pos.min()) if pos.size else 1e-6, 1e-9) / 1.5
    hi = max(float(finite.max()) if finite.size else 1e-3, *bounds) * 1.3
    edges = np.geomspace(lo, max(hi, 10 * lo), 40)  # every gap 0: hi would be 0
    top = 1.0
    for k, n in enumerate(run.spec.n_samples):
        c = run.certificates[n]
        colour = _COLORS[k % len(_COLORS)]
        g = gaps[k][np.isfinite(gaps[k])]
        counts, _, _ = ax.hist(g[g > 0], bins=edges, histtype="step", lw=1.6, color=colour,
                               label=f"N_p = {n}: {g.size} gaps ({int(np.sum(g == 0))} = 0 "
                                     "not shown)")
        top = max(top, float(np.max(counts)) if counts.size else 1.0)
        ax.axvline(c.bound, color=colour, lw=2.0, label=f"N_p = {n}: bound {c.bound:.4g} {u}")
        if g.size:
            q = float(gap_quantile(g, 1.0 - c.epsilon))
            ax.axvline(q, color=colour, lw=1.2, ls="--",
                       label=f"N_p = {n}: {quantile_label(c.epsilon).replace('empirical ', '')}"
                             f" {q:.4g} {u}")
    ax.set_xscale("log")
    ax.set_ylim(0.7, 0.7 * (top / 0.7) ** 1.9)  # headroom for the legend
    ax.set_yscale("log")
    count_axis(ax.yaxis)
    ax.set_xlabel(f"optimality gap J(s*) - J* [{u}]")
    ax.set_ylabel("environments")
    ax.set_title("gaps, certified bounds (solid) and empirical quantiles (dashed)",
                 fontsize="medium")
    ax.legend(fontsize="x-small", loc="upper left", framealpha=0.9)


def _rank_panel(cell: Any, run: Any, max_rank: int) -> None:
    """Two panels on one rank axis: the bound (the k-th largest gap, log scale) above, the
    confidence it certifies with (``P[Bin(R, eps) >= k]``) below -- one quantity per y axis."""
    from matplotlib.ticker import MaxNLocator

    fig = cell.get_gridspec().figure
    top_cell, bottom_cell = cell.subgridspec(2, 1, height_ratios=(1.7, 1.0), hspace=0.0)
    ax = fig.add_subplot(top_cell)
    conf_ax = fig.add_subplot(bottom_cell, sharex=ax)
    gaps = run.gaps()
    eps = run.epsilon
    ranks = np.arange(0)
    for k, n in enumerate(run.spec.n_samples):
        r, bounds, conf = bounds_by_rank(gaps[k], eps, max_rank)
        if r.size == 0:
            continue
        ranks = r
        ax.plot(r, bounds, "o-", ms=4, color=_COLORS[k % len(_COLORS)],
                label=f"N_p = {n}: k-th largest gap")
    if ranks.size:
        _, _, conf = bounds_by_rank(gaps[0], eps, max_rank)
        conf_ax.step(ranks, conf, where="mid", color="black", lw=1.5,
                     label=f"R = {len(gaps[0][np.isfinite(gaps[0])])}")
    conf_ax.axhline(0.99, color="#999999", lw=0.8, ls="--", label="confidence 0.99")
    conf_ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    conf_ax.set_ylim(0.0, 1.05)
    conf_ax.set_ylabel("confidence\nP[Bin(R, eps) >= k]", fontsize="small")
    conf_ax.set_xlabel("rank k (1 = the largest gap, Theorem 3's certificate)")
    ax.tick_params(labelbottom=False)
    ax.set_yscale("log")
    ax.set_ylabel(f"bound: k-th largest gap [{_units(run)}]")
    ax.set_title(f"bound vs rank k: P[gap <= bound] >= {1 - eps:.3g}", fontsize="medium")
    ax.legend(fontsize="x-small", loc="upper right", framealpha=0.9)
    conf_ax.legend(fontsize="x-small", loc="center right", framealpha=0.9)


def _timing_panel(cell: Any, run: Any) -> None:
    """The run's timing figures (text, left) beside the histogram of the per-environment times
    (right): they cannot overlap."""
    from matplotlib.ticker import MaxNLocator

    fig = cell.get_gridspec().figure
    text_cell, hist_cell = cell.subgridspec(1, 2, width_ratios=(1.0, 1.5), wspace=0.05)
    tax, ax = fig.add_subplot(text_cell), fig.add_subplot(hist_cell)
    seconds = np.array([r.get("seconds", np.nan) for r in run.records], dtype=float)
    seconds = seconds[np.isfinite(seconds)]
    t = run.timing
    top = 1.0
    if seconds.size:
        lo, hi = max(float(seconds.min()), 1e-4), max(float(seconds.max()), 2e-4)
        log = hi / lo > 10.0  # a linear axis below a decade: no crowded minor-tick labels
        bins = np.geomspace(lo / 1.05, hi * 1.05, 30) if log else np.linspace(0.0, hi * 1.05, 30)
        counts, _, _ = ax.hist(seconds, bins=bins, color="tab:gray", alpha=0.8)
        top = max(top, float(counts.max()))
        if log:
            ax.set_xscale("log")
            count_axis(ax.xaxis)
        else:
            ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.set_ylim(0.0, top * 1.1)
    ax.yaxis.set_major_locator(MaxNLocator(5, integer=True))
    ax.set_xlabel("seconds per environment")
    ax.set_ylabel("environments")
    ax.set_title("time per environment", fontsize="small")
    load = t.get("load_average")
    lines = [
        f"wall {t.get('wall_seconds', float('nan')):.1f} s",
        f"on {t.get('executor', '?')}",
        f"CPU {t.get('cpu_seconds_total', float('nan')):.1f} s in total",
        f"{t.get('seconds_per_environment') or float('nan'):.3f} s per environment",
        "(the first includes start-up)",
        f"{t.get('environments_computed', '?')} computed, "
        f"{t.get('environments_resumed', 0)} resumed",
    ]
    if load:
        lines.append("load average " + " / ".join(f"{v:.2f}" for v in load))
    tax.set_axis_off()
    tax.text(0.0, 1.0, "\n".join(lines), transform=tax.transAxes, ha="left", va="top",
             fontsize=7.5, wrap=True)
    tax.set_title("timing", fontsize="medium", loc="left")


def _reference_label(run: Any) -> str:
    """What the reference was, honestly: its samples, and in how many environments the
    refinement (IPOPT for the arena, the scipy polish for a family) actually ran."""
    spec = run.spec
    settings = spec.reference_settings()
    if not settings:
        return ""
    ok = [r for r in run.records if r.get("ok")]
    how = getattr(spec.reference, "label", type(spec.reference).__name__)
    key = getattr(spec.reference, "refinement_key", None)
    if key is None:
        return f", reference: {settings.get('n_samples')} samples + {how}"
    ran = sum(1 for r in ok if any(len(s) for s in r.get(key, [])))
    return (f", reference: {settings.get('n_samples')} samples + local search, {how} in "
            f"{ran} of {len(ok)} environments")


def plot_calibration_summary(run: Any, *, fig: Any = None, max_rank: int = 20) -> Any:
    """One page summarising a :class:`~nmpc_gap.calibration.run.CalibrationRun`.

    Panels: the certificates (table), the gap distributions with bounds and empirical quantiles
    (numpy's ``method="higher"``, as the JSON's ``q99``), the bound against its rank ``k = 1..
    max_rank`` with the confidence of each rank, the reference-quality figures (table) and the
    per-environment times. Draws into ``fig`` (a new standalone figure by default) and returns
    it.
    """
    if fig is None:
        fig = new_figure((12.0, 10.0))
    spec = run.spec
    grid = fig.add_gridspec(3, 2, height_ratios=(0.4 + 0.12 * len(spec.n_samples), 2.2, 2.0))
    _table(fig.add_subplot(grid[0, :]), *_certificate_rows(run),
           title=f"certificates (Theorem 3: the largest of R gaps; quantiles numpy "
                 f"'{QUANTILE_METHOD}')")
    _gaps_panel(fig.add_subplot(grid[1, 0]), run)
    _rank_panel(grid[1, 1], run, max_rank)
    rows, columns = _reference_rows(run)
    ref_ax = fig.add_subplot(grid[2, 0])
    _table(ref_ax, rows, columns, title="reference optimum J*: quality", fontsize=7.5,
           first=0.5)
    _timing_panel(grid[2, 1], run)
    fig.suptitle(
        f"Calibration summary: R = {spec.n_environments} environments, epsilon = {run.epsilon:g}, "
        f"seed {spec.seed}, states '{spec.states}'\n" + _reference_label(run).lstrip(", "),
        fontsize="large")
    return fig
