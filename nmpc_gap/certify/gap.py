"""Optimality-gap bound by a second round of sampling (paper Section III-A, Theorem 2).

The variance function (eq. variance) is ``V(s) = min_{s_i in D} |J(s) - J(s_i)|`` for a subset
``D`` of the percentile run's information set ``I_1``. Its maximum ``V*_{N_v}`` over ``N_v``
fresh uniform samples exceeds the percentile solution's gap ``J(s*_{N_p}) - J*`` with confidence
``1 - (1 - epsilon)**N_v`` for every ``epsilon <= p`` (eq. prob_bound_gap), where ``p`` (eq.
min_prob) is the unknown probability mass of decisions whose variance exceeds the gap
(Assumption fairness). ``epsilon`` is therefore an *assumed* lower bound on ``p``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.certify import sample_size
from nmpc_gap.certify._records import field_defaults, trusted
from nmpc_gap.certify._validation import (
    NAN_POLICIES,
    as_generator,
    check_costs,
    check_positive_int,
    check_probability,
)
from nmpc_gap.certify.percentile import (
    _NO_DEFAULTS,
    CostFunction,
    PercentileBatch,
    PercentileResult,
    _select,
)
from nmpc_gap.certify.records import SerializableCertificate
from nmpc_gap.certify.spaces import Space

__all__ = [
    "SUBSET_RULES",
    "GapCertificate",
    "GapBatch",
    "bound_gap",
    "bound_gap_batch",
    "certified_minimize",
    "subset_costs",
    "variance",
]

SUBSET_RULES = ("best", "random", "all")


def _subset_size(subset: float, n_p: int) -> int:
    return max(1, math.ceil(subset * n_p - 1e-9))


def subset_costs(
    costs: np.ndarray, subset: float = 0.1, subset_rule: str = "best", rng: Any = None
) -> np.ndarray:
    """Sorted costs of the subset ``D`` of ``I_1`` used by the variance function.

    ``"best"``: the ``ceil(subset * N_p)`` lowest costs; ``"random"``: a uniform random subset of
    that size; ``"all"``: every cost of ``I_1`` (``subset`` is then ignored).
    """
    if subset_rule not in SUBSET_RULES:
        raise ValueError(f"subset_rule must be one of {SUBSET_RULES}, got {subset_rule!r}")
    subset = check_probability("subset", subset)
    g = as_generator(rng) if subset_rule == "random" else None
    d = _subset_unsorted(np.asarray(costs, dtype=float), subset, subset_rule, g)
    return np.sort(d, axis=-1)


def variance(values: np.ndarray, sorted_subset: np.ndarray) -> np.ndarray:
    """Eq. (variance): ``min_j |values_i - D_j|`` by binary search in the sorted subset costs.

    ``sorted_subset`` must be sorted ascending (as :func:`subset_costs` returns it). Costs are
    padded with -inf/+inf so each value lies between two neighbours ``lo <= v <= hi`` and the
    nearest is ``min(v - lo, hi - v)``: ``O((N_v + |D|) log |D|)``, no ``N_v x |D|`` matrix.
    """
    d = np.concatenate(([-np.inf], sorted_subset, [np.inf]))
    pos = np.searchsorted(d, values)
    above = d[pos]
    above -= values
    pos -= 1
    below = values - d[pos]
    return np.minimum(above, below, out=above)


def _subset_unsorted(
    costs: np.ndarray, subset: float, subset_rule: str, g: np.random.Generator | None
) -> np.ndarray:
    """:func:`subset_costs` without the final sort (validated arguments; hot path)."""
    n_p = costs.shape[-1]
    if subset_rule == "all":
        return costs
    k = _subset_size(subset, n_p)
    if subset_rule == "best":
        return np.partition(costs, k - 1, axis=-1)[..., :k] if k < n_p else costs
    if costs.ndim == 1:
        return costs[g.choice(n_p, size=k, replace=False)]
    keys = g.random(costs.shape)
    idx = np.argpartition(keys, k - 1, axis=-1)[..., :k]
    return np.take_along_axis(costs, idx, axis=-1)


def _checked_extremes(raw: Any, n: int, nan_policy: str) -> tuple[np.ndarray, float, float]:
    """:func:`check_costs` plus the minimum and maximum, which the bound needs anyway.

    NaN propagates through ``minimum``/``maximum`` and an infinity is an extreme, so two finite
    extremes prove every cost finite; only otherwise does :func:`check_costs` scan (raise or
    replace by the worst cost).
    """
    arr = np.asarray(raw, dtype=float)
    if arr.shape == (n,):
        lo = float(_MIN(arr))
        hi = float(_MAX(arr))
        if math.isfinite(lo) and math.isfinite(hi):
            return arr, lo, hi
    arr = check_costs(arr, n, nan_policy=nan_policy)
    return arr, float(_MIN(arr)), float(_MAX(arr))


_MIN = np.minimum.reduce  # the ufunc reductions: ~3x less call overhead than np.min / np.max
_MAX = np.maximum.reduce


def _subset_extremes(
    costs: np.ndarray, subset: float, subset_rule: str, g: np.random.Generator
) -> tuple[np.ndarray, float, float]:
    """One trial's ``D`` with ``min D`` and ``max D``.

    For the "best" rule ``D`` is the head of the sorted costs (numpy's vectorised sort of 300
    costs takes no longer than a partition), so both extremes come for free.
    """
    if subset_rule == "best":
        k = _subset_size(subset, costs.shape[0])
        d = np.sort(costs)[:k]
        return d, float(d[0]), float(d[-1])
    d = _subset_unsorted(costs, subset, subset_rule, g)
    return d, float(_MIN(d)), float(_MAX(d))


def _bound(values: np.ndarray, v_min: float, v_max: float, d: np.ndarray, d_min: float,
           d_max: float) -> float:
    """``max_i V(s_i)`` (eq. variance) for one trial, ``d`` the subset costs in any order.

    Exact without the search in the usual case: a value above ``max D`` has
    ``V = v - max D`` and one below ``min D`` has ``V = min D - v`` (the same floating-point
    operations as :func:`variance`), so the largest of those is ``outer = max(v_max - max D,
    min D - v_min)``; a value inside ``[min D, max D]`` has ``V`` at most half the width of ``D``
    (plus one rounding, relative 1e-16). If ``outer >= max D - min D`` the bound is therefore
    ``outer``; otherwise the full :func:`variance` decides.
    """
    outer = max(v_max - d_max, d_min - v_min)
    if outer >= d_max - d_min:
        return outer
    return float(_MAX(variance(values, np.sort(d))))


def _variance_rows(values: np.ndarray, subset: np.ndarray) -> np.ndarray:
    """Row-wise :func:`variance` for ``values`` (T, N_v) against ``subset`` (T, k), exactly.

    Each row's subset costs and values are sorted together (stable, a subset cost ahead of an
    equal value); the nearest subset cost below and above every value are then running maxima
    / minima of subset positions, so ``V = min(v - below, above - v)`` uses exactly the
    operations of :func:`variance`, with no ``N_v x k`` matrix and no row shifting.
    ``subset`` need not be sorted.
    """
    t, k = subset.shape
    n = values.shape[1]
    cat = np.concatenate([subset, values], axis=1)
    order = np.argsort(cat, axis=1, kind="stable")
    srt = np.take_along_axis(cat, order, axis=1)
    is_d = order < k
    pos = np.broadcast_to(np.arange(k + n), (t, k + n))
    left = np.maximum.accumulate(np.where(is_d, pos, -1), axis=1)
    right = np.minimum.accumulate(np.where(is_d, pos, k + n)[:, ::-1], axis=1)[:, ::-1]
    pad = np.concatenate([np.full((t, 1), -np.inf), srt, np.full((t, 1), np.inf)], axis=1)
    below = srt - np.take_along_axis(pad, left + 1, axis=1)
    above = np.take_along_axis(pad, right + 1, axis=1) - srt
    v = np.minimum(above, below)
    is_v = ~is_d
    out = np.empty((t, n))
    np.put_along_axis(out, order[is_v].reshape(t, n) - k, v[is_v].reshape(t, n), axis=1)
    return out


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
    samples: np.ndarray | None = None
    values: np.ndarray | None = None
    subset_values: np.ndarray | None = None
    p_hat: float | None = None
    p_lower: float | None = None
    p_confidence: float | None = None
    reference_value: float | None = None
    fairness_samples: int | None = None

    KIND: ClassVar[str] = "nmpc_gap.GapCertificate"
    SCHEMA_VERSION: ClassVar[int] = 1
    _SCHEMA: ClassVar[dict[str, str]] = {
        "bound": "float",
        "epsilon": "float",
        "confidence": "float",
        "n_samples": "int",
        "subset_size": "int",
        "subset_rule": "str",
        "subset_fraction": "float",
        "solution_cost": "float",
        "n_percentile_samples": "int",
        "p_hat": "float?",
        "p_lower": "float?",
        "p_confidence": "float?",
        "reference_value": "float?",
        "fairness_samples": "int?",
    }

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
        return _variance_rows(self.values, self.subsets)


_ROUNDING = 1e-15
"""Relative slack for the half-gap test of :func:`_row_bounds` (a few units of rounding)."""


def _row_bounds(values: np.ndarray, subset_values: np.ndarray) -> np.ndarray:
    """``max_i V(s_i)`` per row without computing every ``V`` where that is provably exact.

    As in :func:`_bound`: with ``outer = max(v_max - max D, min D - v_min)`` per row (the
    largest ``V`` of the values outside ``[min D, max D]``, with the same floating-point
    operations as :func:`variance`), a value inside has ``V`` at most half the widest gap
    between consecutive elements of ``D``. Rows with ``outer >= max D - min D`` are exact from
    four reductions; of the others, rows whose ``outer`` reaches the widest half-gap (with
    :data:`_ROUNDING` of slack) need the sorted ``D`` only; the rest get the full
    :func:`_variance_rows`. ``subset_values`` may be in any order.
    """
    d_min = _MIN(subset_values, axis=1)
    d_max = _MAX(subset_values, axis=1)
    outer = np.maximum(_MAX(values, axis=1) - d_max, d_min - _MIN(values, axis=1))
    rest = np.flatnonzero(~(outer >= d_max - d_min))
    if rest.size:
        d = np.sort(subset_values[rest], axis=1)
        o = outer[rest]
        if d.shape[1] > 1:
            half_gap = 0.5 * np.diff(d, axis=1).max(axis=1)
        else:
            half_gap = np.zeros_like(o)
        full = np.flatnonzero(~(o >= half_gap * (1.0 + _ROUNDING)))
        if full.size:
            o[full] = _variance_rows(values[rest[full]], d[full]).max(axis=1)
        outer[rest] = o
    return outer


def _certificate(bound: float, epsilon: float, n_v: int, d: np.ndarray, subset_rule: str,
                 subset: float, result: PercentileResult, samples: np.ndarray,
                 values: np.ndarray, extra: dict[str, Any] | None = None) -> GapCertificate:
    """The :class:`GapCertificate` of validated parts (hot path: no dataclass ``__init__``)."""
    return trusted(
        GapCertificate,
        _GAP_DEFAULTS,
        bound=bound,
        epsilon=epsilon,
        confidence=sample_size._confidence_rank1(n_v, epsilon),
        n_samples=n_v,
        subset_size=int(d.shape[0]),
        subset_rule=subset_rule,
        subset_fraction=subset,
        solution_cost=result.cost,
        n_percentile_samples=result.n_samples,
        samples=samples,
        values=values,
        subset_values=d,
        **(extra or {}),
    )


def _check_common(subset: float, subset_rule: str, epsilon: float, n_samples: int,
                  nan_policy: str, n_name: str = "n_samples") -> tuple:
    if subset_rule not in SUBSET_RULES:
        raise ValueError(f"subset_rule must be one of {SUBSET_RULES}, got {subset_rule!r}")
    if nan_policy not in NAN_POLICIES:
        raise ValueError(f"nan_policy must be one of {NAN_POLICIES}, got {nan_policy!r}")
    return (
        check_probability("subset", subset),
        check_probability("epsilon", epsilon),
        check_positive_int(n_name, n_samples),
    )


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
    if reference_value is not None:
        from nmpc_gap.certify import fairness

        true_gap = fairness._check_gap(result.cost, reference_value)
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
    elif fairness_samples is not None or fairness_confidence is not None:
        raise ValueError(
            "fairness_samples and fairness_confidence need reference_value "
            f"(the optimum J*), got reference_value={reference_value!r}"
        )
    g = as_generator(rng)
    d, d_min, d_max = _subset_extremes(result.costs, subset, subset_rule, g)
    samples = space.sample(n_v, g)
    values, v_min, v_max = _checked_extremes(cost(samples), n_v, nan_policy)
    bound = _bound(values, v_min, v_max, d, d_min, d_max)
    extra: dict[str, Any] = {}
    if reference_value is not None:
        est = fairness._estimate_from_subset(
            cost,
            space,
            np.sort(d),
            true_gap,
            float(reference_value),
            n_f,
            f_conf,
            g,
            subset_rule,
            nan_policy,
        )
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
    n_p = check_positive_int("n_samples", n_samples)
    subset, epsilon, n_v = _check_common(subset, subset_rule, epsilon, n_verify, nan_policy,
                                         "n_verify")
    g = as_generator(rng)
    drawn = space.sample(n_p + n_v, g)
    samples = drawn[:n_p]
    costs = np.asarray(cost(samples), dtype=float)
    if subset_rule == "best" and costs.shape == (n_p,):
        # the sort that picks D also proves the costs finite (NaN sorts last, -inf first)
        ordered = np.sort(costs)
        if not (math.isfinite(ordered[0]) and math.isfinite(ordered[-1])):
            costs = check_costs(costs, n_p, nan_policy=nan_policy)
            ordered = np.sort(costs)
        d = ordered[:_subset_size(subset, n_p)]
        d_min, d_max = float(d[0]), float(d[-1])
    else:
        costs = check_costs(costs, n_p, nan_policy=nan_policy)
        d, d_min, d_max = _subset_extremes(costs, subset, subset_rule, g)
    i = int(costs.argmin()) if tie_break is None else _select(costs, samples, tie_break)
    result = trusted(PercentileResult, _NO_DEFAULTS, x=samples[i], cost=float(costs[i]),
                     index=i, samples=samples, costs=costs, n_samples=n_p)
    verify = drawn[n_p:]
    values, v_min, v_max = _checked_extremes(cost(verify), n_v, nan_policy)
    bound = _bound(values, v_min, v_max, d, d_min, d_max)
    cert = _certificate(bound, epsilon, n_v, d, subset_rule, subset, result, verify, values)
    return result, cert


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
    g = as_generator(rng)
    t = batch.n_trials
    d = _subset_unsorted(batch.costs, subset, subset_rule, g)
    flat = space.sample(n_v * t, g)
    values = check_costs(cost(flat), n_v * t, nan_policy=nan_policy).reshape(t, n_v)
    return GapBatch(
        bounds=_row_bounds(values, d),
        epsilon=epsilon,
        confidence=sample_size._confidence_rank1(n_v, epsilon),
        n_samples=n_v,
        subset_size=int(d.shape[1]),
        subset_rule=subset_rule,
        subset_values=d,
        values=values,
    )


_GAP_DEFAULTS = field_defaults(GapCertificate)
