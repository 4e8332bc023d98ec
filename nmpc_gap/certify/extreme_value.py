"""Asymptotic extreme-value confidence interval for the global minimum ``J*`` and the gap.

Construction (de Haan, "Estimation of the minimum of a function using order statistics", JASA
76, 1981; Zhigljavsky & Zilinskas, *Stochastic Global Optimization*, Springer 2008, ch. 2).
Let ``eta_1 <= ... <= eta_k`` be the ``k`` smallest of ``N`` i.i.d. costs ``J(s_i)``,
``s_i ~ U[S]``, and suppose the cost CDF has a Weibull-type lower tail with index ``alpha``:
``F(J* + t) ~ c t**alpha`` as ``t -> 0``. With ``U_i = F(eta_i)``, given ``U_k`` the other
``k - 1`` are i.i.d. uniform on ``(0, U_k)``, hence

    ``P[(eta_1 - J*) / (eta_k - J*) <= v**(1/alpha)] -> 1 - (1 - v)**(k - 1)``.

Setting that probability to ``1 - delta`` gives ``r = (1 - delta**(1/(k-1)))**(1/alpha)`` and the
interval

    ``eta_1 - (eta_k - eta_1) * r / (1 - r)  <=  J*  <=  eta_1``,

which covers ``J*`` with probability ``-> 1 - delta`` as ``N -> inf`` with ``k`` fixed
(equivalently ``c_{k,delta} = (1 - delta**(1/(k-1)))**(-1/alpha) - 1`` in the book's form
``[eta_1 - (eta_k - eta_1)/c, eta_1]``; the exponent ``k - 1`` is exact for a pure power tail,
while the variant with ``1/k`` under-covers for small ``k``: 0.86 instead of 0.95 at ``k = 3``,
measured). The gap bound of a solution with cost ``J(s*)`` is ``J(s*) - lower``.

Tail index: for a minimum with a non-degenerate Hessian, ``F(J* + t) ~ c t**(dim/2)``
(``alpha = dim/2``, :func:`tail_index` ``"smooth"``); for a Lipschitz cost (e.g. a cone-shaped
minimum as Ackley's) ``alpha = dim`` (``"conservative"``). A larger ``alpha`` gives a wider,
safer interval, and an assumed ``alpha`` at least the true index keeps the coverage; a Lipschitz
cost has ``F(J* + t) >= c t**dim`` (a ball of radius ``t / L`` lies below ``J* + t``), so
``"conservative"`` is valid for every Lipschitz minimum, smooth or not, and it is the default of
:func:`evt_bound_gap`. ``"smooth"`` on a cone-shaped minimum covers about half the time at a
nominal 0.95.

**The result is asymptotic** (the records say so: ``asymptotic: true`` in their JSON): with
finitely many samples the ``k`` smallest costs may come from several basins (Rastrigin, Ackley,
Levi), where the CDF rises faster than the assumed power law and the interval under-covers.
Nothing here is distribution-free. The costs must have no atom at the sampled minimum: when the
``k`` smallest costs tie (a plateau, a discrete decision space) the interval would have zero
width, so :func:`minimum_interval` and :func:`evt_bound_gap` raise, and the vectorised
:func:`minimum_lower_bounds` / :func:`evt_bound_gap_batch` return the only safe bound, ``-inf``
(a gap bound of ``+inf``), for those rows. Partial ties (``eta_1 = eta_2 < eta_k``) are an atom
too; the interval is then not supported either.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.certify._validation import (
    as_generator,
    check_costs,
    check_positive_float,
    check_positive_int,
    check_probability,
    real_array,
)
from nmpc_gap.certify.percentile import (
    CostFunction,
    PercentileBatch,
    PercentileResult,
    sample_rows,
)
from nmpc_gap.certify.records import SerializableCertificate
from nmpc_gap.certify.spaces import Space, check_space

__all__ = [
    "TAIL_INDEX_RULES",
    "tail_index",
    "evt_factor",
    "evt_confidence",
    "AsymptoticRecord",
    "MinimumInterval",
    "minimum_interval",
    "minimum_lower_bounds",
    "ExtremeValueGapCertificate",
    "evt_bound_gap",
    "evt_bound_gap_batch",
]

TAIL_INDEX_RULES = ("smooth", "conservative")


def tail_index(dim: int, rule: str = "smooth") -> float:
    """``alpha = dim / 2`` (``"smooth"``: non-degenerate quadratic minimum) or ``dim``
    (``"conservative"``: any Lipschitz minimum)."""
    d = check_positive_int("dim", dim)
    if rule not in TAIL_INDEX_RULES:
        raise ValueError(f"rule must be one of {TAIL_INDEX_RULES}, got {rule!r}")
    return d / 2.0 if rule == "smooth" else float(d)


def _check_alpha(alpha: Any, dim: int | None = None) -> float:
    if isinstance(alpha, str):
        if dim is None:
            raise ValueError(f"alpha={alpha!r} needs the space dimension; pass a number")
        return tail_index(dim, alpha)
    if isinstance(alpha, bool) or not isinstance(alpha, numbers.Real):
        raise TypeError(f"alpha must be a positive number or one of {TAIL_INDEX_RULES}, "
                        f"got {alpha!r}")
    return check_positive_float("alpha", alpha)


def _check_k(k: Any, n: int | None = None) -> int:
    k = check_positive_int("k", k, minimum=2)
    if n is not None and k > n:
        raise ValueError(f"k must be <= the number of sampled costs ({n}), got {k}")
    return k


def evt_factor(k: int, alpha: float, confidence: float) -> float:
    """``r / (1 - r)`` with ``r = (1 - (1 - confidence)**(1/(k-1)))**(1/alpha)``.

    The lower bound on ``J*`` is ``eta_1 - evt_factor * (eta_k - eta_1)``.
    """
    k = _check_k(k)
    a = _check_alpha(alpha)
    conf = check_probability("confidence", confidence, high_open=True)
    v = -math.expm1(math.log1p(-conf) / (k - 1))  # 1 - delta**(1/(k-1))
    r = v ** (1.0 / a)
    return r / (1.0 - r)


def evt_confidence(k: int, alpha: float, factor: float) -> float:
    """Inverse of :func:`evt_factor`.

    Asymptotic coverage ``1 - (1 - (1 + 1/factor)**-alpha)**(k-1)``.
    """
    k = _check_k(k)
    a = _check_alpha(alpha)
    f = check_positive_float("factor", factor)
    v = (1.0 + 1.0 / f) ** (-a)
    return float(-math.expm1((k - 1) * math.log1p(-v)))


def _smallest(costs: Any, k: Any) -> tuple[np.ndarray, int]:
    """The ``k`` smallest of validated finite costs ``(..., N)``, sorted, and the checked ``k``."""
    c = real_array(costs, "costs", returned=False)
    if c.ndim == 0 or c.shape[-1] < 2:
        raise ValueError(f"costs must have at least 2 values along the last axis, got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"costs contain {int((~np.isfinite(c)).sum())} non-finite value(s)")
    k = _check_k(k, c.shape[-1])
    return np.sort(np.partition(c, k - 1, axis=-1)[..., :k], axis=-1), k


def _lower(eta: np.ndarray, factor: float) -> np.ndarray:
    """``eta_1 - factor (eta_k - eta_1)``, and ``-inf`` where the ``k`` smallest tie."""
    width = eta[..., -1] - eta[..., 0]
    return np.where(width > 0, eta[..., 0] - factor * width, -np.inf)


def _refuse_tie(eta: np.ndarray, n: int) -> None:
    k = eta.shape[-1]
    if eta[-1] == eta[0]:
        raise ValueError(
            f"the k={k} smallest of the {n} costs all equal {float(eta[0])!r} (a tie): the "
            "extreme-value interval would have zero width and claim that this is the minimum. "
            "The costs have an atom at the sampled minimum (a plateau or a discrete space), "
            "which the interval's continuous-tail assumption excludes; draw more samples, use "
            "a larger k, or a distribution-free bound (bound_gap, Theorem 2)"
        )


def minimum_lower_bounds(costs: Any, *, alpha: float, k: int = 10,
                         confidence: float = 0.95) -> np.ndarray:
    """Row-wise asymptotic lower confidence bounds on ``J*`` from costs ``(..., N)``.

    A row whose ``k`` smallest costs tie gets ``-inf`` (no finite bound is supported; see the
    module docstring).
    """
    eta, k = _smallest(costs, k)
    return _lower(eta, evt_factor(k, alpha, confidence))


class AsymptoticRecord(SerializableCertificate):
    """Base of the extreme-value records: an ``asymptotic`` field that is always True.

    The field puts ``"asymptotic": true`` in the JSON, so a reader of the file alone knows the
    confidence is an asymptotic coverage, not a finite-sample guarantee. Files written before
    the field existed load with it set; ``asymptotic=False`` is refused.
    """

    def __post_init__(self) -> None:
        if self.asymptotic is not True:
            raise ValueError(
                f"asymptotic must be True (the extreme-value bound is only asymptotic), "
                f"got {self.asymptotic!r}"
            )

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Any:
        if isinstance(data, dict) and "asymptotic" not in data:
            data = {**data, "asymptotic": True}  # written before the field existed
        return super().from_dict(data)


@dataclass(frozen=True, eq=False)
class MinimumInterval(AsymptoticRecord):
    """Asymptotic ``(confidence)`` interval ``lower <= J* <= upper`` (see module docstring).

    Attributes
    ----------
    lower, upper : float
        ``eta_1 - factor (eta_k - eta_1)`` and ``eta_1`` (the best sampled cost).
    kth_smallest : float
        ``eta_k``.
    confidence : float
        Asymptotic coverage ``1 - delta``.
    alpha : float
        Assumed tail index.
    k, n_samples : int
        Order statistics used and sample size ``N``.
    asymptotic : bool
        Always True: the coverage holds as ``N -> inf``, not for finite ``N``.
    """

    lower: float
    upper: float
    kth_smallest: float
    confidence: float
    alpha: float
    k: int
    n_samples: int
    asymptotic: bool = True

    KIND: ClassVar[str] = "nmpc_gap.MinimumInterval"
    SCHEMA_VERSION: ClassVar[int] = 1

    def contains(self, value: float) -> bool:
        return bool(self.lower <= value <= self.upper)


def minimum_interval(costs: Any, *, alpha: float, k: int = 10,
                     confidence: float = 0.95) -> MinimumInterval:
    """Asymptotic interval for ``J*`` from i.i.d. uniform-sample costs (de Haan 1981).

    Parameters
    ----------
    costs : array_like (N,)
        Costs of i.i.d. uniform samples.
    alpha : float
        Tail index (see :func:`tail_index`: ``dim/2`` smooth, ``dim`` conservative).
    k : int >= 2
        Number of smallest costs used.
    confidence : float in (0, 1)
        Asymptotic coverage ``1 - delta``.

    Raises
    ------
    ValueError
        Also when the ``k`` smallest costs tie (a zero-width interval; see the module
        docstring).
    """
    c = real_array(costs, "costs", returned=False)
    if c.ndim != 1:
        raise ValueError(f"costs must be 1-D, got shape {c.shape}")
    a = _check_alpha(alpha)
    conf = check_probability("confidence", confidence, high_open=True)
    eta, k = _smallest(c, k)
    _refuse_tie(eta, c.shape[0])
    low = float(_lower(eta, evt_factor(k, a, conf)))
    return MinimumInterval(lower=low, upper=float(eta[0]), kth_smallest=float(eta[-1]),
                           confidence=conf, alpha=a, k=k, n_samples=int(c.shape[0]))


@dataclass(frozen=True, eq=False)
class ExtremeValueGapCertificate(AsymptoticRecord):
    """Asymptotic bound ``J(s*) - J* <= bound`` with coverage ``-> confidence``.

    Attributes
    ----------
    bound : float
        ``solution_cost - optimum_lower_bound``.
    optimum_lower_bound : float
        Lower confidence bound on ``J*`` from the pooled costs.
    solution_cost : float
        ``J(s*)`` of the percentile solution.
    confidence : float
        Asymptotic coverage (not a finite-sample guarantee).
    alpha : float
        Assumed tail index.
    k : int
        Order statistics used.
    n_samples : int
        Pooled sample size (``N_p`` + fresh samples).
    n_fresh_samples : int
        Fresh samples drawn in addition to ``I_1`` (0: no extra cost evaluations).
    asymptotic : bool
        Always True: the coverage holds as ``N -> inf``, not for finite ``N``.
    """

    bound: float
    optimum_lower_bound: float
    solution_cost: float
    confidence: float
    alpha: float
    k: int
    n_samples: int
    n_fresh_samples: int
    asymptotic: bool = True

    KIND: ClassVar[str] = "nmpc_gap.ExtremeValueGapCertificate"
    SCHEMA_VERSION: ClassVar[int] = 1

    def holds(self, true_gap: float) -> bool:
        """Whether the bound covers a known true gap (for validation)."""
        return bool(self.bound >= true_gap)


def evt_bound_gap(
    cost: CostFunction,
    space: Space,
    result: PercentileResult,
    n_samples: int,
    *,
    alpha: float | str = "conservative",
    k: int = 10,
    confidence: float = 0.95,
    rng: int | np.random.Generator | None = None,
    nan_policy: str = "raise",
) -> ExtremeValueGapCertificate:
    """Asymptotic gap bound of a percentile solution from ``I_1`` pooled with fresh samples.

    The ``N_p`` costs of ``result`` and ``n_samples`` fresh uniform costs are i.i.d. uniform
    draws, so the lower bound on ``J*`` is computed from all ``N_p + n_samples`` of them
    (``n_samples = 0``: ``I_1`` only, no extra evaluations); ``bound = J(s*) - lower``.

    Parameters
    ----------
    alpha : float or {"conservative", "smooth"}
        Tail index; ``"conservative"`` (default) = ``dim``, valid for any Lipschitz minimum;
        ``"smooth"`` = ``dim/2``, only for a non-degenerate quadratic minimum
        (:func:`tail_index`).
    k : int >= 2
        Smallest pooled costs used (default 10).
    confidence : float in (0, 1)
        Asymptotic coverage ``1 - delta``.

    Raises
    ------
    ValueError
        Also when the ``k`` smallest pooled costs tie (see the module docstring).
    """
    if not isinstance(result, PercentileResult):
        raise TypeError(f"result must be a PercentileResult, got {type(result).__name__}")
    check_space(space)
    n_v = check_positive_int("n_samples", n_samples, minimum=0)
    a = _check_alpha(alpha, space.dim)
    conf = check_probability("confidence", confidence, high_open=True)
    k = _check_k(k, result.n_samples + n_v)
    pooled = np.asarray(result.costs, dtype=float)
    if n_v:
        fresh = check_costs(cost(space.sample(n_v, as_generator(rng))), n_v,
                            nan_policy=nan_policy)
        pooled = np.concatenate([pooled, fresh])
    eta, k = _smallest(pooled, k)
    _refuse_tie(eta, pooled.shape[0])
    low = float(_lower(eta, evt_factor(k, a, conf)))
    return ExtremeValueGapCertificate(
        bound=result.cost - low, optimum_lower_bound=low, solution_cost=result.cost,
        confidence=conf, alpha=a, k=k, n_samples=int(pooled.shape[0]), n_fresh_samples=n_v,
    )


def evt_bound_gap_batch(
    cost: CostFunction,
    space: Space,
    batch: PercentileBatch,
    n_samples: int,
    *,
    alpha: float | str = "conservative",
    k: int = 10,
    confidence: float = 0.95,
    rng: int | np.random.Generator | None = None,
    nan_policy: str = "raise",
    fresh_costs: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`evt_bound_gap` for every trial of ``batch``; returns the bounds ``(T,)``.

    A trial whose ``k`` smallest pooled costs tie gets the bound ``+inf`` instead of an error.

    ``fresh_costs`` (``(T, n_samples)``) reuses already evaluated fresh uniform costs (e.g. to
    compare several ``alpha`` on the same draws) instead of sampling.
    """
    if not isinstance(batch, PercentileBatch):
        raise TypeError(f"batch must be a PercentileBatch, got {type(batch).__name__}")
    check_space(space)
    n_v = check_positive_int("n_samples", n_samples, minimum=0)
    a = _check_alpha(alpha, space.dim)
    t = batch.n_trials
    if fresh_costs is not None:
        fresh = real_array(fresh_costs, "fresh_costs", returned=False)
        if fresh.shape != (t, n_v):
            raise ValueError(f"fresh_costs must have shape ({t}, {n_v}), got {fresh.shape}")
    elif n_v:
        _, fresh = sample_rows(cost, space, t, n_v, as_generator(rng), nan_policy)
    else:
        fresh = np.empty((t, 0))
    pooled = np.concatenate([batch.costs, fresh], axis=1)
    low = minimum_lower_bounds(pooled, alpha=a, k=k, confidence=confidence)
    return batch.cost - low
