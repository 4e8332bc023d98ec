"""A-posteriori percentile certificate for any candidate solution (IPOPT, MPPI, a human, ...).

For a fixed candidate ``x`` let ``eps_x = V(F(x))`` be the volume fraction of strictly better
decisions (eqs. volume_fraction, falsifying_set). Of ``N`` fresh uniform samples, the number
``k`` with ``J(s_i) < J(x)`` is ``Bin(N, eps_x)``, so the one-sided Clopper-Pearson bound

    ``eps_x <= BetaInv(c; k + 1, N - k)``   with confidence ``c``

(Clopper & Pearson 1934; ``= 1`` when ``k = N``) certifies that ``x`` is in the
``100 q`` %-ile, ``q = 1 - BetaInv(c; k + 1, N - k)``. For ``k = 0`` this is Theorem 1's
``1 - (1 - c)**(1/N)`` (eq. percent_opt), and in general the confidence that ``eps_x <= eps`` is
``P[Bin(N, eps) >= k + 1]``, the order-statistic form of :func:`nmpc_gap.confidence`.
The candidate must not depend on the ``N`` samples (draw them after ``x`` is fixed).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.certify import sample_size
from nmpc_gap.certify._validation import (
    as_generator,
    check_costs,
    check_positive_int,
    check_probability,
    real_array,
)
from nmpc_gap.certify.binomial import clopper_pearson_upper
from nmpc_gap.certify.percentile import CostFunction
from nmpc_gap.certify.records import NOT_SERIALISED, SerializableCertificate
from nmpc_gap.certify.spaces import Space, check_space

__all__ = ["SolutionCertificate", "certify_solution", "percentile_lower_bound"]


def percentile_lower_bound(n_better: Any, n_samples: Any, confidence: float) -> Any:
    """``1 - BetaInv(confidence; k + 1, N - k)`` (0 when ``k = N``); vectorised over ``k``."""
    k = np.asarray(n_better)
    n = np.asarray(n_samples)
    if np.any(k < 0) or np.any(k > n) or np.any(n < 1):
        raise ValueError(f"need 0 <= n_better <= n_samples and n_samples >= 1, got {k}/{n}")
    out = 1.0 - np.asarray(clopper_pearson_upper(k, n, confidence))
    return float(out) if out.ndim == 0 else out


@dataclass(frozen=True, eq=False)
class SolutionCertificate(SerializableCertificate):
    """``V(F(x)) <= 1 - percentile`` with probability at least ``confidence``.

    Attributes
    ----------
    percentile : float
        Certified level ``q``: ``x`` is in the ``100 q`` %-ile (at most ``1 - q`` of the space
        is strictly better).
    confidence : float
        Confidence of that statement.
    n_samples : int
        ``N`` fresh uniform samples.
    n_better : int
        ``k``, samples strictly better than ``x`` (with ``nan_policy="worst"``, NaN samples
        are counted here too).
    n_ties : int
        Samples with exactly ``J(x)`` (not counted as better; matters on discrete spaces).
    solution_cost : float
        ``J(x)``.
    x : ndarray or None
        The candidate (not stored in JSON).
    """

    percentile: float
    confidence: float
    n_samples: int
    n_better: int
    n_ties: int
    solution_cost: float
    x: np.ndarray | None = field(default=None, metadata=NOT_SERIALISED)

    KIND: ClassVar[str] = "nmpc_gap.SolutionCertificate"
    SCHEMA_VERSION: ClassVar[int] = 1

    @property
    def epsilon(self) -> float:
        """``1 - percentile``: certified upper bound on the fraction of better decisions."""
        return 1.0 - self.percentile

    @property
    def fraction_better(self) -> float:
        """Point estimate ``k / N`` of that fraction (no confidence attached)."""
        return self.n_better / self.n_samples

    def confidence_at(self, epsilon: float) -> float:
        """Confidence that ``V(F(x)) <= epsilon``: ``P[Bin(N, epsilon) >= k + 1]``."""
        eps = check_probability("epsilon", epsilon)
        if self.n_better >= self.n_samples:
            return 0.0
        return sample_size.confidence(self.n_samples, eps, rank=self.n_better + 1)


def certify_solution(
    cost: CostFunction,
    space: Space,
    x: Any,
    n_samples: int,
    *,
    confidence: float = 0.95,
    rng: int | np.random.Generator | None = None,
    nan_policy: str = "raise",
) -> SolutionCertificate:
    """Certify the percentile of any candidate ``x`` with ``n_samples`` fresh uniform samples.

    Parameters
    ----------
    cost : callable
        Vectorised cost ``(n, dim) -> (n,)``.
    space : Space
        Decision space; ``x`` must lie in it. The samples are uniform on it: in volume for a
        :class:`~nmpc_gap.Box` or :class:`~nmpc_gap.Annulus`, over the *distinct* elements
        of a :class:`~nmpc_gap.Finite` set (duplicated rows are dropped, so they do not
        weigh twice), so ``percentile`` refers to that law.
    x : array_like of shape (dim,)
        The candidate (from any solver). It must not have been chosen using these samples.
    n_samples : int
        ``N``.
    confidence : float in (0, 1), default 0.95
        Confidence ``c`` of the certificate (the package's default level, as for
        :func:`~nmpc_gap.estimate_p` and the extreme-value interval).
    rng : int, Generator or None
    nan_policy : {"raise", "worst"}
        For the samples' costs; a non-finite ``J(x)`` always raises. ``"raise"`` refuses NaN and
        infinite sample costs. ``"worst"`` keeps the certificate conservative: a ``+inf`` sample
        is worse than ``x`` (not counted), while a NaN sample is counted as *strictly better*
        than ``x``, because an undefined cost is no evidence that ``x`` beats that decision;
        counting it as not better would certify a higher percentile than the data support.
        A ``-inf`` sample (better than any ``x``, but not rankable) raises under either
        policy.

    Returns
    -------
    SolutionCertificate
        ``percentile = 1 - BetaInv(c; k + 1, N - k)``.

    Examples
    --------
    >>> import numpy as np
    >>> from nmpc_gap import Box, certify_solution
    >>> cert = certify_solution(lambda X: (X**2).sum(1), Box([-1, -1], [1, 1]), [0.0, 0.0],
    ...                         299, confidence=0.95, rng=0)
    >>> cert.n_better, round(cert.percentile, 3)
    (0, 0.99)
    """
    n = check_positive_int("n_samples", n_samples)
    conf = check_probability("confidence", confidence, high_open=True)
    check_space(space)
    arr = np.asarray(x)
    if arr.ndim != 1 or arr.shape[0] != space.dim:
        raise ValueError(f"x must have shape ({space.dim},), got shape {arr.shape}")
    if not bool(np.asarray(space.contains(arr[None, :])).reshape(-1)[0]):
        raise ValueError(f"x must lie in the decision space {space!r}, got {arr.tolist()}")
    jx = check_costs(cost(arr[None, :]), 1, name="cost(x)")
    jx = float(jx[0])
    samples = space.sample(n, as_generator(rng))
    raw = real_array(cost(samples))
    check_costs(raw, n, nan_policy=nan_policy)  # shape, and refuses what the policy refuses
    # on the raw costs: NaN counts as better (conservative), +inf is worse, -inf has raised
    k = int(np.count_nonzero((raw < jx) | np.isnan(raw)))
    ties = int(np.count_nonzero(raw == jx))
    return SolutionCertificate(
        percentile=percentile_lower_bound(k, n, conf),
        confidence=conf,
        n_samples=n,
        n_better=k,
        n_ties=ties,
        solution_cost=jx,
        x=arr.copy(),
    )
