"""Upper confidence bound on the *mean* optimality gap over repeated problems.

Next to Theorem 3's bound on the ``(1 - epsilon)`` quantile of the gap random variable
``Gamma(N_p)`` (Definition optimality_gap_RV, :class:`nmpc_gap.RepeatedGapCertificate`), this
bounds ``E[Gamma]`` from ``R`` i.i.d. gap samples in ``[0, B]``, where ``B`` is a known bound
on any gap (Assumption boundedness: ``B = M - m`` of the cost's range):

* ``"hoeffding"`` (Hoeffding 1963): ``E[Gamma] <= mean + B sqrt(ln(1/delta) / (2R))``;
* ``"bernstein"``, the empirical Bernstein bound (Maurer & Pontil 2009, Thm. 4):
  ``E[Gamma] <= mean + sqrt(2 S^2 ln(2/delta) / R) + 7 B ln(2/delta) / (3 (R - 1))`` with
  ``S^2`` the unbiased sample variance; tighter when the gaps vary much less than ``B``.

Both hold with probability at least ``1 - delta`` for every ``R`` (finite-sample, no
asymptotics) and are clipped at ``B``. A ``B`` that does not really bound the gaps voids them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.certify._validation import check_positive_float, check_probability
from nmpc_gap.certify.records import SerializableCertificate

__all__ = ["MEAN_GAP_METHODS", "MeanGapCertificate", "mean_gap_bound"]

MEAN_GAP_METHODS = ("hoeffding", "bernstein")


def mean_gap_bound(
    gaps: Any, *, gap_range: float, confidence: float = 0.95, method: str = "hoeffding"
) -> Any:
    """Upper ``confidence`` bound on the mean gap; vectorised over leading axes of ``gaps``.

    ``gaps`` has the ``R`` samples on its last axis; returns a float or an array of bounds.
    """
    if method not in MEAN_GAP_METHODS:
        raise ValueError(f"method must be one of {MEAN_GAP_METHODS}, got {method!r}")
    conf = check_probability("confidence", confidence, high_open=True)
    b = check_positive_float("gap_range", gap_range)
    g = np.asarray(gaps, dtype=float)
    if g.ndim == 0 or g.shape[-1] == 0:
        raise ValueError(f"gaps must have at least one sample on the last axis, got {g.shape}")
    bad = ~np.isfinite(g)
    if bad.any():
        raise ValueError(f"gaps contain {int(bad.sum())} non-finite value(s)")
    if (g < 0).any():
        raise ValueError(f"gaps must be >= 0, got {int((g < 0).sum())} negative value(s), "
                         f"min {g.min():.3g}")
    if (g > b).any():
        raise ValueError(f"gap_range must bound every gap, got gap_range={gap_range!r} but "
                         f"max gap {g.max():.6g}")
    r = g.shape[-1]
    mean = g.mean(axis=-1)
    log_d = -math.log1p(-conf)  # ln(1/delta)
    if method == "hoeffding":
        out = mean + b * math.sqrt(log_d / (2.0 * r))
    else:
        if r < 2:
            raise ValueError(f"method='bernstein' needs at least 2 gaps, got {r}")
        log2d = log_d + math.log(2.0)
        s2 = g.var(axis=-1, ddof=1)
        out = mean + np.sqrt(2.0 * s2 * log2d / r) + 7.0 * b * log2d / (3.0 * (r - 1))
    out = np.minimum(out, b)
    return float(out) if np.ndim(out) == 0 else out


@dataclass(frozen=True, eq=False)
class MeanGapCertificate(SerializableCertificate):
    """``E[Gamma] <= bound`` with confidence ``confidence`` (finite-sample).

    Attributes
    ----------
    bound : float
        Upper confidence bound on the mean gap.
    mean : float
        Sample mean of the ``R`` gaps.
    confidence : float
        ``1 - delta``.
    n_problems : int
        ``R``.
    gap_range : float
        ``B``, the a-priori bound on any gap the inequality relies on.
    method : str
        ``"hoeffding"`` or ``"bernstein"``.
    """

    bound: float
    mean: float
    confidence: float
    n_problems: int
    gap_range: float
    method: str

    KIND: ClassVar[str] = "nmpc_gap.MeanGapCertificate"
    SCHEMA_VERSION: ClassVar[int] = 1

    @classmethod
    def from_gaps(
        cls, gaps: Any, *, gap_range: float, confidence: float = 0.95, method: str = "hoeffding"
    ) -> MeanGapCertificate:
        """Certificate from ``R`` i.i.d. gaps in ``[0, gap_range]`` (see :func:`mean_gap_bound`)."""
        g = np.asarray(gaps, dtype=float)
        if g.ndim != 1 or g.size == 0:
            raise ValueError(f"gaps must be a non-empty 1-D array, got shape {g.shape}")
        bound = mean_gap_bound(g, gap_range=gap_range, confidence=confidence, method=method)
        return cls(
            bound=float(bound),
            mean=float(g.mean()),
            confidence=check_probability("confidence", confidence, high_open=True),
            n_problems=int(g.size),
            gap_range=check_positive_float("gap_range", gap_range),
            method=method,
        )
