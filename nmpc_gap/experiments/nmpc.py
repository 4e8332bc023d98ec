"""NMPC reproduction (paper Section IV-C, Fig. mpc_gap_info), through the calibration module.

For each ``N_p`` in ``{200, 300, 500}``: certify the per-step optimality gap of the percentile MPC
(eq. NMPC-B) over ``R = 459`` sampled environments (Theorem 3: ``epsilon = 0.01``, confidence
``1 - 0.99**459 = 0.99``), then validate each certificate on fresh environments (paper: 50 000)
— the distribution of gaps, its empirical 99 % cutoff, and the share of gaps under the bound
with a Clopper-Pearson interval. The three ``N_p`` share environments and references, as in the
paper's single validation set. The paper reports that the bound exceeds the cutoff in every case,
falls as ``N_p`` grows, and is about 0.03 m at ``N_p = 300``.

Beside the paper's setting it certifies the *tight* one: ``R = 5000`` environments at
confidence 0.99 with the largest rank ``k`` that still reaches it (``k = 34``: the 34-th largest
gap instead of the maximum, :func:`~nmpc_gap.calibration.ranks.choose_rank`), checked against
the same validation gaps (they depend on the controller and the seed only).

Both are certified on the paper's problem (``MPCConfig(line_of_sight=False)``), not on the
package's default line-of-sight rule: this target reproduces the paper. The default's tight
certificate is the ``nmpc-gap calibrate --confidence 0.99`` command of REPRODUCTION.md.

``--quick`` runs the same pipeline on 40 calibration and 200 validation environments (tight: 60
at confidence 0.1, rank 2); with ``R = 40`` the certificate's confidence is only
``1 - 0.99**40 = 0.33``, so the quick run is a smoke test of the pipeline, not of the theorem.
"""

from __future__ import annotations

import os
import pathlib
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from nmpc_gap import reporting
from nmpc_gap.certify.binomial import clopper_pearson
from nmpc_gap.experiments import report

__all__ = ["NMPCConfig", "run"]

TARGET = "nmpc"

PAPER_BOUND_NP300 = 0.03
"""The paper's figure: gap bound about 0.03 m at N_p = 300."""


@dataclass(frozen=True)
class NMPCConfig:
    """Parameters of the NMPC reproduction (defaults are the paper's)."""

    n_samples: tuple[int, ...] = (200, 300, 500)
    """The controllers' ``N_p``."""
    n_environments: int = 459
    """``R`` calibration environments."""
    n_validation: int = 50_000
    """Fresh validation environments."""
    epsilon: float = 0.01
    """Theorem 3's epsilon."""
    tight_environments: int = 5000
    """``R`` of the tight (rank-k) calibration; 0 skips it."""
    tight_confidence: float = 0.99
    """Confidence the tight calibration's rank must reach."""
    workers: int = max(1, min(2, os.cpu_count() or 1))
    """Process-pool workers for calibration and validation."""
    line_of_sight: bool = False
    """The waypoint problem: False is the paper's (eq. NMPC-B), reproduced here; True the
    package's default line-of-sight rule (``MPCConfig.line_of_sight``)."""

    @classmethod
    def quick(cls) -> NMPCConfig:
        """The test-suite version."""
        return cls(n_environments=40, n_validation=200, tight_environments=60,
                   tight_confidence=0.1)


def run(
    out_dir: pathlib.Path, *, quick: bool = False, seed: int = 0, progress: bool = True
) -> dict[str, Any]:
    """Reproduce Fig. mpc_gap_info; write ``nmpc.md/.json/.png`` and the certificates."""
    from nmpc_gap.arena.waypoint import MPCConfig
    from nmpc_gap.calibration import plot_validation, run_calibration, validate_many

    job, config = report.Job.start(out_dir, TARGET, NMPCConfig, quick=quick, seed=seed)
    out_dir = job.out_dir
    certs = run_calibration(
        config.n_environments,
        list(config.n_samples),
        config.epsilon,
        seed=seed,
        config=MPCConfig(line_of_sight=config.line_of_sight),
        workers=config.workers,
        progress=progress,
    ).certificates
    cert_dir = out_dir / "nmpc_certificates"
    cert_dir.mkdir(exist_ok=True)
    for n, cert in certs.items():
        cert.to_json(cert_dir / f"certificate_np{n}.json")
    t_cal = job.elapsed
    tight = {}
    if config.tight_environments:
        tight = run_calibration(
            config.tight_environments,
            list(config.n_samples),
            config.epsilon,
            confidence=config.tight_confidence,
            seed=seed,
            config=MPCConfig(line_of_sight=config.line_of_sight),
            workers=config.workers,
            progress=progress,
        ).certificates
        for n, cert in tight.items():
            cert.to_json(cert_dir / f"certificate_tight_np{n}.json")
    t_tight = job.elapsed - t_cal
    results = validate_many(
        [certs[n] for n in config.n_samples],
        config.n_validation,
        seed=seed,
        workers=config.workers,
        progress=progress,
    )
    t_val = job.elapsed - t_cal - t_tight
    fig = plot_validation(list(results.values()))
    fig.suptitle(
        f"Theorem 3 for the percentile NMPC: R = {config.n_environments} calibration "
        f"environments, {config.n_validation} validation environments"
    )
    report.save_figure(fig, out_dir / "nmpc.png")

    rows = [_row(n, certs[n], results[n]) for n in config.n_samples]
    table = [_table_row(n, certs[n], results[n]) for n in config.n_samples]
    bounds = [r["bound"] for r in rows]
    decreasing = all(a >= b for a, b in zip(bounds, bounds[1:], strict=False))
    covered = all(r["bound_covers_cutoff"] for r in rows)
    tight_rows = [_tight_row(n, tight[n], results[n]) for n in config.n_samples if n in tight]
    md = _markdown(config, table, covered, decreasing)
    if tight_rows:
        md += "\n\n" + _tight_markdown(config, tight_rows, t_tight)
    data = {
        "config": asdict(config),
        "rows": rows,
        "tight_rows": tight_rows,
        "bound_covers_cutoff_all": covered,
        "bound_decreasing": decreasing,
        "paper_bound_np300": PAPER_BOUND_NP300,
        "timing_s": {"calibration": t_cal, "tight_calibration": t_tight, "validation": t_val},
    }
    return job.finish(markdown=md, data=data)


def _row(n: int, cert: Any, val: Any) -> dict[str, Any]:
    """The JSON row of the controller with ``N_p = n``: its certificate and validation."""
    lo, hi = val.interval
    return {
        "n_samples": n,
        "bound": cert.bound,
        "confidence": cert.confidence,
        "cutoff_99": val.cutoff,
        "fraction_under": val.fraction_under,
        "interval": [lo, hi],
        "bound_covers_cutoff": val.bound_covers_cutoff,
        "consistent": val.consistent,
        "validation_environments": val.n_environments,
        "validation_failures": val.failures,
        "calibration_failures": cert.failures,
        "median_gap": float(val.to_dict()["gap_summary"]["median"] or 0.0),
        "reference": cert.reference.get("dense_check"),
    }


def _tight_row(n: int, cert: Any, val: Any) -> dict[str, Any]:
    """The tight certificate of ``N_p = n`` against the shared validation gaps."""
    gaps = np.asarray(val.gaps, dtype=float)
    under = int(np.sum(gaps <= cert.bound))
    lo, hi = clopper_pearson(under, gaps.size, val.interval_level) if gaps.size else (0.0, 1.0)
    return {
        "n_samples": n,
        "n_environments": cert.n_environments,
        "rank": cert.rank,
        "bound": cert.bound,
        "confidence": cert.confidence,
        "cutoff_99": val.cutoff,
        "ratio_to_cutoff": cert.bound / val.cutoff if val.cutoff > 0 else None,
        "fraction_under": under / gaps.size if gaps.size else None,
        "interval": [lo, hi],
        "bound_covers_cutoff": cert.bound >= val.cutoff,
        "validation_environments": int(gaps.size),
        "calibration_failures": cert.failures,
    }


def _tight_markdown(config: NMPCConfig, rows: list[dict[str, Any]], seconds: float) -> str:
    bounds = [r["bound"] for r in rows]
    falling = all(a > b for a, b in zip(bounds, bounds[1:], strict=False))
    table = [[r["n_samples"], r["n_environments"], r["rank"], reporting.fmt(r["bound"]),
              f"{r['confidence']:.4f}", reporting.fmt(r["cutoff_99"]),
              reporting.fmt(r["ratio_to_cutoff"]),
              f"{r['fraction_under']:.5f} [{r['interval'][0]:.5f}, {r['interval'][1]:.5f}]"]
             for r in rows]
    return "\n".join([
        f"### Tight setting: R = {config.tight_environments}, rank k at confidence "
        f"{config.tight_confidence}",
        "",
        f"The k-th largest of R = {config.tight_environments} gaps, k the largest rank with "
        f"P[Bin(R, {config.epsilon}) >= k] >= {config.tight_confidence} "
        f"(`nmpc-gap calibrate --environments {config.tight_environments} --samples "
        f"{' '.join(str(n) for n in config.n_samples)} --confidence {config.tight_confidence}"
        f"{'' if config.line_of_sight else ' --problem paper'}`; "
        f"{seconds:.0f} s), against the same validation gaps.",
        "",
        reporting.markdown_table(["N_p", "R", "rank k", "certified bound (m)", "confidence",
                                  "empirical 99 % cutoff (m)", "bound / cutoff",
                                  "P[gap <= bound] (95 % CP)"], table),
        "",
        f"Bound falls as N_p grows: **{'yes' if falling else 'no'}**.",
    ])


def _table_row(n: int, cert: Any, val: Any) -> list[Any]:
    lo, hi = val.interval
    return [
        n,
        reporting.fmt(cert.bound),
        f"{cert.confidence:.4f}",
        "~0.03" if n == 300 else "(figure)",
        reporting.fmt(val.cutoff),
        "yes" if val.bound_covers_cutoff else "**no**",
        f"{val.fraction_under:.5f} [{lo:.5f}, {hi:.5f}]",
        val.n_environments,
    ]


def _markdown(config: NMPCConfig, table: list[list[Any]], covered: bool,
              decreasing: bool) -> str:
    return "\n".join(
        [
            "## NMPC: certified per-step optimality gap (Fig. mpc_gap_info)",
            "",
            f"R = {config.n_environments} environments drawn with `sample_scene` (the "
            f"distribution of `env.reset`), epsilon = {config.epsilon}, start-pose problems "
            f"(the paper's setting); validation on {config.n_validation} fresh environments "
            "with a seed disjoint from calibration. Problem: "
            + ("the package default (line-of-sight rule)" if config.line_of_sight
               else "the paper's (eq. NMPC-B, `--problem paper`)")
            + ". Reference optimum: best of 2000 samples and a rim grid, exact-J local search "
            "and polish, IPOPT from the candidates still descending (see "
            "`nmpc_gap.calibration.reference`). Figure: `nmpc.png`; certificates: "
            "`nmpc_certificates/`.",
            "",
            reporting.markdown_table(
                [
                    "N_p",
                    "certified bound (m)",
                    "confidence",
                    "paper (m)",
                    "empirical 99 % cutoff (m)",
                    "bound >= cutoff",
                    "P[gap <= bound] (95 % CP)",
                    "validation envs",
                ],
                table,
            ),
            "",
            "![Validation gaps, certified bound and empirical 99 % cutoff per N_p](nmpc.png)",
            "",
            f"Bound exceeds the cutoff for every N_p: **{'yes' if covered else 'no'}** "
            f"(paper: yes). Bound falls as N_p grows: **{'yes' if decreasing else 'no'}** "
            "(paper: yes).",
            "",
            "Where ours differ from the paper: the paper's shortest-path function S, its "
            "obstacle-edge conventions and its gradient-descent reference are not published; "
            "ours are documented in `nmpc_gap.arena.distance_field`, `nmpc_gap.arena.scene` and "
            "`nmpc_gap.calibration.reference`. The bound is the maximum of R gaps, so a single "
            "hard environment (e.g. a narrow feasible set the N_p samples barely hit) sets it; "
            "the certificate's `gap_summary` and the JSON show the whole distribution.",
        ]
    )
