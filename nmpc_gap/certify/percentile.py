"""Percentile optimisation (paper Section II, Theorem 1).

Draw ``N_p`` i.i.d. uniform decisions, evaluate the vectorised cost once, report the best. By
Theorem 1 (eq. percent_opt) the reported decision is in the ``100(1-epsilon)`` %-ile with
confidence ``1 - (1-epsilon)**N_p``, for every epsilon, without any assumption on the cost beyond
boundedness.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nmpc_gap.certify import sample_size
from nmpc_gap.certify._validation import (
    as_generator,
    check_costs,
    check_positive_int,
    real_array,
)
from nmpc_gap.certify.spaces import Space, check_space

__all__ = [
    "CostFunction",
    "PercentileResult",
    "PercentileBatch",
    "percentile_minimize",
    "percentile_minimize_batch",
    "result_at",
    "result_from_costs",
    "sample_rows",
    "select_best",
]

_new = object.__new__

CostFunction = Callable[[np.ndarray], np.ndarray]
"""A vectorised cost: ``(n, dim)`` decisions in, ``(n,)`` real costs out."""


@dataclass(frozen=True, eq=False)
class PercentileResult:
    """Outcome of :func:`percentile_minimize` (``I_1`` and its best element).

    Attributes
    ----------
    x : ndarray (dim,)
        The percentile solution ``s*_{N_p}``.
    cost : float
        Its cost ``zeta*_{N_p}``.
    index : int
        Row of ``x`` in ``samples``.
    samples : ndarray (N_p, dim)
        The sampled decisions of ``I_1``.
    costs : ndarray (N_p,)
        Their costs.
    n_samples : int
        ``N_p``.
    """

    x: np.ndarray
    cost: float
    index: int
    samples: np.ndarray
    costs: np.ndarray
    n_samples: int

    def confidence(self, epsilon: float) -> float:
        """Confidence that ``x`` is in the ``100(1-epsilon)`` %-ile (eq. percent_opt)."""
        return sample_size.confidence(self.n_samples, epsilon)

    def epsilon(self, confidence: float) -> float:
        """Percentile level ``epsilon`` certified at ``confidence``."""
        return sample_size.epsilon_for(self.n_samples, confidence)


@dataclass(frozen=True, eq=False)
class PercentileBatch:
    """``n_trials`` independent runs of :func:`percentile_minimize` done in one cost call.

    Arrays carry a leading trial axis: ``x`` (T, dim), ``cost`` (T,), ``index`` (T,),
    ``samples`` (T, N_p, dim), ``costs`` (T, N_p). ``batch[i]`` is trial ``i`` as a
    :class:`PercentileResult`.
    """

    x: np.ndarray
    cost: np.ndarray
    index: np.ndarray
    samples: np.ndarray
    costs: np.ndarray
    n_samples: int

    @property
    def n_trials(self) -> int:
        return int(self.cost.shape[0])

    def __len__(self) -> int:
        return self.n_trials

    def __getitem__(self, i: int) -> PercentileResult:
        return PercentileResult(
            x=self.x[i],
            cost=float(self.cost[i]),
            index=int(self.index[i]),
            samples=self.samples[i],
            costs=self.costs[i],
            n_samples=self.n_samples,
        )

    def confidence(self, epsilon: float) -> float:
        return sample_size.confidence(self.n_samples, epsilon)


def select_best(costs: np.ndarray, samples: np.ndarray, tie_break: CostFunction | None) -> int:
    """Index of the lowest cost; among exact ties, the lowest ``tie_break`` score wins."""
    i = int(np.argmin(costs))
    if tie_break is not None:
        tied = np.flatnonzero(costs == costs[i])
        if tied.size > 1:
            scores = real_array(tie_break(samples[tied]), "tie_break")
            if scores.shape != tied.shape:
                raise ValueError(
                    f"tie_break must return shape {tied.shape}, got shape {scores.shape}"
                )
            i = int(tied[np.argmin(scores)])
    return i


def result_from_costs(
    samples: np.ndarray, costs: np.ndarray, tie_break: CostFunction | None = None
) -> PercentileResult:
    """The :class:`PercentileResult` of validated ``samples`` and their ``(N_p,)`` costs."""
    i = int(costs.argmin()) if tie_break is None else select_best(costs, samples, tie_break)
    return result_at(samples, costs, i)


def result_at(samples: np.ndarray, costs: np.ndarray, index: int) -> PercentileResult:
    """The :class:`PercentileResult` whose chosen sample is ``index`` (the caller has chosen it
    as :func:`select_best` does, e.g. in a compiled kernel).

    Hot path: the frozen dataclass is filled without its ``__init__``, by one dict update.
    """
    i = int(index)
    res = _new(PercentileResult)
    res.__dict__.update(x=samples[i], cost=float(costs[i]), index=i, samples=samples, costs=costs,
                        n_samples=costs.shape[0])
    return res


def percentile_minimize(
    cost: CostFunction,
    space: Space,
    n_samples: int,
    *,
    rng: int | np.random.Generator | None = None,
    nan_policy: str = "raise",
    tie_break: CostFunction | None = None,
) -> PercentileResult:
    """Minimise ``cost`` over ``space`` by uniform sampling (Theorem 1).

    Parameters
    ----------
    cost : callable
        Vectorised cost, ``(n, dim) -> (n,)``.
    space : Space
        Decision space with a uniform ``sample(n, rng)``.
    n_samples : int
        ``N_p``; see :func:`nmpc_gap.samples_needed` to choose it from (epsilon, confidence).
    rng : int, Generator or None
        Source of randomness.
    nan_policy : {"raise", "worst"}
        What to do with NaN/inf costs: raise (default, saying how many) or treat NaN and
        ``+inf`` as the worst cost of the call. ``-inf`` (the best possible cost, which cannot
        be ranked) always raises.
    tie_break : callable, optional
        Vectorised score used only among samples whose cost equals the minimum exactly; the
        lowest score wins (e.g. distance to a goal centre on a cost plateau). Default: the first
        sampled.

    Returns
    -------
    PercentileResult
        ``res.x`` is in the ``100(1-eps)`` %-ile with confidence ``res.confidence(eps)``.

    Examples
    --------
    >>> import numpy as np
    >>> from nmpc_gap import Box, percentile_minimize
    >>> res = percentile_minimize(lambda X: (X**2).sum(1), Box([-1, -1], [1, 1]), 459, rng=0)
    >>> round(res.confidence(0.01), 3)
    0.99
    """
    n = check_positive_int("n_samples", n_samples)
    check_space(space)
    samples = space.sample(n, as_generator(rng))
    costs = check_costs(cost(samples), n, nan_policy=nan_policy)
    return result_from_costs(samples, costs, tie_break)


def sample_rows(
    cost: CostFunction,
    space: Space,
    n_trials: int,
    n_samples: int,
    g: np.random.Generator,
    nan_policy: str = "raise",
) -> tuple[np.ndarray, np.ndarray]:
    """``n_trials`` rows of ``n_samples`` uniform decisions, drawn at once, and their costs.

    One draw of ``n_trials * n_samples`` decisions and one call of ``cost`` on them; returns the
    flat ``(n_trials * n_samples, dim)`` samples and the ``(n_trials, n_samples)`` costs (row
    ``i`` is trial ``i``). Arguments are validated by the caller.
    """
    flat = space.sample(n_samples * n_trials, g)
    costs = check_costs(cost(flat), n_samples * n_trials, nan_policy=nan_policy)
    return flat, costs.reshape(n_trials, n_samples)


def percentile_minimize_batch(
    cost: CostFunction,
    space: Space,
    n_samples: int,
    n_trials: int,
    *,
    rng: int | np.random.Generator | None = None,
    nan_policy: str = "raise",
) -> PercentileBatch:
    """``n_trials`` independent percentile solutions with a single call of ``cost``.

    The ``n_trials * n_samples`` decisions are drawn at once and passed to ``cost`` as one
    ``(n_trials * n_samples, dim)`` array, which amortises Python overhead when one trial is
    cheap (the benchmark-table reproduction runs 5000 trials this way). Statistically each row
    is an independent :func:`percentile_minimize`.
    """
    n = check_positive_int("n_samples", n_samples)
    t = check_positive_int("n_trials", n_trials)
    check_space(space)
    flat, costs = sample_rows(cost, space, t, n, as_generator(rng), nan_policy)
    samples = flat.reshape(t, n, -1)
    index = np.argmin(costs, axis=1)
    rows = np.arange(t)
    return PercentileBatch(
        x=samples[rows, index],
        cost=costs[rows, index],
        index=index,
        samples=samples,
        costs=costs,
        n_samples=n,
    )
