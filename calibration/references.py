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

__all__ = ["Reference", "ReferenceResult"]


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
    """Anything with ``optimum(problem, rng) -> ReferenceResult``."""

    def optimum(self, problem: Any, rng: np.random.Generator) -> ReferenceResult:
        ...
