"""Exact (Clopper-Pearson) confidence bounds for a binomial proportion (scipy, lazily).

Used wherever a coverage or a probability is estimated from counts: the fairness diagnostic's
lower bound on ``p`` (eq. min_prob), validation of a calibration certificate, and the Monte
Carlo coverage figures of the reproductions.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nmpc_gap.certify._validation import check_positive_int, check_probability

__all__ = ["clopper_pearson", "clopper_pearson_lower", "clopper_pearson_upper"]


def clopper_pearson(successes: int, trials: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided ``level`` interval for ``k`` successes in ``n`` trials.

    ``[BetaInv(a/2; k, n-k+1), BetaInv(1-a/2; k+1, n-k)]`` with ``a = 1 - level`` (0 and 1 at
    the ends ``k = 0`` and ``k = n``).
    """
    from scipy import stats

    n = check_positive_int("trials", int(trials) if isinstance(trials, np.integer) else trials)
    k = check_positive_int(
        "successes", int(successes) if isinstance(successes, np.integer) else successes, minimum=0
    )
    if k > n:
        raise ValueError(f"successes must be <= trials, got {k} successes in {n} trials")
    a = 1.0 - check_probability("level", level, high_open=True)
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


def clopper_pearson_lower(n_exceed: Any, n_samples: Any, confidence: float) -> Any:
    """One-sided lower bound ``BetaInv(1 - confidence; k, n - k + 1)`` (0 if ``k = 0``).

    Vectorised over ``n_exceed``; ``P[p >= bound] >= confidence`` for ``k ~ Bin(n, p)``.
    """
    from scipy import stats

    conf = check_probability("confidence", confidence, high_open=True)
    k = np.asarray(n_exceed)
    n = np.asarray(n_samples)
    if np.any(k < 0) or np.any(k > n) or np.any(n < 1):
        raise ValueError(f"need 0 <= n_exceed <= n_samples and n_samples >= 1, got {k}/{n}")
    safe_k = np.maximum(k, 1)
    out = np.where(k > 0, stats.beta.ppf(1.0 - conf, safe_k, n - k + 1), 0.0)
    return float(out) if out.ndim == 0 else out


def clopper_pearson_upper(successes: Any, trials: Any, confidence: float) -> Any:
    """One-sided upper bound ``BetaInv(confidence; k + 1, n - k)`` (1 if ``k = n``).

    Vectorised over ``successes``; ``P[p <= bound] >= confidence`` for ``k ~ Bin(n, p)``.
    """
    from scipy import stats

    conf = check_probability("confidence", confidence, high_open=True)
    k = np.asarray(successes)
    n = np.asarray(trials)
    if np.any(k < 0) or np.any(k > n) or np.any(n < 1):
        raise ValueError(f"need 0 <= successes <= trials and trials >= 1, got {k}/{n}")
    out = np.where(k < n, stats.beta.ppf(conf, k + 1, np.maximum(n - k, 1)), 1.0)
    return float(out) if out.ndim == 0 else out
