"""Which order statistic certifies: the rank ``k`` and the number ``R`` of environments.

Theorem 3 in its rank-``k`` form (:meth:`nmpc_gap.RepeatedGapCertificate.from_gaps`): the
``k``-th largest of ``R`` i.i.d. gaps bounds the ``1 - epsilon`` quantile of the gap with
confidence ``P[Bin(R, epsilon) >= k]``, which falls as ``k`` grows and rises with ``R``.
:func:`choose_rank` turns a request into ``(R, k)``:

* nothing requested: the paper's rank 1 (the largest gap) at ``R`` (default 459);
* a confidence: the largest ``k`` whose confidence reaches it with the given ``R`` (the tightest
  bound the data allow at that confidence);
* a confidence and a rank: the smallest ``R`` at which that rank reaches it (or the given ``R``,
  if it is at least that);
* a rank alone: that rank at the given ``R``, with whatever confidence it has.

A request no ``R`` or ``k`` can meet raises :class:`ConfidenceUnreachableError`.
"""

from __future__ import annotations

from dataclasses import dataclass

from nmpc_gap.certify._validation import check_positive_int, check_probability
from nmpc_gap.certify.sample_size import confidence as rank_confidence
from nmpc_gap.certify.sample_size import samples_needed

__all__ = ["PAPER_ENVIRONMENTS", "ConfidenceUnreachableError", "RankChoice", "largest_rank",
           "choose_rank", "table_sizes"]

PAPER_ENVIRONMENTS = 459
"""The paper's ``R``: confidence ``1 - 0.99^459 >= 0.99`` at ``epsilon = 0.01``, rank 1."""


class ConfidenceUnreachableError(ValueError):
    """The requested confidence cannot be reached with the given ``R`` (or rank)."""


@dataclass(frozen=True)
class RankChoice:
    """A resolved ``(R, k)``: ``n_environments``, ``rank`` and the ``confidence`` they give.

    ``requested`` is the confidence asked for (None: none was), ``how`` says how the pair was
    found (``"paper"``, ``"rank from R"``, ``"R from rank"``, ``"given"``).
    """

    n_environments: int
    rank: int
    epsilon: float
    confidence: float
    requested: float | None
    how: str

    @property
    def quantile_level(self) -> float:
        """``1 - k / (R + 1)``: the quantile of the gaps the ``k``-th largest of ``R`` sits at on
        average (the bound is near the ``1 - epsilon`` quantile when this is)."""
        return 1.0 - self.rank / (self.n_environments + 1)

    def describe(self) -> str:
        """One line: ``rank 78 of R = 10000: confidence P[Bin(10000, 0.01) >= 78] = 0.9903``."""
        form = (f"1 - (1 - {self.epsilon:g})^{self.n_environments}" if self.rank == 1 else
                f"P[Bin({self.n_environments}, {self.epsilon:g}) >= {self.rank}]")
        asked = "" if self.requested is None else f" (requested >= {self.requested:g})"
        return (f"rank {self.rank} of R = {self.n_environments} environments ({self.how}): "
                f"confidence {form} = {self.confidence:.6f}{asked}")


def largest_rank(n_environments: int, epsilon: float, confidence: float) -> int:
    """Largest ``k`` with ``P[Bin(R, epsilon) >= k] >= confidence``; 0 if even ``k = 1`` misses.

    The tail falls with ``k``, so this is a bisection over ``1..R`` (``O(log R)`` tails).
    """
    r = check_positive_int("n_environments", n_environments)
    eps = check_probability("epsilon", epsilon, high_open=True)
    conf = check_probability("confidence", confidence, high_open=True)
    if rank_confidence(r, eps, rank=1) < conf:
        return 0
    lo, hi = 1, r  # ok(lo); find the largest ok
    if rank_confidence(r, eps, rank=hi) >= conf:
        return hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if rank_confidence(r, eps, rank=mid) >= conf:
            lo = mid
        else:
            hi = mid
    return lo


def choose_rank(n_environments: int | None, epsilon: float, confidence: float | None = None,
                rank: int | None = None) -> RankChoice:
    """Resolve ``(R, k)`` from what was requested (module docstring); names a bad argument.

    Raises
    ------
    ConfidenceUnreachableError
        ``confidence`` is not reached by rank 1 at the given ``R``, or the given ``R`` is
        below the smallest one that reaches it at the given ``rank``.
    """
    eps = check_probability("epsilon", epsilon, high_open=True)
    n = None if n_environments is None else check_positive_int("n_environments", n_environments)
    k = None if rank is None else check_positive_int("rank", rank)
    if confidence is None:
        r = PAPER_ENVIRONMENTS if n is None else n
        k = 1 if k is None else k
        if k > r:
            raise ValueError(f"rank must be <= n_environments, got rank = {k} with R = {r}")
        return RankChoice(r, k, eps, rank_confidence(r, eps, rank=k), None,
                          "paper" if k == 1 else "given")
    conf = check_probability("confidence", confidence, high_open=True)
    if k is None:
        r = PAPER_ENVIRONMENTS if n is None else n
        best = largest_rank(r, eps, conf)
        if best == 0:
            raise ConfidenceUnreachableError(
                f"confidence {conf:g} is not reachable with R = {r} environments at epsilon = "
                f"{eps:g}: even rank 1 (the largest gap) gives 1 - (1 - epsilon)^R = "
                f"{rank_confidence(r, eps):.6g}; it needs R >= {samples_needed(eps, conf)}")
        return RankChoice(r, best, eps, rank_confidence(r, eps, rank=best), conf, "rank from R")
    needed = samples_needed(eps, conf, rank=k)
    if n is not None and n < needed:
        tail = rank_confidence(n, eps, rank=k) if k <= n else 0.0
        raise ConfidenceUnreachableError(
            f"confidence {conf:g} is not reachable with R = {n} environments at rank {k} "
            f"(epsilon = {eps:g}): P[Bin(R, epsilon) >= {k}] = {tail:.6g}; rank {k} needs "
            f"R >= {needed} (or leave R out to use that)")
    r = needed if n is None else n
    return RankChoice(r, k, eps, rank_confidence(r, eps, rank=k), conf,
                      "R from rank" if n is None else "given")


def table_sizes(epsilon: float, confidence: float) -> list[int]:
    """The ``R`` rows of ``nmpc-gap plan``'s table: the rank-1 minimum and ``m / epsilon`` for
    ``m`` in 10, 30, 50, 100 above it (459, 1000, 3000, 5000, 10000 at 0.01 / 0.99)."""
    eps = check_probability("epsilon", epsilon, high_open=True)
    conf = check_probability("confidence", confidence, high_open=True)
    first = samples_needed(eps, conf)
    more = {round(m / eps) for m in (10, 30, 50, 100)}
    return [first] + sorted(r for r in more if r > first)
