"""The default reference of a family problem and the strong search, as reference objects.

:class:`StructuredReference` is the package's default reference of a family problem
(:func:`~nmpc_gap.calibration.structured_reference.default_reference`: a constrained multistart
on a problem with structure, sampling + polish otherwise), checked by the independent, larger
multistart of :func:`~nmpc_gap.calibration.strong_check.strong_check`, whose values enter the
gaps. :class:`StrongReference` is that strong search as a reference of its own, for a
validation that can refute a certificate whose reference is weak.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.calibration.references import ReferenceResult
from nmpc_gap.calibration.strong_check import StrongCheckSettings, strong_check
from nmpc_gap.calibration.structured_reference import (
    StructuredReferenceSettings,
    default_reference,
)

__all__ = ["StructuredReference", "StrongReference"]


@dataclass(frozen=True)
class StructuredReference:
    """The default reference of a family problem as a reference object (``optimum(problem,
    rng)``, the protocol of :mod:`~nmpc_gap.calibration.references`) with these settings; its
    check (``dense_check``) is the independent, stronger search of
    :func:`~nmpc_gap.calibration.strong_check.strong_check`."""

    settings: StructuredReferenceSettings = field(default_factory=StructuredReferenceSettings)
    check: Any = None
    """:class:`~nmpc_gap.calibration.strong_check.StrongCheckSettings` of the check (None: its
    defaults)."""

    method: ClassVar[str] = (
        "constrained multistart: SLSQP on the raw objective and the explicit per-step constraint "
        "margins from the best distinct, least-violating, per-cluster and random samples, each "
        "end confirmed by the problem's own cost (sampling + polish for a problem without "
        "structure); checked by an independent larger multistart")
    label: ClassVar[str] = "constrained multistart"
    improvement_key: ClassVar[str] = "improved_by_more_than_threshold_fraction"

    def optimum(self, problem: Any, rng: np.random.Generator) -> ReferenceResult:
        return default_reference(problem, rng, settings=self.settings)

    @property
    def check_threshold(self) -> float:
        """A check "beats" this reference when lower by more than this (its ``abs_tol``)."""
        return (self.check or StrongCheckSettings()).abs_tol

    def dense_check(self, problem: Any, value: float, *, n_points: int,
                    rng: np.random.Generator) -> tuple[float, np.ndarray | None]:
        """The independent strong search (``n_points`` is the uniform checks' size, unused)."""
        best, x, _ = strong_check(problem, value, rng, self.check)
        return best, x

    def to_dict(self) -> dict[str, Any]:
        d = self.settings.to_dict()
        if self.check is not None:
            d["check"] = self.check.to_dict()
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StructuredReference:
        d = dict(data)
        check = d.pop("check", None)
        return cls(StructuredReferenceSettings.from_dict(d),
                   None if check is None else StrongCheckSettings.from_dict(check))

    def summarize(self, ok: Any, k: int) -> dict[str, Any]:
        """How the search went over the records ``ok``: methods, starts, SLSQP statuses."""
        methods: dict[str, int] = {}
        statuses: dict[str, int] = {}
        starts = []
        for r in ok:
            m = r.get("method", [None] * (k + 1))[k]
            methods[str(m)] = methods.get(str(m), 0) + 1
            for st, c in (r.get("statuses", [{}] * (k + 1))[k] or {}).items():
                statuses[st] = statuses.get(st, 0) + int(c)
            starts.append(int(r.get("starts", [0] * (k + 1))[k] or 0))
        return {"search": {"methods": dict(sorted(methods.items())),
                           "starts_mean": float(np.mean(starts)) if starts else 0.0,
                           "statuses": dict(sorted(statuses.items()))}}


@dataclass(frozen=True)
class StrongReference:
    """The independent strong search as a reference (``optimum(problem, rng)``): for a
    validation that can refute a certificate whose own reference is weak
    (``validate(..., reference=StrongReference())``, ``nmpc-gap validate --reference strong``)."""

    settings: StrongCheckSettings = field(default_factory=StrongCheckSettings)

    method: ClassVar[str] = ("independent large multistart (strong_check): SLSQP on the explicit "
                             "constraints from merit-best, per-cluster and random starts")
    label: ClassVar[str] = "strong multistart"

    def optimum(self, problem: Any, rng: np.random.Generator) -> ReferenceResult:
        value, x, figures = strong_check(problem, math.inf, rng, self.settings)
        figures = {k: v for k, v in figures.items() if k not in ("reference", "beaten_by",
                                                                 "beaten")}
        return ReferenceResult(value, x, "strong", figures)

    def to_dict(self) -> dict[str, Any]:
        return self.settings.to_dict()

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StrongReference:
        return cls(StrongCheckSettings.from_dict(data))
