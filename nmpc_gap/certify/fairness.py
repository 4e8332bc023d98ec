"""Diagnostic for Assumption fairness (paper eqs. fairness, min_prob) when ``J*`` is known.

Theorem 2 holds for ``epsilon <= p``, where ``p = P_{s ~ U[S]}[V(s) > J(s*) - J*]`` (eq. min_prob)
is the probability mass of decisions whose variance exceeds the percentile solution's gap. ``p``
is unknown in use; when a reference optimum ``J*`` is available (a calibration, the TSP
enumeration, a benchmark function) it can be estimated from ``n`` *held-out* uniform samples
(independent of the ``N_v`` verification samples): with ``k`` of them above the gap,

* ``p_hat = k / n`` and
* the one-sided Clopper-Pearson lower bound ``p_lower = BetaInv(1 - c; k, n - k + 1)``
  (``0`` if ``k = 0``), so ``P[p >= p_lower] >= c`` (Clopper & Pearson, Biometrika 1934).

When ``epsilon >= p_lower`` the data do not support ``epsilon <= p`` at level ``c``, and
:class:`FairnessWarning` is issued. ``p`` is counted with the strict inequality of eq. min_prob
(``V(s) > gap``), which can only understate the probability ``P[V(s) >= gap]`` that the
theorem's event actually needs.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from nmpc_gap.certify._validation import as_generator, check_positive_int, check_probability
from nmpc_gap.certify.binomial import clopper_pearson_lower
from nmpc_gap.certify.percentile import CostFunction, PercentileBatch, PercentileResult, sample_rows
from nmpc_gap.certify.records import SerializableCertificate
from nmpc_gap.certify.spaces import Space, check_space
from nmpc_gap.certify.subsets import (
    check_gap,
    check_subset,
    count_exceeding,
    subset_costs,
    variance,
)

__all__ = [
    "FairnessWarning",
    "FairnessEstimate",
    "FairnessBatch",
    "clopper_pearson_lower",
    "estimate_p",
    "estimate_p_batch",
    "estimate_from_subset",
    "check_fairness",
]


class FairnessWarning(UserWarning):
    """The chosen ``epsilon`` is not below the lower confidence bound on ``p`` (eq. min_prob):
    Theorem 2's confidence is not supported by the held-out data."""


@dataclass(frozen=True, eq=False)
class FairnessEstimate(SerializableCertificate):
    """Held-out estimate of ``p`` (eq. min_prob) for one percentile run and one subset ``D``.

    Attributes
    ----------
    p_hat : float
        ``n_exceed / n_samples``.
    p_lower : float
        One-sided Clopper-Pearson lower bound on ``p`` at ``confidence``.
    n_samples : int
        Held-out uniform samples used.
    n_exceed : int
        How many had ``V(s) > gap``.
    confidence : float
        Level of ``p_lower``.
    gap : float
        ``J(s*) - reference_value``, the true gap the estimate refers to.
    reference_value : float
        The reference optimum ``J*``.
    subset_rule : str
    subset_size : int
        How ``D`` was built.
    """

    p_hat: float
    p_lower: float
    n_samples: int
    n_exceed: int
    confidence: float
    gap: float
    reference_value: float
    subset_rule: str
    subset_size: int

    KIND: ClassVar[str] = "nmpc_gap.FairnessEstimate"
    SCHEMA_VERSION: ClassVar[int] = 1

    def supports(self, epsilon: float) -> bool:
        """Whether ``epsilon < p_lower`` (Assumption fairness supported at ``confidence``)."""
        eps = check_probability("epsilon", epsilon)
        return bool(eps < self.p_lower)

    def check(self, epsilon: float, *, stacklevel: int = 2) -> bool:
        """:meth:`supports`, issuing :class:`FairnessWarning` when it is False."""
        ok = self.supports(epsilon)
        if not ok:
            warnings.warn(fairness_message(epsilon, self.p_hat, self.p_lower, self.confidence,
                                           self.n_samples),
                          FairnessWarning, stacklevel=stacklevel)
        return ok


def fairness_message(
    epsilon: float, p_hat: float, p_lower: float, confidence: float, n_samples: int
) -> str:
    """Text of the :class:`FairnessWarning`."""
    return (
        f"epsilon={epsilon:g} is not below the {confidence:g} lower confidence bound "
        f"p_lower={p_lower:.4g} on p (p_hat={p_hat:.4g} from {n_samples} held-out samples): "
        "Assumption fairness (epsilon <= p) is not supported, so Theorem 2's confidence may "
        "not hold; use a smaller epsilon (and a larger N_v), another subset rule, or more "
        "held-out samples"
    )


def check_fairness(epsilon: float, estimate: FairnessEstimate, *, stacklevel: int = 2) -> bool:
    """Warn (:class:`FairnessWarning`) unless ``epsilon < estimate.p_lower``; return that test."""
    if not isinstance(estimate, FairnessEstimate):
        raise TypeError(f"estimate must be a FairnessEstimate, got {type(estimate).__name__}")
    return estimate.check(epsilon, stacklevel=stacklevel + 1)


def estimate_from_subset(
    cost: CostFunction,
    space: Space,
    d: np.ndarray,
    gap: float,
    reference_value: float,
    n_samples: int,
    confidence: float,
    g: np.random.Generator,
    subset_rule: str,
    nan_policy: str = "raise",
) -> FairnessEstimate:
    """:func:`estimate_p` for an already built sorted subset ``d`` and validated arguments.

    ``gap`` is the true gap (:func:`~nmpc_gap.certify.subsets.check_gap`); ``bound_gap`` calls
    this with the very ``D`` of its bound.
    """
    k = count_exceeding(cost, space, d, gap, n_samples, g, nan_policy)
    return FairnessEstimate(
        p_hat=k / n_samples,
        p_lower=clopper_pearson_lower(k, n_samples, confidence),
        n_samples=n_samples,
        n_exceed=k,
        confidence=confidence,
        gap=gap,
        reference_value=float(reference_value),
        subset_rule=subset_rule,
        subset_size=int(d.shape[0]),
    )


def _check_estimate_args(
    subset: float, subset_rule: str, confidence: float, n_samples: int
) -> tuple[float, float, int]:
    return (
        check_subset(subset, subset_rule),
        check_probability("confidence", confidence, high_open=True),
        check_positive_int("n_samples", n_samples),
    )


def estimate_p(
    cost: CostFunction,
    space: Space,
    result: PercentileResult,
    reference_value: float,
    n_samples: int,
    *,
    subset: float = 0.1,
    subset_rule: str = "best",
    confidence: float = 0.95,
    rng: int | np.random.Generator | None = None,
    nan_policy: str = "raise",
) -> FairnessEstimate:
    """Estimate ``p`` of eq. min_prob for ``result`` from ``n_samples`` held-out uniform samples.

    Parameters
    ----------
    cost, space, result
        The problem and its percentile run (``I_1``).
    reference_value : float
        The optimum ``J*`` (or a trusted value at most ``J(s*)``); the gap is
        ``result.cost - reference_value``.
    n_samples : int
        Held-out samples; keep them separate from Theorem 2's ``N_v`` samples.
    subset, subset_rule
        ``D`` as in :func:`nmpc_gap.bound_gap`. With ``"random"`` a fresh random subset is
        drawn here, so the estimate is for *a* random subset, not the one a separate
        ``bound_gap`` call drew; pass ``reference_value=`` to ``bound_gap`` for the same ``D``.
    confidence : float in (0, 1)
        Level of the one-sided Clopper-Pearson bound ``p_lower``.

    Returns
    -------
    FairnessEstimate
        Call ``.check(epsilon)`` to warn when ``epsilon >= p_lower``.
    """
    if not isinstance(result, PercentileResult):
        raise TypeError(f"result must be a PercentileResult, got {type(result).__name__}")
    subset, conf, n = _check_estimate_args(subset, subset_rule, confidence, n_samples)
    check_space(space)
    gap = check_gap(result.cost, reference_value)
    g = as_generator(rng)
    d = subset_costs(result.costs, subset, subset_rule, g)
    return estimate_from_subset(cost, space, d, gap, float(reference_value), n, conf, g,
                                 subset_rule, nan_policy)


@dataclass(frozen=True, eq=False)
class FairnessBatch:
    """Row-wise :func:`estimate_p` for a :class:`PercentileBatch`: arrays of shape ``(T,)``."""

    p_hat: np.ndarray
    p_lower: np.ndarray
    n_exceed: np.ndarray
    gap: np.ndarray
    n_samples: int
    confidence: float
    subset_rule: str

    def supports(self, epsilon: float) -> np.ndarray:
        """Boolean ``(T,)``: ``epsilon < p_lower`` per trial."""
        return check_probability("epsilon", epsilon) < self.p_lower


def estimate_p_batch(
    cost: CostFunction,
    space: Space,
    batch: PercentileBatch,
    reference_value: float,
    n_samples: int,
    *,
    subset: float = 0.1,
    subset_rule: str = "best",
    confidence: float = 0.95,
    rng: int | np.random.Generator | None = None,
    nan_policy: str = "raise",
    subsets: np.ndarray | None = None,
) -> FairnessBatch:
    """:func:`estimate_p` for every trial of ``batch``, with one cost call.

    For ``"best"`` and ``"all"`` the subset equals the one :func:`nmpc_gap.bound_gap_batch`
    uses; for ``"random"`` a fresh random subset per trial is drawn (same law, other draw)
    unless ``subsets`` gives the sorted subset costs ``(T, |D|)`` to use (e.g. the very subsets
    of a ``bound_gap_batch`` call, rebuilt with :func:`nmpc_gap.certify.subsets.subset_costs`).
    """
    if not isinstance(batch, PercentileBatch):
        raise TypeError(f"batch must be a PercentileBatch, got {type(batch).__name__}")
    subset, conf, n = _check_estimate_args(subset, subset_rule, confidence, n_samples)
    check_space(space)
    gaps = np.array([check_gap(c, reference_value) for c in batch.cost])
    g = as_generator(rng)
    t = batch.n_trials
    if subsets is None:
        d = subset_costs(batch.costs, subset, subset_rule, g)
    else:
        d = np.asarray(subsets, dtype=float)
        if d.ndim != 2 or d.shape[0] != t or d.shape[1] < 1:
            raise ValueError(f"subsets must have shape ({t}, |D|), got shape {d.shape}")
        if np.any(np.diff(d, axis=1) < 0):
            raise ValueError("subsets must be sorted ascending along each row")
    _, values = sample_rows(cost, space, t, n, g, nan_policy)
    k = np.array([np.count_nonzero(variance(values[i], d[i]) > gaps[i]) for i in range(t)])
    return FairnessBatch(
        p_hat=k / n,
        p_lower=np.asarray(clopper_pearson_lower(k, n, conf), dtype=float).reshape(t),
        n_exceed=k,
        gap=gaps,
        n_samples=n,
        confidence=conf,
        subset_rule=subset_rule,
    )
