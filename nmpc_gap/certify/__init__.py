"""The theorems and the other bounds: numpy and scipy.stats only, nothing else of the package.

- :mod:`.sample_size` -- Theorem 1's arithmetic, ``confidence = 1 - (1 - epsilon)^N``;
- :mod:`.binomial` -- Clopper-Pearson intervals and the order-statistic confidence;
- :mod:`.spaces` -- the decision spaces (boxes, annuli, permutations, finite sets);
- :mod:`.percentile` -- percentile optimisation (Theorem 1);
- :mod:`.subsets` -- the subset ``D`` of ``I_1`` and the variance function ``V(s)`` (eq.
  variance), shared by Theorem 2 and the fairness estimate;
- :mod:`.gap` -- the optimality-gap bound by a second round of sampling (Theorem 2);
- :mod:`.repeated` -- the bound over repeated problems (Theorem 3, rank-k form);
- :mod:`.fairness`, :mod:`.aposteriori`, :mod:`.extreme_value`, :mod:`.mean_gap` -- the other
  bounds and diagnostics;
- :mod:`.records` -- the record base class every certificate derives from (JSON schema derived
  from the dataclass fields) and the package's one JSON form for numbers (:func:`.to_jsonable`).
"""

from __future__ import annotations

from nmpc_gap.certify.aposteriori import SolutionCertificate, certify_solution
from nmpc_gap.certify.extreme_value import (
    ExtremeValueGapCertificate,
    MinimumInterval,
    evt_bound_gap,
    minimum_interval,
)
from nmpc_gap.certify.fairness import FairnessEstimate, FairnessWarning, estimate_p
from nmpc_gap.certify.gap import (
    GapBatch,
    GapCertificate,
    bound_gap,
    bound_gap_batch,
    certified_minimize,
)
from nmpc_gap.certify.mean_gap import MeanGapCertificate, mean_gap_bound
from nmpc_gap.certify.percentile import (
    PercentileBatch,
    PercentileResult,
    percentile_minimize,
    percentile_minimize_batch,
)
from nmpc_gap.certify.records import CertificateError
from nmpc_gap.certify.repeated import RepeatedGapCertificate
from nmpc_gap.certify.sample_size import confidence, epsilon_for, samples_needed
from nmpc_gap.certify.spaces import Annulus, Box, Finite, Permutations, Space

__all__ = [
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
