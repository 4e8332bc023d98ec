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

from importlib.metadata import PackageNotFoundError, version

from .certificates import CertificateError
from .gap import GapBatch, GapCertificate, bound_gap, bound_gap_batch
from .percentile import (
    PercentileBatch,
    PercentileResult,
    percentile_minimize,
    percentile_minimize_batch,
)
from .repeated import RepeatedGapCertificate
from .sample_size import confidence, epsilon_for, samples_needed
from .spaces import Annulus, Box, Finite, Permutations, Space

try:
    __version__ = version("nmpc-gap")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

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
    "bound_gap_batch",
    "RepeatedGapCertificate",
    "CertificateError",
]
