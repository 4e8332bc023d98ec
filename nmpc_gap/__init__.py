"""nmpc-gap: certified percentile (sampling) optimisation and nonlinear MPC.

Implements Akella & Ames, "Bounding Optimality Gaps for Non-Convex Optimization Problems:
Applications to Nonlinear Safety-Critical Systems": percentile optimisation with sample-size
arithmetic (Theorem 1), an optimality-gap bound by a second round of sampling (Theorem 2) and a
bound over repeated problems such as MPC steps (Theorem 3).

Subpackages, each with one job (arrows point down only)::

    commands, experiments, bench -> calibration -> envs -> arena -> mpc -> certify

- :mod:`nmpc_gap.certify` -- Theorems 1-3 and the other bounds (numpy + scipy.stats only);
- :mod:`nmpc_gap.mpc` -- the sampling MPC's solution record and calibration certificate;
- :mod:`nmpc_gap.arena` -- the paper's robot world and its waypoint MPC preset;
- :mod:`nmpc_gap.envs` -- the Gymnasium environment; :mod:`nmpc_gap.calibration` -- Theorem 3
  offline (CasADi reference optimum);
- :mod:`nmpc_gap.experiments`, :mod:`nmpc_gap.bench`, :mod:`nmpc_gap.commands` -- the paper's
  experiments, the speed benchmarks and the CLI.
"""

from __future__ import annotations

from nmpc_gap._version import __version__
from nmpc_gap.arena import (
    DistanceField,
    MPCConfig,
    PercentileMPC,
    Scene,
    SceneDistribution,
    WaypointProblem,
    barrier,
    distance_field,
    lyapunov_control,
    sample_scene,
    unicycle_step,
)
from nmpc_gap.certify import (
    Annulus,
    Box,
    CertificateError,
    ExtremeValueGapCertificate,
    FairnessEstimate,
    FairnessWarning,
    Finite,
    GapBatch,
    GapCertificate,
    MeanGapCertificate,
    MinimumInterval,
    PercentileBatch,
    PercentileResult,
    Permutations,
    RepeatedGapCertificate,
    SolutionCertificate,
    Space,
    bound_gap,
    bound_gap_batch,
    certified_minimize,
    certify_solution,
    confidence,
    epsilon_for,
    estimate_p,
    evt_bound_gap,
    mean_gap_bound,
    minimum_interval,
    percentile_minimize,
    percentile_minimize_batch,
    samples_needed,
)
from nmpc_gap.mpc import CalibrationCertificate, CertificateMismatchError, MPCSolution

__all__ = [
    "__version__",
    "confidence",
    "samples_needed",
    "epsilon_for",
    "Space",
    "Box",
    "Annulus",
    "Permutations",
    "Finite",
    "PercentileResult",
    "PercentileBatch",
    "percentile_minimize",
    "percentile_minimize_batch",
    "GapCertificate",
    "GapBatch",
    "bound_gap",
    "certified_minimize",
    "bound_gap_batch",
    "RepeatedGapCertificate",
    "CertificateError",
    "Scene",
    "SceneDistribution",
    "sample_scene",
    "barrier",
    "DistanceField",
    "distance_field",
    "unicycle_step",
    "lyapunov_control",
    "MPCConfig",
    "WaypointProblem",
    "MPCSolution",
    "PercentileMPC",
    "CalibrationCertificate",
    "CertificateMismatchError",
    "certify_solution",
    "SolutionCertificate",
    "estimate_p",
    "FairnessEstimate",
    "FairnessWarning",
    "evt_bound_gap",
    "minimum_interval",
    "ExtremeValueGapCertificate",
    "MinimumInterval",
    "mean_gap_bound",
    "MeanGapCertificate",
]
