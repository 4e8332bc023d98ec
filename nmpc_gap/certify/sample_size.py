"""Sample-size arithmetic of Theorem 1 (eq. prob_ver / percent_opt) and Theorem 3.

The confidence that the best of ``n`` i.i.d. samples lies in the ``100(1-epsilon)`` %-ile is
``1 - (1 - epsilon)**n``. These three functions convert between ``n``, ``epsilon`` and that
confidence. With the order-statistic argument ``rank`` (the r-th best / r-th largest sample
instead of the extreme one) the confidence is ``P[Bin(n, epsilon) >= rank]``; ``rank=1`` is the
paper's formula.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from fractions import Fraction

from nmpc_gap.certify._validation import check_positive_int, check_probability

__all__ = ["confidence", "confidence_unchecked", "samples_needed", "epsilon_for"]

REFINE_LIMIT = 2**48
"""Up to this many samples :func:`samples_needed` refines the closed form by evaluating the
confidence at ``n - 1`` and ``n`` (a step or two). Beyond it the floating-point confidence
cannot tell ``n`` from ``n - 1`` any more (at ``2**53`` and above not even ``float(n)`` can),
so stepping by one would never end: the closed form, with a margin, is the answer."""

EXACT_FLOAT_INT = 2**53
"""Above this, consecutive integers are no longer distinct floats (and scipy's binomial tail
breaks down); the rank > 1 forms switch to the Poisson limit (see :func:`confidence`)."""

_MARGIN = Fraction(1) + Fraction(1, 2**50)
"""Relative margin (4 ulp) over the rounding of ``log1p(-c) / log1p(-eps)``: the closed form
times this never falls short of the exact ``log(1 - c) / log(1 - eps)``."""


def _times(n: int, x: float) -> float:
    """``n * x`` for a possibly huge int ``n`` (beyond float range: exactly, then rounded)."""
    try:
        return n * x
    except OverflowError:
        try:
            return float(n * Fraction(x))
        except OverflowError:
            return math.copysign(math.inf, x)


def _over(x: float, n: int) -> float:
    """``x / n`` for a possibly huge int ``n``."""
    try:
        return x / n
    except OverflowError:
        return float(Fraction(x) / n)


def _tail(n: int, epsilon: float, rank: int) -> float:
    """``P[Bin(n, epsilon) >= rank]`` for ``rank > 1``; the Poisson limit beyond 2**53."""
    from scipy import stats

    if n <= EXACT_FLOAT_INT:
        return float(stats.binom.sf(rank - 1, n, epsilon))
    # Poisson(lambda = -n log(1 - eps)): exact for rank 1, total-variation error <= lambda * eps
    lam = -_times(n, math.log1p(-epsilon))
    return float(stats.poisson.sf(float(rank - 1), lam))


@functools.lru_cache(maxsize=1024, typed=True)
def confidence_unchecked(n: int, epsilon: float, rank: int = 1) -> float:
    """:func:`confidence` for validated ``1 <= rank <= n``, ``epsilon`` in (0, 1] (hot path).

    Cached per ``(n, epsilon, rank)`` and argument type: a certificate per MPC step or
    benchmark trial repeats the same few pairs, and ``rank > 1`` calls scipy.
    """
    if rank == 1:
        if epsilon == 1.0:
            return 1.0
        # -expm1(n*log1p(-eps)) is 1-(1-eps)^n without cancellation for tiny epsilon
        return float(-math.expm1(_times(n, math.log1p(-epsilon))))
    return _tail(n, epsilon, rank)


def confidence(n: int, epsilon: float, *, rank: int = 1) -> float:
    """Confidence ``1 - (1 - epsilon)**n`` of Theorem 1 (``rank=1``), or ``P[Bin(n, eps) >= rank]``.

    Parameters
    ----------
    n : int
        Number of i.i.d. samples (``N_p``, ``N_v`` or ``R`` in the paper); any size (beyond
        ``2**53`` samples the rank > 1 form uses the Poisson limit with ``lambda = -n
        log(1 - epsilon)``, whose error is at most ``lambda * epsilon``).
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

    For ``rank=1`` this is the closed form ``ceil(log(1-confidence) / log1p(-epsilon))``,
    corrected by one step either way so that floating-point rounding never returns an ``n``
    that misses the target (0.01/0.99 -> 459, 0.1083/0.7 -> 11, 0.1083/0.999 -> 61, 0.01/0.95
    -> 299). Above :data:`REFINE_LIMIT` (``2**48``) samples, where the floating-point
    confidence no longer resolves single samples, it is the closed form computed exactly and
    raised by a relative margin of ``2**-50`` (never below the exact minimum), as a Python
    int of any size: ``samples_needed(1e-300, 0.99)`` is about ``4.6e300``. For ``rank > 1``
    the smallest ``n`` is found by bisection. Either way the answer comes at once.
    """
    eps = check_probability("epsilon", epsilon)
    conf = check_probability("confidence", confidence, high_open=True)
    rank = check_positive_int("rank", rank)

    def ok(n: int) -> bool:
        return confidence_unchecked(n, eps, rank) >= conf

    if eps == 1.0:
        return rank
    if rank > 1:
        return _samples_for_rank(ok, eps, rank)
    log_c, log_e = math.log1p(-conf), math.log1p(-eps)
    q = log_c / log_e  # inf when the quotient leaves the float range (epsilon ~ 1e-308)
    if q > REFINE_LIMIT:
        return math.ceil(Fraction(log_c) / Fraction(log_e) * _MARGIN)
    n = max(1, math.ceil(q))
    while n > 1 and ok(n - 1):
        n -= 1
    while not ok(n):
        n += 1
    return int(n)


def _samples_for_rank(ok: Callable[[int], bool], eps: float, rank: int) -> int:
    """Smallest ``n >= rank`` with ``ok(n)`` (monotone in ``n``), by bracketing and bisection.

    Beyond :data:`REFINE_LIMIT` the bisection stops once the bracket is narrower than
    ``2**-50`` of its upper end and returns that end (which satisfies ``ok``).
    """
    if ok(rank):
        return rank
    # normal-approximation start, then a bracket [lo, hi] with not ok(lo), ok(hi)
    hi = max(rank + 1, math.ceil(Fraction(rank + 3 * math.sqrt(rank)) / Fraction(eps)))
    lo = rank
    if ok(hi):
        mid = hi // 2
        while mid > lo and ok(mid):
            hi, mid = mid, mid // 2
        lo = max(lo, mid)
    else:
        while not ok(hi):
            lo, hi = hi, 2 * hi
    while hi - lo > 1:
        if hi > REFINE_LIMIT and (hi - lo) <= hi >> 50:
            break
        mid = (lo + hi) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return int(hi)


def epsilon_for(n: int, confidence: float, *, rank: int = 1) -> float:
    """Smallest ``epsilon`` that ``n`` samples certify at ``confidence``.

    ``rank=1``: ``1 - (1 - confidence)**(1/n)``; otherwise the ``epsilon`` solving
    ``P[Bin(n, epsilon) >= rank] = confidence`` (a Beta quantile; beyond ``2**53`` samples the
    Poisson limit of :func:`confidence`). Never 0: when the answer is below the smallest
    positive float, that float (a larger, hence still valid, epsilon) is returned.
    """
    n = check_positive_int("n", n)
    conf = check_probability("confidence", confidence, high_open=True)
    rank = check_positive_int("rank", rank)
    if rank > n:
        raise ValueError(f"rank must be <= n, got rank={rank} with n={n}")
    if rank == 1:
        eps = float(-math.expm1(_over(math.log1p(-conf), n)))
    else:
        from scipy import stats

        if n <= EXACT_FLOAT_INT:
            # P[Bin(n, e) >= r] = P[Beta(r, n-r+1) <= e]
            eps = float(stats.beta.ppf(conf, rank, n - rank + 1))
            if not abs(_tail(n, eps, rank) - conf) <= 1e-10:
                eps = _solve_tail(n, conf, rank)
        else:
            # P[Poisson(lam) >= r] = P[Gamma(r) <= lam], lam = -n log(1 - e)
            lam = float(stats.gamma.ppf(conf, float(rank)))
            eps = float(-math.expm1(-_over(lam, n)))
    return max(eps, math.ulp(0.0))


def _solve_tail(n: int, conf: float, rank: int) -> float:
    """The ``epsilon`` with ``P[Bin(n, epsilon) >= rank] = conf``, by root finding.

    scipy's incomplete-beta inverse loses accuracy for large ``n`` and ``rank`` (``n = 10**9``,
    ``rank = 1000``: an epsilon whose confidence is 0.95 instead of 0.99, an optimistic
    answer); the binomial tail itself stays accurate, so it is solved directly, starting
    from the Poisson guess, and the result is nudged up until it reaches ``conf``.
    """
    from scipy import optimize, stats

    def gap(e: float) -> float:
        return _tail(n, e, rank) - conf

    guess = float(stats.gamma.ppf(conf, float(rank))) / n
    lo, hi = guess / 2, min(1.0, 2 * guess)
    while gap(lo) > 0:
        lo /= 2
    while gap(hi) < 0 and hi < 1.0:
        hi = min(1.0, 2 * hi)
    eps = float(optimize.brentq(gap, lo, hi, xtol=math.ulp(0.0)))
    for _ in range(64):
        if gap(eps) >= 0:
            break
        eps = math.nextafter(eps, 1.0)
    return eps
