"""nmpc-gap: certified percentile (sampling) optimisation and nonlinear MPC.

Implements Akella & Ames, "Bounding Optimality Gaps for Non-Convex Optimization Problems:
Applications to Nonlinear Safety-Critical Systems": percentile optimisation with sample-size
arithmetic (Theorem 1), an optimality-gap bound by a second round of sampling (Theorem 2) and a
bound over repeated problems such as MPC steps (Theorem 3).

The core needs only numpy (scipy for a few statistics, imported lazily); the Gymnasium
environment lives in :mod:`nmpc_gap.envs` and the CasADi-based calibration in
:mod:`nmpc_gap.calibration`.
"""

from __future__ import annotations

from ._version import __version__
from .aposteriori import SolutionCertificate, certify_solution
from .arena import Scene, SceneDistribution, barrier, sample_scene
from .certificates import CertificateError
from .distance_field import DistanceField, distance_field
from .extreme_value import (
    ExtremeValueGapCertificate,
    MinimumInterval,
    evt_bound_gap,
    minimum_interval,
)
from .fairness import FairnessEstimate, FairnessWarning, estimate_p
from .gap import GapBatch, GapCertificate, bound_gap, bound_gap_batch, certified_minimize
from .mean_gap import MeanGapCertificate, mean_gap_bound
from .mpc import MPCConfig, MPCSolution, PercentileMPC, WaypointProblem
from .mpc_certificate import CalibrationCertificate, CertificateMismatchError
from .percentile import (
    PercentileBatch,
    PercentileResult,
    percentile_minimize,
    percentile_minimize_batch,
)
from .repeated import RepeatedGapCertificate
from .sample_size import confidence, epsilon_for, samples_needed
from .spaces import Annulus, Box, Finite, Permutations, Space
from .unicycle import lyapunov_control, unicycle_step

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
