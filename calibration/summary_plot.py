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

from nmpc_gap.calibration.aggregate import QUANTILE_METHOD, gap_quantile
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


def _certificate_rows(run: Any) -> tuple[list[list[str]], list[str]]:
    columns = ["N_p", "bound [m]", "P >= 1 - eps", "confidence", "R (failed)", "mean [m]",
               "median [m]", "q99 [m]", "max [m]", "gaps = 0"]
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
        row("  not converged, within 0.1 mm of J*",
            lambda r: str(r["ipopt"]["failures_ending_within_0.1mm_of_reference"])),
        row("IPOPT beat best sample",
            lambda r: f"{100 * r['ipopt']['beat_best_sample_fraction']:.1f} %"),
    ] if all("ipopt" in ref for ref in refs) else [  # a family's default reference: scipy
        row("polish runs / converged",
            lambda r: f"{r['polish']['runs']} / {r['polish']['converged']}"),
    ]
    rows = [
        row("search beat best uniform sample", lambda r: f"{100 * r['improved_fraction']:.1f} %"),
        row("improvement mean / max [m]",
            lambda r: f"{r['improvement_mean']:.2g} / {r['improvement_max']:.2g}"),
        *solver,
        row("dense check beat J* by > 0.1 mm", dense),
        row("  its 95 % upper limit (target < 1 %)", dense_upper),
        row("percentile solution beat search",
            lambda r: str(r["percentile_beat_search"]["count"])),
        row("J* found by " + " / ".join(sources),
            lambda r: " / ".join(str(r["source_counts"].get(k, 0)) for k in sources)),
    ]
    return rows, columns


def _gaps_panel(ax: Any, run: Any) -> None:
    gaps = run.gaps()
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
        ax.axvline(c.bound, color=colour, lw=2.0, label=f"N_p = {n}: bound {c.bound:.4g} m")
        if g.size:
            q = float(gap_quantile(g, 1.0 - c.epsilon))
            ax.axvline(q, color=colour, lw=1.2, ls="--",
                       label=f"N_p = {n}: {quantile_label(c.epsilon).replace('empirical ', '')}"
                             f" {q:.4g} m")
    ax.set_xscale("log")
    ax.set_ylim(0.7, 0.7 * (top / 0.7) ** 1.9)  # headroom for the legend
    ax.set_yscale("log")
    count_axis(ax.yaxis)
    ax.set_xlabel("optimality gap J(s*) - J* [m]")
    ax.set_ylabel("environments")
    ax.set_title("gaps, certified bounds (solid) and empirical quantiles (dashed)",
                 fontsize="medium")
    ax.legend(fontsize="x-small", loc="upper left", framealpha=0.9)


def _rank_panel(ax: Any, run: Any, max_rank: int) -> None:
    gaps = run.gaps()
    eps = run.epsilon
    conf_ax = ax.twinx()
    for k, n in enumerate(run.spec.n_samples):
        ranks, bounds, conf = bounds_by_rank(gaps[k], eps, max_rank)
        if ranks.size == 0:
            continue
        ax.plot(ranks, bounds, "o-", ms=4, color=_COLORS[k % len(_COLORS)],
                label=f"N_p = {n}: k-th largest gap")
    if ranks.size:
        conf_ax.step(ranks, conf, where="mid", color="black", ls=":", lw=1.5)
        ax.plot([], [], color="black", ls=":", lw=1.5,
                label=f"confidence of rank k (R = {len(gaps[0][np.isfinite(gaps[0])])})")
    for level in (0.99, 0.95, 0.9):
        conf_ax.axhline(level, color="#999999", lw=0.8)
        conf_ax.text(ranks[-1] if ranks.size else 1, level, f" {level:g}", fontsize=7,
                     va="bottom", ha="right", color="#666666")
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    conf_ax.set_ylim(0.0, 1.05)
    conf_ax.set_ylabel("confidence P[Bin(R, eps) >= k]")
    ax.set_yscale("log")
    ax.set_xlabel("rank k (1 = the largest gap, the paper's certificate)")
    ax.set_ylabel("bound: k-th largest gap [m]")
    ax.set_title(f"bound vs rank k: P[gap <= bound] >= {1 - eps:.3g}", fontsize="medium")
    ax.legend(fontsize="x-small", loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2,
              frameon=False)


def _timing_panel(ax: Any, run: Any) -> None:
    seconds = np.array([r.get("seconds", np.nan) for r in run.records], dtype=float)
    seconds = seconds[np.isfinite(seconds)]
    t = run.timing
    top = 1.0
    if seconds.size:
        lo, hi = max(float(seconds.min()), 1e-4), max(float(seconds.max()), 2e-4)
        counts, _, _ = ax.hist(seconds, bins=np.geomspace(lo / 1.05, hi * 1.05, 30),
                               color="tab:gray", alpha=0.8)
        top = max(top, float(counts.max()))
        ax.set_xscale("log")
    ax.set_ylim(0.7, 0.7 * (top / 0.7) ** 1.8)  # headroom for the text
    ax.set_yscale("log")
    count_axis(ax.yaxis)
    ax.set_xlabel("seconds per environment (the first includes start-up)")
    ax.set_ylabel("environments")
    load = t.get("load_average")
    lines = [
        f"wall {t.get('wall_seconds', float('nan')):.1f} s on {t.get('executor', '?')}",
        f"CPU {t.get('cpu_seconds_total', float('nan')):.1f} s in total, "
        f"{t.get('seconds_per_environment') or float('nan'):.3f} s per environment",
        f"{t.get('environments_computed', '?')} computed, "
        f"{t.get('environments_resumed', 0)} resumed from the checkpoint",
    ]
    if load:
        lines.append("load average " + " / ".join(f"{v:.2f}" for v in load))
    ax.text(0.98, 0.97, "\n".join(lines), transform=ax.transAxes, ha="right", va="top",
            fontsize=7.5, bbox={"facecolor": "white", "alpha": 0.9, "edgecolor": "#b0b0b0"})
    ax.set_title("timing", fontsize="medium")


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
    _rank_panel(fig.add_subplot(grid[1, 1]), run, max_rank)
    rows, columns = _reference_rows(run)
    ref_ax = fig.add_subplot(grid[2, 0])
    _table(ref_ax, rows, columns, title="reference optimum J*: quality", fontsize=7.5,
           first=0.5)
    _timing_panel(fig.add_subplot(grid[2, 1]), run)
    settings = spec.reference_settings()
    label = getattr(spec.reference, "label", type(spec.reference).__name__)
    fig.suptitle(
        f"Calibration summary: R = {spec.n_environments} environments, epsilon = {run.epsilon:g}, "
        f"seed {spec.seed}, states '{spec.states}'"
        + (f", reference of {settings.get('n_samples')} samples + {label}" if settings else ""),
        fontsize="large")
    return fig
