"""Optimality-gap bound by a second round of sampling (paper Section III-A, Theorem 2).

The variance function (eq. variance) is ``V(s) = min_{s_i in D} |J(s) - J(s_i)|`` for a subset
``D`` of the percentile run's information set ``I_1``. Its maximum ``V*_{N_v}`` over ``N_v``
fresh uniform samples exceeds the percentile solution's gap ``J(s*_{N_p}) - J*`` with confidence
``1 - (1 - epsilon)**N_v`` for every ``epsilon <= p`` (eq. prob_bound_gap), where ``p`` (eq.
min_prob) is the unknown probability mass of decisions whose variance exceeds the gap
(Assumption fairness). ``epsilon`` is therefore an *assumed* lower bound on ``p``.

``D`` and ``V`` are built by :mod:`nmpc_gap.certify.subsets`; given a reference optimum,
:func:`bound_gap` also estimates ``p`` for the same ``D`` (:mod:`nmpc_gap.certify.fairness`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.certify._validation import (
    NAN_POLICIES,
    as_generator,
    check_costs,
    check_positive_int,
    check_probability,
    real_array,
)
from nmpc_gap.certify.fairness import estimate_from_subset
from nmpc_gap.certify.percentile import (
    CostFunction,
    PercentileBatch,
    PercentileResult,
    result_from_costs,
    sample_rows,
)
from nmpc_gap.certify.records import (
    NOT_SERIALISED,
    SerializableCertificate,
)
from nmpc_gap.certify.sample_size import confidence_unchecked
from nmpc_gap.certify.spaces import Space, check_space
from nmpc_gap.certify.subsets import (
    SUBSET_RULES,
    check_gap,
    check_subset,
    max_variance,
    max_variance_rows,
    subset_extremes,
    subset_size,
    subset_unsorted,
    variance,
    variance_rows,
)

__all__ = [
    "GapCertificate",
    "GapBatch",
    "bound_gap",
    "bound_gap_batch",
    "certified_minimize",
]

_MIN = np.minimum.reduce  # the ufunc reductions: ~3x less call overhead than np.min / np.max
_MAX = np.maximum.reduce
_new = object.__new__
_GENERATOR = np.random.Generator


def _checked_extremes(raw: Any, n: int, nan_policy: str) -> tuple[np.ndarray, float, float]:
    """:func:`check_costs` plus the minimum and maximum, which the bound needs anyway.

    NaN propagates through ``minimum``/``maximum`` and an infinity is an extreme, so two finite
    extremes prove every cost finite; only otherwise does :func:`check_costs` scan (raise or
    replace by the worst cost).
    """
    arr = real_array(raw)
    if arr.shape == (n,):
        lo = float(_MIN(arr))
        hi = float(_MAX(arr))
        if math.isfinite(lo) and math.isfinite(hi):
            return arr, lo, hi
    arr = check_costs(arr, n, nan_policy=nan_policy)
    return arr, float(_MIN(arr)), float(_MAX(arr))


@dataclass(frozen=True, eq=False)
class GapCertificate(SerializableCertificate):
    """Theorem 2's probabilistic bound on the percentile solution's optimality gap.

    Attributes
    ----------
    bound : float
        ``V*_{N_v}``, the largest sampled variance: ``J(s*) - J* <= bound`` with probability at
        least ``confidence`` provided ``epsilon <= p`` (Assumption fairness).
    epsilon : float
        Assumed lower bound on ``p`` (eq. min_prob).
    confidence : float
        ``1 - (1 - epsilon)**N_v`` (eq. prob_bound_gap).
    n_samples : int
        ``N_v``.
    subset_size, subset_rule, subset_fraction
        How ``D`` was built from ``I_1``.
    solution_cost : float
        ``J(s*_{N_p})``; ``solution_cost - bound`` is then a probabilistic lower bound on ``J*``.
    n_percentile_samples : int
        ``N_p`` of the percentile run that produced ``I_1``.
    samples, values : ndarray or None
        ``I_2``: the verification decisions and their costs (not stored in JSON).
    subset_values : ndarray or None
        The costs of ``D``, in no particular order (not stored in JSON).
    variances : ndarray or None
        Eq. (variance) of every verification sample (property, computed on first access from
        ``values`` and ``subset_values``; ``bound`` is their maximum).
    p_hat, p_lower : float or None
        Only with ``bound_gap(..., reference_value=J*)``: held-out estimate of ``p`` (eq.
        min_prob) and its one-sided Clopper-Pearson lower bound at ``p_confidence`` (see
        :mod:`nmpc_gap.certify.fairness`); ``epsilon < p_lower`` supports Assumption fairness.
    p_confidence, reference_value : float or None
        Level of ``p_lower`` and the reference optimum used for the estimate.
    fairness_samples : int or None
        Number of held-out samples behind ``p_hat`` (separate from the ``N_v`` samples).
    """

    bound: float
    epsilon: float
    confidence: float
    n_samples: int
    subset_size: int
    subset_rule: str
    subset_fraction: float
    solution_cost: float
    n_percentile_samples: int
    samples: np.ndarray | None = field(default=None, metadata=NOT_SERIALISED)
    values: np.ndarray | None = field(default=None, metadata=NOT_SERIALISED)
    subset_values: np.ndarray | None = field(default=None, metadata=NOT_SERIALISED)
    p_hat: float | None = None
    p_lower: float | None = None
    p_confidence: float | None = None
    reference_value: float | None = None
    fairness_samples: int | None = None

    KIND: ClassVar[str] = "nmpc_gap.GapCertificate"
    SCHEMA_VERSION: ClassVar[int] = 1

    @functools.cached_property
    def variances(self) -> np.ndarray | None:
        """Eq. (variance) of every verification sample (None without ``values``)."""
        if self.values is None or self.subset_values is None:
            return None
        return variance(self.values, np.sort(self.subset_values))

    @property
    def fairness_supported(self) -> bool | None:
        """``epsilon < p_lower`` if a fairness estimate was made, else None."""
        if self.p_lower is None:
            return None
        return bool(self.epsilon < self.p_lower)

    @property
    def optimum_lower_bound(self) -> float:
        """``J(s*) - V*``: with the same confidence, ``J* >= optimum_lower_bound``."""
        return self.solution_cost - self.bound

    def holds(self, true_gap: float) -> bool:
        """Whether the bound covers a known true gap (for validation)."""
        return bool(self.bound >= true_gap)


@dataclass(frozen=True, eq=False)
class GapBatch:
    """Row-wise :func:`bound_gap` results for a :class:`PercentileBatch`.

    ``subset_values`` (T, |D|) holds each trial's subset costs ``D`` (in no particular order;
    ``subsets`` is them sorted, on first access) and ``values`` (T, N_v) the verification costs,
    so diagnostics (e.g. a fairness estimate of ``p`` for the same ``D``) need not rebuild them.
    ``variances`` (T, N_v) is computed on first access.
    """

    bounds: np.ndarray
    epsilon: float
    confidence: float
    n_samples: int
    subset_size: int
    subset_rule: str
    subset_values: np.ndarray
    values: np.ndarray

    def __len__(self) -> int:
        return int(self.bounds.shape[0])

    @functools.cached_property
    def subsets(self) -> np.ndarray:
        """Each trial's subset costs ``D``, sorted ascending, ``(T, |D|)``."""
        return np.sort(self.subset_values, axis=-1)

    @functools.cached_property
    def variances(self) -> np.ndarray:
        """Eq. (variance) of every verification sample, ``(T, N_v)``."""
        return variance_rows(self.values, self.subsets)


def _certificate(bound: float, epsilon: float, n_v: int, d: np.ndarray, subset_rule: str,
                 subset: float, result: PercentileResult, samples: np.ndarray,
                 values: np.ndarray, extra: dict[str, Any] | None = None) -> GapCertificate:
    """The :class:`GapCertificate` of validated parts (hot path: no dataclass ``__init__``).

    Every field is set, in field order, by one dict update (what ``GapCertificate(...)`` would
    store, without its per-field ``object.__setattr__``); ``extra`` overrides the fairness
    fields.
    """
    cert = _new(GapCertificate)
    cert.__dict__.update(
        bound=bound,
        epsilon=epsilon,
        confidence=confidence_unchecked(n_v, epsilon),
        n_samples=n_v,
        subset_size=d.shape[0],
        subset_rule=subset_rule,
        subset_fraction=subset,
        solution_cost=result.cost,
        n_percentile_samples=result.n_samples,
        samples=samples,
        values=values,
        subset_values=d,
        p_hat=None,
        p_lower=None,
        p_confidence=None,
        reference_value=None,
        fairness_samples=None,
    )
    if extra:
        cert.__dict__.update(extra)
    return cert


def _plain_args(subset: Any, subset_rule: Any, epsilon: Any, n_samples: Any,
                nan_policy: Any) -> bool:
    """Whether :func:`_check_common` would return its arguments unchanged (the usual call).

    Only exact ``float`` / ``int`` values strictly inside their ranges pass, so anything else
    goes through the full checks, in their order, with their errors.
    """
    return (type(subset) is float and 0.0 < subset < 1.0 and type(epsilon) is float
            and 0.0 < epsilon < 1.0 and type(n_samples) is int and n_samples >= 1
            and subset_rule in SUBSET_RULES and nan_policy in NAN_POLICIES)


def _check_common(subset: float, subset_rule: str, epsilon: float, n_samples: int,
                  nan_policy: str, n_name: str = "n_samples") -> tuple[float, float, int]:
    if _plain_args(subset, subset_rule, epsilon, n_samples, nan_policy):
        return subset, epsilon, n_samples
    subset = check_subset(subset, subset_rule)
    if nan_policy not in NAN_POLICIES:
        raise ValueError(f"nan_policy must be one of {NAN_POLICIES}, got {nan_policy!r}")
    return (
        subset,
        check_probability("epsilon", epsilon),
        check_positive_int(n_name, n_samples),
    )


def _check_fairness_args(
    result: PercentileResult, reference_value: float | None, fairness_samples: int | None,
    fairness_confidence: float | None, n_v: int,
) -> tuple[float, int, float] | None:
    """``(true gap, held-out samples, confidence)`` of the fairness estimate, or None."""
    if reference_value is None:
        if fairness_samples is not None or fairness_confidence is not None:
            raise ValueError(
                "fairness_samples and fairness_confidence need reference_value "
                f"(the optimum J*), got reference_value={reference_value!r}"
            )
        return None
    true_gap = check_gap(result.cost, reference_value)
    n_f = (
        n_v
        if fairness_samples is None
        else check_positive_int("fairness_samples", fairness_samples)
    )
    f_conf = (
        0.95
        if fairness_confidence is None
        else check_probability("fairness_confidence", fairness_confidence, high_open=True)
    )
    return true_gap, n_f, f_conf


def _verify(cost: CostFunction, samples: np.ndarray, n_v: int, nan_policy: str,
            d: np.ndarray, d_min: float, d_max: float) -> tuple[np.ndarray, float]:
    """The ``N_v`` verification costs of ``samples`` and Theorem 2's bound ``max_i V(s_i)``."""
    values, v_min, v_max = _checked_extremes(cost(samples), n_v, nan_policy)
    return values, max_variance(values, v_min, v_max, d, d_min, d_max)


def bound_gap(
    cost: CostFunction,
    space: Space,
    result: PercentileResult,
    n_samples: int,
    *,
    subset: float = 0.1,
    subset_rule: str = "best",
    epsilon: float = 0.01,
    rng: int | np.random.Generator | None = None,
    nan_policy: str = "raise",
    reference_value: float | None = None,
    fairness_samples: int | None = None,
    fairness_confidence: float | None = None,
) -> GapCertificate:
    """Bound the optimality gap of ``result`` by Theorem 2 (eqs. variance, prob_bound_gap).

    Parameters
    ----------
    cost, space
        The problem ``result`` was computed for.
    result : PercentileResult
        Output of :func:`percentile_minimize`; its costs form ``I_1``.
    n_samples : int
        ``N_v``, the number of fresh uniform verification samples.
    subset : float in (0, 1]
        Fraction ``chi`` of ``I_1`` kept in ``D``.
    subset_rule : {"best", "random", "all"}
        ``"best"`` (default) keeps the ``ceil(subset * N_p)`` lowest costs of ``I_1``. It is the
        default because it is the rule that reproduces the paper's benchmark table ("true success
        probability ~ 1"): measured over 2000 trials per function with ``N_p = N_v = 300`` and a
        10 % subset, the best-subset bound held in 99.6-100 % of trials, while a random subset
        held in only 0.5 % on 10-D Rastrigin and 58 % on Ackley (its ``p`` is below epsilon).
        ``"random"`` draws a uniform subset of that size, ``"all"`` uses all of ``I_1``.
    epsilon : float in (0, 1]
        Assumed lower bound on ``p`` (eq. min_prob); the paper uses 0.01.
    rng : int, Generator or None
    nan_policy : {"raise", "worst"}
        NaN/inf verification costs: raise, or treat NaN and ``+inf`` as the worst cost of the
        call (``-inf`` always raises).
    reference_value : float, optional
        A known optimum ``J*`` (calibration, TSP enumeration, benchmark function). When given,
        ``p`` (eq. min_prob) for this run's ``D`` is estimated on ``fairness_samples`` held-out
        uniform samples, drawn after and separately from the ``N_v`` verification samples (so
        the bound itself is the same as without it); ``p_hat``/``p_lower`` are stored on the
        certificate and :class:`nmpc_gap.certify.fairness.FairnessWarning` is issued when
        ``epsilon >= p_lower`` (see :mod:`nmpc_gap.certify.fairness`).
    fairness_samples : int, optional
        Held-out samples for that estimate (default: ``n_samples``).
    fairness_confidence : float in (0, 1), optional
        Level of the one-sided Clopper-Pearson bound ``p_lower`` (default 0.95).

    Returns
    -------
    GapCertificate
        ``bound`` with ``confidence = 1 - (1 - epsilon)**N_v``.
    """
    subset, epsilon, n_v = _check_common(subset, subset_rule, epsilon, n_samples,
                                         nan_policy)
    if not isinstance(result, PercentileResult):
        raise TypeError(f"result must be a PercentileResult, got {type(result).__name__}")
    fair = _check_fairness_args(result, reference_value, fairness_samples, fairness_confidence,
                                n_v)
    check_space(space)
    g = as_generator(rng)
    d, d_min, d_max = subset_extremes(result.costs, subset, subset_rule, g)
    samples = space.sample(n_v, g)
    values, bound = _verify(cost, samples, n_v, nan_policy, d, d_min, d_max)
    extra: dict[str, Any] = {}
    if fair is not None:
        true_gap, n_f, f_conf = fair
        est = estimate_from_subset(cost, space, np.sort(d), true_gap, float(reference_value),
                                   n_f, f_conf, g, subset_rule, nan_policy)
        extra = {
            "p_hat": est.p_hat,
            "p_lower": est.p_lower,
            "p_confidence": f_conf,
            "reference_value": float(reference_value),
            "fairness_samples": n_f,
        }
        est.check(epsilon, stacklevel=3)
    return _certificate(bound, epsilon, n_v, d, subset_rule, subset, result, samples, values,
                        extra)


def certified_minimize(
    cost: CostFunction,
    space: Space,
    n_samples: int,
    n_verify: int,
    *,
    subset: float = 0.1,
    subset_rule: str = "best",
    epsilon: float = 0.01,
    rng: int | np.random.Generator | None = None,
    nan_policy: str = "raise",
    tie_break: CostFunction | None = None,
) -> tuple[PercentileResult, GapCertificate]:
    """Theorem 1 and Theorem 2 in one call: the percentile solution and its gap certificate.

    The same procedure as :func:`~nmpc_gap.percentile_minimize` followed by :func:`bound_gap`
    (one benchmark-table trial, or one MPC step with its certificate), with one draw of the
    ``n_samples + n_verify`` uniform decisions: the first ``n_samples`` are ``I_1``, the rest the
    verification samples ``I_2``. Both are i.i.d. uniform and independent of each other, which
    is all Theorem 2 asks; the cost is still evaluated on ``I_1`` and on ``I_2`` separately
    (``D`` is chosen from ``I_1``'s costs). For the fairness estimate (``reference_value=``)
    use the two calls.

    Returns
    -------
    (PercentileResult, GapCertificate)
        Equal in distribution to ``r = percentile_minimize(...)``, ``bound_gap(..., r, ...)``
        (the random draws differ: one draw here, two there).

    Examples
    --------
    >>> import numpy as np
    >>> from nmpc_gap import Box, certified_minimize
    >>> res, cert = certified_minimize(lambda X: (X**2).sum(1), Box([-1, -1], [1, 1]), 300, 300,
    ...                                rng=0)
    >>> bool(cert.bound >= res.cost - 0.0), round(cert.confidence, 3)
    (True, 0.951)
    """
    if type(n_samples) is int and n_samples >= 1 and _plain_args(
            subset, subset_rule, epsilon, n_verify, nan_policy):  # nothing to convert
        n_p, n_v = n_samples, n_verify
    else:
        n_p = check_positive_int("n_samples", n_samples)
        subset, epsilon, n_v = _check_common(subset, subset_rule, epsilon, n_verify, nan_policy,
                                             "n_verify")
    check_space(space)
    g = rng if type(rng) is _GENERATOR else as_generator(rng)
    drawn = space.sample(n_p + n_v, g)
    samples = drawn[:n_p]
    costs = real_array(cost(samples))
    if subset_rule == "best" and costs.shape == (n_p,):
        # the sort that picks D also proves the costs finite (NaN sorts last, -inf first)
        ordered = costs.copy()  # np.sort's own two steps, without its dispatch
        ordered.sort()
        d_min = ordered.item(0)
        if not (math.isfinite(d_min) and math.isfinite(ordered.item(-1))):
            costs = check_costs(costs, n_p, nan_policy=nan_policy)
            ordered = np.sort(costs)
            d_min = ordered.item(0)
        k = subset_size(subset, n_p)
        d = ordered[:k]
        d_max = ordered.item(k - 1)
    else:
        costs = check_costs(costs, n_p, nan_policy=nan_policy)
        d, d_min, d_max = subset_extremes(costs, subset, subset_rule, g)
    result = result_from_costs(samples, costs, tie_break)
    verify = drawn[n_p:]
    values, v_min, v_max = _checked_extremes(cost(verify), n_v, nan_policy)
    bound = max_variance(values, v_min, v_max, d, d_min, d_max)
    return result, _certificate(bound, epsilon, n_v, d, subset_rule, subset, result, verify,
                                values)


def bound_gap_batch(
    cost: CostFunction,
    space: Space,
    batch: PercentileBatch,
    n_samples: int,
    *,
    subset: float = 0.1,
    subset_rule: str = "best",
    epsilon: float = 0.01,
    rng: int | np.random.Generator | None = None,
    nan_policy: str = "raise",
) -> GapBatch:
    """:func:`bound_gap` for every trial of a :class:`PercentileBatch`, with one cost call."""
    subset, epsilon, n_v = _check_common(subset, subset_rule, epsilon, n_samples,
                                         nan_policy)
    if not isinstance(batch, PercentileBatch):
        raise TypeError(f"batch must be a PercentileBatch, got {type(batch).__name__}")
    check_space(space)
    g = as_generator(rng)
    t = batch.n_trials
    d = subset_unsorted(batch.costs, subset, subset_rule, g)
    _, values = sample_rows(cost, space, t, n_v, g, nan_policy)
    return GapBatch(
        bounds=max_variance_rows(values, d),
        epsilon=epsilon,
        confidence=confidence_unchecked(n_v, epsilon),
        n_samples=n_v,
        subset_size=int(d.shape[1]),
        subset_rule=subset_rule,
        subset_values=d,
        values=values,
    )

