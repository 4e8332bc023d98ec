"""The arena's reference optimum as a :class:`~nmpc_gap.calibration.references.Reference`.

:class:`ArenaReference` wraps :func:`~nmpc_gap.calibration.reference.reference_optimum`
(samples, rim grid, exact local search, IPOPT refinement with CasADi) and its exact dense check
(:func:`~nmpc_gap.calibration.reference.dense_check`), and summarises its IPOPT runs for the
certificate's ``reference`` figures.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.arena.waypoint import WaypointProblem
from nmpc_gap.calibration.reference import ReferenceSettings, dense_check, reference_optimum
from nmpc_gap.calibration.references import DENSE_THRESHOLD, ReferenceResult, finite_or_none

__all__ = ["ArenaReference", "IPOPT_SUCCESS", "REFERENCE_METHOD"]


IPOPT_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
"""IPOPT return statuses counted as converged."""

REFERENCE_METHOD = (
    "best of n_samples uniform samples and a polar grid of rim_points on the outer rim; IPOPT "
    "from the top_k distinct candidates; exact-J local search from the best local_candidates "
    "distinct points; value = min of the numpy J over every point and the percentile solution"
)
"""How the arena's reference searches, as a certificate's ``reference["method"]`` states it."""


@dataclass(frozen=True)
class ArenaReference:
    """The arena's reference optimum as a :class:`~nmpc_gap.calibration.references.Reference`:
    :func:`reference_optimum` with ``settings``, its IPOPT runs as the result's figures, and
    :func:`dense_check` as its quality check."""

    settings: ReferenceSettings = field(default_factory=ReferenceSettings)

    method: ClassVar[str] = REFERENCE_METHOD
    label: ClassVar[str] = "IPOPT"
    improvement_key: ClassVar[str] = "improved_by_more_than_0.1mm_fraction"
    """The certificate's key for the share improved on the best sample by > 0.1 mm."""

    def optimum(self, problem: WaypointProblem, rng: np.random.Generator) -> ReferenceResult:
        r = reference_optimum(problem, settings=self.settings, rng=rng)
        return ReferenceResult(value=r.search_value, x=r.x, source=r.source, figures={
            "best_sample": r.best_sample_value,
            "ipopt_status": [q.status for q in r.refinements],
            "ipopt_iterations": [q.iterations for q in r.refinements],
            "ipopt_values": [finite_or_none(v) for v in r.refined_values.tolist()],
            "n_evaluations": r.n_evaluations,
        })

    def dense_check(self, problem: WaypointProblem, value: float, *, n_points: int,
                    rng: np.random.Generator) -> float:
        """The best ``J`` of ``n_points`` uniform waypoints (:func:`dense_check`)."""
        return dense_check(problem, value, n_points=n_points, rng=rng).best_value

    def to_dict(self) -> dict[str, Any]:
        return self.settings.to_dict()

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ArenaReference:
        return cls(ReferenceSettings.from_dict(data))

    def summarize(self, ok: Sequence[dict[str, Any]], k: int) -> dict[str, Any]:
        """The certificate's IPOPT figures of the ``k``-th ``N_p`` over the records ``ok``:
        statuses, iterations, how many non-converged runs still ended within 0.1 mm of the
        reference (IPOPT cycles across the kinks of the piecewise-bilinear ``S``), and how often
        IPOPT's best point beat the best sample."""
        return {"ipopt": _ipopt_figures(ok, k)}


def _ipopt_figures(ok: Sequence[dict[str, Any]], k: int) -> dict[str, Any]:
    statuses: dict[str, int] = {}
    iters: list[int] = []
    ipopt_beat = 0
    failed_at_reference = 0
    for r in ok:
        for st, v in zip(r["ipopt_status"][k], r["ipopt_values"][k], strict=True):
            key = st if not st.startswith("exception") else "exception"
            statuses[key] = statuses.get(key, 0) + 1
            if key not in IPOPT_SUCCESS and v is not None and \
                    v <= r["search_value"][k] + DENSE_THRESHOLD:
                failed_at_reference += 1
        iters.extend(r["ipopt_iterations"][k])
        vals = [v for v in r["ipopt_values"][k] if v is not None]
        if vals and min(vals) < r["best_sample"][k] - 1e-12:
            ipopt_beat += 1
    n_skipped = sum(1 for r in ok if not r["ipopt_status"][k] and r["search_value"][k] == 0.0)
    n_solves = sum(statuses.values())
    return {
        "solves": n_solves,
        "environments_skipped_at_zero_cost": n_skipped,
        "failures": n_solves - sum(statuses.get(s, 0) for s in IPOPT_SUCCESS),
        "exceptions": statuses.get("exception", 0),
        "failures_ending_within_0.1mm_of_reference": failed_at_reference,
        "statuses": dict(sorted(statuses.items())),
        "iterations_mean": float(np.mean(iters)) if iters else 0.0,
        "iterations_max": int(max(iters)) if iters else 0,
        "beat_best_sample_fraction": ipopt_beat / len(ok) if ok else 0.0,
    }
