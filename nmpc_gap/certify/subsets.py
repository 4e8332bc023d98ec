"""The subset ``D`` of ``I_1`` and the variance function ``V(s)`` (paper eq. variance).

``V(s) = min_{s_i in D} |J(s) - J(s_i)|`` for a subset ``D`` of the percentile run's
information set ``I_1``. Theorem 2's bound (:mod:`.gap`) is the largest ``V`` over ``N_v`` fresh
samples, and the fairness diagnostic (:mod:`.fairness`) counts the held-out samples whose ``V``
exceeds the true gap (eq. min_prob); both build ``D`` and evaluate ``V`` here.

Functions taking a generator ``g`` expect validated arguments (hot paths); :func:`subset_costs`
validates its own.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np

from nmpc_gap.certify._validation import (
    as_generator,
    check_costs,
    check_probability,
    check_real,
)
from nmpc_gap.certify.percentile import CostFunction
from nmpc_gap.certify.spaces import Space

__all__ = [
    "SUBSET_RULES",
    "check_subset",
    "subset_size",
    "subset_costs",
    "subset_unsorted",
    "subset_extremes",
    "variance",
    "variance_rows",
    "max_variance",
    "max_variance_rows",
    "check_gap",
    "count_exceeding",
]

SUBSET_RULES = ("best", "random", "all")
"""How ``D`` is chosen from ``I_1``: the lowest costs, a uniform random subset, or all of it."""

GAP_RTOL = 1e-9
"""Relative slack for a reference value that is slightly above the percentile cost by rounding."""

ROUNDING = 1e-15
"""Relative slack for the half-gap test of :func:`max_variance_rows` (a few units of rounding)."""

_MIN = np.minimum.reduce  # the ufunc reductions: ~3x less call overhead than np.min / np.max
_MAX = np.maximum.reduce


def check_subset(subset: Any, subset_rule: Any) -> float:
    """Validate a subset rule (one of :data:`SUBSET_RULES`) and return ``subset`` in (0, 1]."""
    if subset_rule not in SUBSET_RULES:
        raise ValueError(f"subset_rule must be one of {SUBSET_RULES}, got {subset_rule!r}")
    return check_probability("subset", subset)


@functools.lru_cache(maxsize=256, typed=True)
def subset_size(subset: float, n_p: int) -> int:
    """``|D| = ceil(subset * N_p)``, at least 1 (the "best" and "random" rules; cached)."""
    return max(1, math.ceil(subset * n_p - 1e-9))


def subset_costs(
    costs: np.ndarray, subset: float = 0.1, subset_rule: str = "best", rng: Any = None
) -> np.ndarray:
    """Sorted costs of the subset ``D`` of ``I_1`` used by the variance function.

    ``"best"``: the ``ceil(subset * N_p)`` lowest costs; ``"random"``: a uniform random subset of
    that size; ``"all"``: every cost of ``I_1`` (``subset`` is then ignored). ``costs`` may
    carry leading trial axes; ``D`` is taken along the last one.
    """
    subset = check_subset(subset, subset_rule)
    g = as_generator(rng) if subset_rule == "random" else None
    d = subset_unsorted(np.asarray(costs, dtype=float), subset, subset_rule, g)
    return np.sort(d, axis=-1)


def subset_unsorted(
    costs: np.ndarray, subset: float, subset_rule: str, g: np.random.Generator | None
) -> np.ndarray:
    """:func:`subset_costs` without the final sort (validated arguments; hot path)."""
    n_p = costs.shape[-1]
    if subset_rule == "all":
        return costs
    k = subset_size(subset, n_p)
    if subset_rule == "best":
        return np.partition(costs, k - 1, axis=-1)[..., :k] if k < n_p else costs
    if costs.ndim == 1:
        return costs[g.choice(n_p, size=k, replace=False)]
    keys = g.random(costs.shape)
    idx = np.argpartition(keys, k - 1, axis=-1)[..., :k]
    return np.take_along_axis(costs, idx, axis=-1)


def subset_extremes(
    costs: np.ndarray, subset: float, subset_rule: str, g: np.random.Generator
) -> tuple[np.ndarray, float, float]:
    """One trial's ``D`` with ``min D`` and ``max D``.

    For the "best" rule ``D`` is the head of the sorted costs (numpy's vectorised sort of 300
    costs takes no longer than a partition), so both extremes come for free.
    """
    if subset_rule == "best":
        k = subset_size(subset, costs.shape[0])
        if type(costs) is np.ndarray:
            ordered = costs.copy()  # np.sort's own two steps, without its dispatch
            ordered.sort()
        else:
            ordered = np.sort(costs)
        return ordered[:k], float(ordered[0]), float(ordered[k - 1])
    d = subset_unsorted(costs, subset, subset_rule, g)
    return d, float(_MIN(d)), float(_MAX(d))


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


def variance_rows(values: np.ndarray, subset: np.ndarray) -> np.ndarray:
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


def max_variance(values: np.ndarray, v_min: float, v_max: float, d: np.ndarray, d_min: float,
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


def max_variance_rows(values: np.ndarray, subset_values: np.ndarray) -> np.ndarray:
    """``max_i V(s_i)`` per row without computing every ``V`` where that is provably exact.

    As in :func:`max_variance`: with ``outer = max(v_max - max D, min D - v_min)`` per row (the
    largest ``V`` of the values outside ``[min D, max D]``, with the same floating-point
    operations as :func:`variance`), a value inside has ``V`` at most half the widest gap
    between consecutive elements of ``D``. Rows with ``outer >= max D - min D`` are exact from
    four reductions; of the others, rows whose ``outer`` reaches the widest half-gap (with
    :data:`ROUNDING` of slack) need the sorted ``D`` only; the rest get the full
    :func:`variance_rows`. ``subset_values`` may be in any order.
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
        full = np.flatnonzero(~(o >= half_gap * (1.0 + ROUNDING)))
        if full.size:
            o[full] = variance_rows(values[rest[full]], d[full]).max(axis=1)
        outer[rest] = o
    return outer


def check_gap(result_cost: float, reference_value: Any) -> float:
    """The true gap ``J(s*) - J*`` for a reference optimum ``J*`` (``reference_value``).

    ``reference_value`` must be a finite real at most ``result_cost`` (up to :data:`GAP_RTOL`
    of rounding, which is clipped to a gap of 0).
    """
    ref = check_real("reference_value", reference_value)
    gap = float(result_cost) - ref
    tol = GAP_RTOL * max(1.0, abs(ref), abs(float(result_cost)))
    if gap < -tol:
        raise ValueError(
            f"reference_value must be <= the percentile solution's cost {result_cost!r} (it is "
            f"meant to be the optimum J*), got {reference_value!r}"
        )
    return max(gap, 0.0)


def count_exceeding(
    cost: CostFunction,
    space: Space,
    sorted_subset: np.ndarray,
    gap: float,
    n_samples: int,
    g: np.random.Generator,
    nan_policy: str = "raise",
) -> int:
    """How many of ``n_samples`` fresh uniform samples have ``V(s) > gap`` (eq. min_prob)."""
    samples = space.sample(n_samples, g)
    values = check_costs(cost(samples), n_samples, nan_policy=nan_policy)
    return int(np.count_nonzero(variance(values, sorted_subset) > gap))
