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

from nmpc_gap.experiments import _report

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
    from nmpc_gap.calibration import calibrate, plot_validation, validate

    timer = _report.Timer()
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    config = NMPCConfig.quick() if quick else NMPCConfig()
    certs = calibrate(
        config.n_environments,
        list(config.n_samples),
        config.epsilon,
        seed=seed,
        workers=config.workers,
        progress=progress,
    )
    cert_dir = out_dir / "nmpc_certificates"
    cert_dir.mkdir(exist_ok=True)
    for n, cert in certs.items():
        cert.to_json(cert_dir / f"certificate_np{n}.json")
    t_cal = timer.elapsed
    results = validate(
        [certs[n] for n in config.n_samples],
        config.n_validation,
        seed=seed,
        workers=config.workers,
        progress=progress,
    )
    t_val = timer.elapsed - t_cal
    fig = plot_validation(list(results.values()))
    fig.suptitle(
        f"Theorem 3 for the percentile NMPC: R = {config.n_environments} calibration "
        f"environments, {config.n_validation} validation environments"
    )
    _report.save_figure(fig, out_dir / "nmpc.png")

    rows, table = [], []
    for n in config.n_samples:
        cert, val = certs[n], results[n]
        lo, hi = val.interval
        rows.append(
            {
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
        )
        table.append(
            [
                n,
                _report.fmt(cert.bound),
                f"{cert.confidence:.4f}",
                "~0.03" if n == 300 else "(figure)",
                _report.fmt(val.cutoff),
                "yes" if val.bound_covers_cutoff else "**no**",
                f"{val.fraction_under:.5f} [{lo:.5f}, {hi:.5f}]",
                val.n_environments,
            ]
        )
    bounds = [r["bound"] for r in rows]
    decreasing = all(a >= b for a, b in zip(bounds, bounds[1:], strict=False))
    covered = all(r["bound_covers_cutoff"] for r in rows)
    md = "\n".join(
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
            _report.markdown_table(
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
    data = {
        "config": asdict(config),
        "rows": rows,
        "bound_covers_cutoff_all": covered,
        "bound_decreasing": decreasing,
        "paper_bound_np300": PAPER_BOUND_NP300,
        "timing_s": {"calibration": t_cal, "validation": t_val},
    }
    return _report.write_outputs(
        out_dir, TARGET, markdown=md, data=data, quick=quick, seed=seed, elapsed=timer.elapsed
    )
