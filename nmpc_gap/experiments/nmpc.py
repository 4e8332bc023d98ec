"""NMPC reproduction (paper Section IV-C, Fig. mpc_gap_info), through the calibration module.

For each ``N_p`` in ``{200, 300, 500}``: certify the per-step optimality gap of the percentile MPC
(eq. NMPC-B) over ``R = 459`` sampled environments (Theorem 3: ``epsilon = 0.01``, confidence
``1 - 0.99**459 = 0.99``), then validate each certificate on fresh environments (paper: 50 000)
— the distribution of gaps, its empirical 99 % cutoff, and the share of gaps under the bound
with a Clopper-Pearson interval. The three ``N_p`` share environments and references, as in the
paper's single validation set. The paper reports that the bound exceeds the cutoff in every case,
falls as ``N_p`` grows, and is about 0.03 m at ``N_p = 300``.

``--quick`` runs the same pipeline on 40 calibration and 200 validation environments; with
``R = 40`` the certificate's confidence is only ``1 - 0.99**40 = 0.33``, so the quick run is a
smoke test of the pipeline, not of the theorem.
"""

from __future__ import annotations

import os
import pathlib
from dataclasses import asdict, dataclass
from typing import Any

from nmpc_gap import reporting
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
    workers: int = max(1, min(2, os.cpu_count() or 1))
    """Process-pool workers for calibration and validation."""

    @classmethod
    def quick(cls) -> NMPCConfig:
        """The test-suite version."""
        return cls(n_environments=40, n_validation=200)


def run(
    out_dir: pathlib.Path, *, quick: bool = False, seed: int = 0, progress: bool = True
) -> dict[str, Any]:
    """Reproduce Fig. mpc_gap_info; write ``nmpc.md/.json/.png`` and the certificates."""
    from nmpc_gap.calibration import plot_validation, run_calibration, validate_many

    job = report.Job.start(out_dir, TARGET, quick=quick, seed=seed)
    out_dir = job.out_dir
    config = NMPCConfig.quick() if quick else NMPCConfig()
    certs = run_calibration(
        config.n_environments,
        list(config.n_samples),
        config.epsilon,
        seed=seed,
        workers=config.workers,
        progress=progress,
    ).certificates
    cert_dir = out_dir / "nmpc_certificates"
    cert_dir.mkdir(exist_ok=True)
    for n, cert in certs.items():
        cert.to_json(cert_dir / f"certificate_np{n}.json")
    t_cal = job.elapsed
    results = validate_many(
        [certs[n] for n in config.n_samples],
        config.n_validation,
        seed=seed,
        workers=config.workers,
        progress=progress,
    )
    t_val = job.elapsed - t_cal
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
    md = _markdown(config, table, covered, decreasing)
    data = {
        "config": asdict(config),
        "rows": rows,
        "bound_covers_cutoff_all": covered,
        "bound_decreasing": decreasing,
        "paper_bound_np300": PAPER_BOUND_NP300,
        "timing_s": {"calibration": t_cal, "validation": t_val},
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
            "with a seed disjoint from calibration. Reference optimum: best of 2000 samples and "
            "a rim grid, IPOPT from the top-5 distinct candidates, exact-J local search (see "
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
