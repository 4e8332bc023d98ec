"""The reference-optimum protocol (Theorem 3's ``J*``): what calibration asks of a reference.

A *reference* is any object with ``optimum(problem, rng) -> ReferenceResult``. A family may
supply one (``family.reference``), a user may pass one (``calibrate(..., reference=...)``),
and :func:`nmpc_gap.calibration.default_reference` is the package's default for any family
problem. The arena's CasADi reference is one implementation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["DENSE_THRESHOLD", "Reference", "ReferenceResult", "finite_or_none",
           "uniform_dense_check"]

DENSE_THRESHOLD = 1e-4
"""A check "beats" a reference when it is lower by more than this (in the cost's units)."""


def finite_or_none(v: float) -> float | None:
    """``float(v)`` if finite, else None (JSON-ready)."""
    return float(v) if math.isfinite(v) else None


@dataclass(frozen=True, eq=False)
class ReferenceResult:
    """One reference optimum.

    Attributes
    ----------
    value : float
        The reference ``J*`` (finite): the lowest cost the reference confirmed.
    x : ndarray or None
        A decision attaining ``value`` (``None`` if the reference does not give one).
    source : str
        Which method or stage found ``x`` (e.g. ``"samples"``, ``"polish"``, ``"slsqp"``).
    figures : dict
        JSON-ready figures of the search (evaluations, solver statuses, time), recorded per
        environment and aggregated in the certificate.
    """

    value: float
    x: np.ndarray | None = None
    source: str = "reference"
    figures: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        value = float(self.value)
        if not math.isfinite(value):
            raise ValueError(f"ReferenceResult: value must be finite, got {self.value!r}")
        object.__setattr__(self, "value", value)


@runtime_checkable
class Reference(Protocol):
    """Anything with ``optimum(problem, rng) -> ReferenceResult``.

    Optional, used where present: ``to_dict()`` (its settings, recorded in the certificate and
    the checkpoint header), ``method`` and ``label`` (what it does, in words and in a few),
    ``dense_check(problem, value, *, n_points, rng) -> best value`` (its quality check; default
    :func:`uniform_dense_check`), ``summarize(ok_records, k) -> dict`` (figures of its own for
    the certificate's ``reference``, from the per-environment ``figures``) and
    ``improvement_key`` (the certificate key of the share it improved on its best sample).
    """

    def optimum(self, problem: Any, rng: np.random.Generator) -> ReferenceResult:
        ...


def uniform_dense_check(problem: Any, value: float, *, n_points: int,
                        rng: np.random.Generator, chunk: int = 20_000) -> float:
    """The best cost of ``n_points`` uniform samples of ``problem.space`` (the check of a
    reference that has no ``dense_check`` of its own)."""
    best, done = math.inf, 0
    while done < n_points:
        m = min(chunk, n_points - done)
        Z = np.asarray(problem.space.sample(m, rng), dtype=float)
        J = np.asarray(problem.cost(Z), dtype=float)
        if J.shape != (m,) or not np.isfinite(J).all():
            raise ValueError(f"problem.cost returned shape {J.shape} or non-finite values for "
                             f"{m} decisions in the dense check")
        best = min(best, float(J.min()))
        done += m
    return best
