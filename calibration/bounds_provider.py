"""The NMPC gap pool of ``nmpc-gap reproduce bounds`` (:mod:`nmpc_gap.experiments.bounds`).

The repeated-problem bounds (Theorem 3's maximum, its Wilks form, the mean-gap bounds) need a
pool of i.i.d. gaps of the percentile MPC (Definition optimality_gap_RV). :func:`bounds_data`
draws that pool with :func:`~nmpc_gap.calibration.run_calibration`: N_p = 300 at start poses,
the package's reference optimum, environments from a seed stream disjoint from the default
calibration and validation runs.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from nmpc_gap.arena.waypoint import MPCConfig
from nmpc_gap.calibration.driver import run_calibration

__all__ = ["bounds_data"]

POOL_SIZE = 4000
"""Environments in the full pool (the bounds experiment resamples R = 200 of them per trial)."""
QUICK_POOL_SIZE = 400
"""Environments in the ``--quick`` pool (>= 2 R)."""


def bounds_data(*, quick: bool, seed: int) -> dict[str, Any]:
    """``{"gaps", "gap_range", "label", "note"}`` for the bounds experiment's NMPC row."""
    n = QUICK_POOL_SIZE if quick else POOL_SIZE
    run = run_calibration(
        n,
        MPCConfig().n_samples,
        seed=seed + 7919,  # a stream of its own
        workers=max(1, min(2, os.cpu_count() or 1)),
        progress=False,
        dense_check=0.0,
    )
    gaps = run.gaps()[0]
    gaps = gaps[np.isfinite(gaps)]
    return {
        "gaps": gaps,
        "gap_range": MPCConfig().infeasible_cost,
        "label": "NMPC (N_p = 300)",
        "note": (
            f"NMPC: {gaps.size} percentile-MPC gaps (N_p = 300, start poses, CasADi/IPOPT "
            "reference) from `nmpc_gap.calibration`; gap range B = 100 (the infeasibility "
            "penalty), so the mean-gap bounds are loose by construction"
        ),
    }
