"""Bound over repeated problems (paper Section III-B, Theorems 3/4, Definition optimality_gap_RV).

Draw ``R`` problem instances i.i.d. from the distribution the controller will meet, solve each
with the percentile method and measure its true gap. The largest of the ``R`` gaps bounds the
gap of a fresh instance with probability ``1 - epsilon`` and confidence ``1 - (1-epsilon)**R``.
With ``rank = r`` the r-th largest gap is used instead (order-statistic / Wilks form): confidence
``P[Bin(R, epsilon) >= r]``; ``r = 1`` is the paper's maximum.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.certify import sample_size
from nmpc_gap.certify._validation import check_positive_int, check_probability
from nmpc_gap.certify.records import SerializableCertificate

__all__ = ["RepeatedGapCertificate"]


@dataclass(frozen=True)
class RepeatedGapCertificate(SerializableCertificate):
    """Theorem 3: ``P[gap <= bound] >= 1 - epsilon`` with confidence ``confidence``.

    Attributes
    ----------
    bound : float
        ``Gamma*_R`` (the ``rank``-th largest of the ``R`` observed gaps).
    epsilon : float
        Allowed probability of a larger gap on a fresh instance.
    confidence : float
        ``1 - (1 - epsilon)**R`` for ``rank = 1``; ``P[Bin(R, epsilon) >= rank]`` in general.
    n_problems : int
        ``R``.
    rank : int
        Which order statistic is the bound (1 = the maximum).
    """

    bound: float
    epsilon: float
    confidence: float
    n_problems: int
    rank: int = 1

    KIND: ClassVar[str] = "nmpc_gap.RepeatedGapCertificate"
    SCHEMA_VERSION: ClassVar[int] = 1

    @classmethod
    def from_gaps(cls, gaps: Any, epsilon: float, *, rank: int = 1) -> RepeatedGapCertificate:
        """Certificate from ``R`` i.i.d. gap samples (Definition optimality_gap_RV).

        Raises on NaN or negative gaps: a gap below zero means the reference optimum was worse
        than the percentile solution, i.e. the reference is wrong, and would make the bound
        optimistic.
        """
        g = np.asarray(gaps, dtype=float)
        if g.ndim != 1 or g.size == 0:
            raise ValueError(f"gaps must be a non-empty 1-D array, got shape {g.shape}")
        bad = ~np.isfinite(g)
        if bad.any():
            raise ValueError(
                f"gaps contain {int(bad.sum())} non-finite value(s); a missing gap "
                "cannot be certified"
            )
        if (g < 0).any():
            raise ValueError(
                f"gaps must be >= 0, got {int((g < 0).sum())} negative value(s), min {g.min():.3g}"
            )
        eps = check_probability("epsilon", epsilon)
        r = check_positive_int("rank", rank)
        if r > g.size:
            raise ValueError(f"rank must be <= number of gaps ({g.size}), got {r}")
        bound = float(np.partition(g, g.size - r)[g.size - r])
        return cls(
            bound=bound,
            epsilon=eps,
            confidence=sample_size.confidence(g.size, eps, rank=r),
            n_problems=int(g.size),
            rank=r,
        )

    def covers(self, gaps: Any) -> np.ndarray:
        """Boolean mask of gaps at or under the bound (for validation)."""
        return np.asarray(gaps, dtype=float) <= self.bound
