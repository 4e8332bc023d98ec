"""Sample-size arithmetic of Theorem 1 (eq. prob_ver / percent_opt) and Theorem 3.

The confidence that the best of ``n`` i.i.d. samples lies in the ``100(1-epsilon)`` %-ile is
``1 - (1 - epsilon)**n``. These three functions convert between ``n``, ``epsilon`` and that
confidence. With the order-statistic argument ``rank`` (the r-th best / r-th largest sample
instead of the extreme one) the confidence is ``P[Bin(n, epsilon) >= rank]``; ``rank=1`` is the
paper's formula.
"""

from __future__ import annotations

import math

from nmpc_gap.certify._validation import check_positive_int, check_probability

__all__ = ["confidence", "confidence_unchecked", "samples_needed", "epsilon_for"]


def confidence_unchecked(n: int, epsilon: float, rank: int = 1) -> float:
    """:func:`confidence` for validated ``1 <= rank <= n``, ``epsilon`` in (0, 1] (hot path)."""
    if rank == 1:
        if epsilon == 1.0:
            return 1.0
        # -expm1(n*log1p(-eps)) is 1-(1-eps)^n without cancellation for tiny epsilon
        return float(-math.expm1(n * math.log1p(-epsilon)))
    from scipy import stats

    return float(stats.binom.sf(rank - 1, n, epsilon))


def confidence(n: int, epsilon: float, *, rank: int = 1) -> float:
    """Confidence ``1 - (1 - epsilon)**n`` of Theorem 1 (``rank=1``), or ``P[Bin(n, eps) >= rank]``.

    Parameters
    ----------
    n : int
        Number of i.i.d. samples (``N_p``, ``N_v`` or ``R`` in the paper).
    epsilon : float in (0, 1]
        Allowed probability mass of strictly better decisions (Theorem 1) or of larger gaps
        (Theorem 3).
    rank : int, default 1
        Use the ``rank``-th extreme sample; confidence is then ``P[Bin(n, epsilon) >= rank]``.
    """
    n = check_positive_int("n", n)
    epsilon = check_probability("epsilon", epsilon)
    rank = check_positive_int("rank", rank)
    if rank > n:
        raise ValueError(f"rank must be <= n, got rank={rank} with n={n}")
    return confidence_unchecked(n, epsilon, rank)


def samples_needed(epsilon: float, confidence: float, *, rank: int = 1) -> int:
    """Smallest ``n`` with ``confidence(n, epsilon, rank=rank) >= confidence``.

    For ``rank=1`` this is ``ceil(log(1-confidence) / log(1-epsilon))``, corrected by one step
    either way so that floating-point rounding never returns an ``n`` that misses the target
    (0.01/0.99 -> 459, 0.1083/0.7 -> 11, 0.1083/0.999 -> 61, 0.01/0.95 -> 299).
    """
    eps = check_probability("epsilon", epsilon)
    conf = check_probability("confidence", confidence, high_open=True)
    rank = check_positive_int("rank", rank)

    def ok(n: int) -> bool:
        return confidence_unchecked(n, eps, rank) >= conf

    if eps == 1.0:
        return rank
    if rank == 1:
        n = max(1, math.ceil(math.log1p(-conf) / math.log1p(-eps)))
    else:
        # normal-approximation start, then exact search
        n = max(rank, math.ceil((rank + 3 * math.sqrt(rank)) / eps))
    while n > rank and ok(n - 1):
        n -= 1
    while not ok(n):
        n += 1 if rank == 1 else max(1, n // 50)
    if rank > 1:  # refine after coarse steps
        while n > rank and ok(n - 1):
            n -= 1
    return int(n)


def epsilon_for(n: int, confidence: float, *, rank: int = 1) -> float:
    """Smallest ``epsilon`` that ``n`` samples certify at ``confidence``.

    ``rank=1``: ``1 - (1 - confidence)**(1/n)``; otherwise the ``epsilon`` solving
    ``P[Bin(n, epsilon) >= rank] = confidence`` (a Beta quantile).
    """
    n = check_positive_int("n", n)
    conf = check_probability("confidence", confidence, high_open=True)
    rank = check_positive_int("rank", rank)
    if rank > n:
        raise ValueError(f"rank must be <= n, got rank={rank} with n={n}")
    if rank == 1:
        return float(-math.expm1(math.log1p(-conf) / n))
    # P[Bin(n, e) >= r] = P[Beta(r, n-r+1) <= e]
    from scipy import stats

    return float(stats.beta.ppf(conf, rank, n - rank + 1))
