"""From per-environment records to figures and certificates (paper Theorem 3).

By Theorem 3 the largest of the R gaps bounds a fresh step's gap with probability ``1 - epsilon``
at confidence ``1 - (1 - epsilon)^R`` (:meth:`nmpc_gap.RepeatedGapCertificate.from_gaps`); the
``k``-th largest does at confidence ``P[Bin(R, epsilon) >= k]`` (``rank``, chosen by
:func:`~nmpc_gap.calibration.ranks.choose_rank`).
:func:`build_certificates` makes one :class:`~nmpc_gap.mpc.certificate.CalibrationCertificate`
per ``N_p``, whose ``config`` is exactly ``PercentileMPC(config=MPCConfig(n_samples=N_p, ...),
scene_distribution=...).configuration()``, so :meth:`PercentileMPC.from_certificate` accepts it.
Failed environments are counted and listed as ``[index, reason]``;
:meth:`CalibrationCertificate.check_usable` then refuses the certificate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

import numpy as np

from nmpc_gap._version import __version__
from nmpc_gap.calibration.family_environments import (
    beat_search_figures,
    dense_figures,
    family_reference_figures,
    improvement_figures,
)
from nmpc_gap.calibration.spec import RunSpec
from nmpc_gap.certify._validation import check_positive_int
from nmpc_gap.certify.repeated import RepeatedGapCertificate
from nmpc_gap.mpc.certificate import CalibrationCertificate, config_hash, gaps_digest

__all__ = [
    "DENSE_THRESHOLD",
    "DENSE_TARGET",
    "IPOPT_SUCCESS",
    "QUANTILE_METHOD",
    "gap_quantile",
    "split_records",
    "gap_summary",
    "reference_figures",
    "build_certificates",
]

DENSE_THRESHOLD = 1e-4
"""A dense search "beats" a reference when it is lower by more than this (0.1 mm)."""
DENSE_TARGET = 0.01
"""Target: fewer than 1 % of environments beaten by the dense check."""
IPOPT_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
"""IPOPT return statuses counted as converged."""

REFERENCE_METHOD = (
    "best of n_samples uniform samples and a polar grid of rim_points on the outer rim; IPOPT "
    "from the top_k distinct candidates; exact-J local search from the best local_candidates "
    "distinct points; value = min of the numpy J over every point and the percentile solution"
)
"""How the reference was searched, as the certificate's ``reference["method"]`` states it."""


def split_records(records: Sequence[dict[str, Any]]
                  ) -> tuple[list[dict[str, Any]], list[list[Any]]]:
    """``(successful records, [[index, reason], ...] of the failed ones)``."""
    ok = [r for r in records if r.get("ok")]
    failed = [[int(r["index"]), str(r["reason"])] for r in records if not r.get("ok")]
    return ok, failed


QUANTILE_METHOD = "higher"
"""The one empirical-quantile definition of the package (``numpy.quantile(..., method=)``):
``"higher"`` is an observed gap, the smallest order statistic at or above the interpolated
quantile. The certificates' ``gap_summary``, the validation cutoff and the plots all use it."""


def gap_quantile(g: Any, q: Any) -> Any:
    """Empirical ``q`` quantile(s) of the gaps ``g`` (``numpy.quantile``, method
    :data:`QUANTILE_METHOD`)."""
    return np.quantile(np.asarray(g, dtype=float), q, method=QUANTILE_METHOD)


def gap_summary(g: np.ndarray) -> dict[str, Any]:
    """Count, mean, median, 90 / 99 % quantiles (:func:`gap_quantile`), maximum and zeros of
    the gaps ``g``."""
    if g.size == 0:
        return {"n": 0}
    q = gap_quantile(g, [0.5, 0.9, 0.99])
    return {
        "n": int(g.size),
        "mean": float(g.mean()),
        "median": float(q[0]),
        "q90": float(q[1]),
        "q99": float(q[2]),
        "max": float(g.max()),
        "n_zero": int(np.sum(g == 0.0)),
    }


def _ipopt_figures(ok: list[dict[str, Any]], k: int) -> dict[str, Any]:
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


def reference_figures(records: Sequence[dict[str, Any]], k: int,
                      spec: RunSpec) -> dict[str, Any]:
    """Reference-quality figures for the ``k``-th ``N_p`` of a run (into ``certificate.reference``).

    ``improved``: how often and by how much the whole search beat the best of the
    ``n_samples`` uniform samples (the paper's starting point); ``ipopt``: refinement statuses,
    iterations, how many non-converged runs still ended within 0.1 mm of the reference (IPOPT
    cycles across the kinks of the piecewise-bilinear ``S`` until ``max_iter``), and how often
    IPOPT's best point beat the best sample; ``percentile_beat_search``:
    environments where the percentile solution itself was lower than the search (the reference
    then is the percentile solution, gap 0); ``dense_check``: the fraction of checked
    environments in which a dense uniform search beat the reference by more than 0.1 mm (target
    below 1 %), with its Clopper-Pearson 95 % upper limit.
    """
    if spec.family is not None:  # a family other than the arena: its own reference figures
        return family_reference_figures(records, k, spec, threshold=DENSE_THRESHOLD,
                                        target=DENSE_TARGET)
    ok, _ = split_records(records)
    return {
        "settings": spec.reference.to_dict(),
        "closed_loop": asdict(spec.closed_loop) if spec.states == "closed_loop" else None,
        "method": REFERENCE_METHOD,
        "n_environments": len(ok),
        **improvement_figures(ok, k, DENSE_THRESHOLD, "improved_by_more_than_0.1mm_fraction"),
        "ipopt": _ipopt_figures(ok, k),
        "percentile_beat_search": beat_search_figures(ok, k),
        "dense_check": dense_figures(ok, k, spec, DENSE_THRESHOLD, DENSE_TARGET),
    }


def _gap_summary_of(spec: RunSpec, ok: list[dict[str, Any]], k: int, gaps: np.ndarray,
                    n_failed: int) -> dict[str, Any]:
    summary = gap_summary(gaps)
    summary["n_failed"] = n_failed
    # a consistency count: the controller scores waypoints inside obstacles as infeasible,
    # so a finite reference there would mean the reference and the controller disagree
    if spec.family is None:
        summary["reference_in_obstacle"] = int(sum(r["reference_in_obstacle"][k] for r in ok))
    if spec.states == "closed_loop":
        steps = np.array([r["step"][k] for r in ok])
        lengths = np.array([r["episode_length"][k] for r in ok])
        summary["closed_loop"] = {
            "mean_step": float(steps.mean()) if ok else 0.0,
            "mean_episode_length": float(lengths.mean()) if ok else 0.0,
        }
    return summary


def build_certificates(spec: RunSpec, records: Sequence[dict[str, Any]], epsilon: float,
                       timing: dict[str, Any], *, rank: int = 1
                       ) -> dict[int, CalibrationCertificate]:
    """One Theorem 3 certificate per ``N_p`` of the run: the ``rank``-th largest gap (default 1,
    the paper's maximum), at confidence ``P[Bin(R, epsilon) >= rank]``.

    When failures leave fewer than ``rank`` gaps the rank is capped at their number (such a
    certificate records its failures and is refused by ``check_usable`` anyway).
    """
    check_positive_int("rank", rank)
    ok, failed = split_records(records)
    out = {}
    for k, n in enumerate(spec.n_samples):
        config = spec.controller_configuration(n)
        gaps = np.array([r["gap"][k] for r in ok])
        used = min(rank, max(gaps.size, 1))
        if gaps.size:
            rep = RepeatedGapCertificate.from_gaps(gaps, epsilon, rank=used)
            bound, confidence, n_env = rep.bound, rep.confidence, rep.n_problems
        else:
            bound, confidence, n_env = 0.0, 0.0, 0
        out[n] = CalibrationCertificate(
            bound=float(bound),
            epsilon=float(epsilon),
            confidence=float(confidence),
            n_environments=int(n_env),
            n_samples=int(n),
            config_hash=config_hash(config),
            config=config,
            rank=used,
            states=spec.states,
            seed=spec.seed,
            package_version=__version__,
            failures=len(failed),
            failed=failed,
            gap_summary=_gap_summary_of(spec, ok, k, gaps, len(failed)),
            reference=reference_figures(records, k, spec),
            timing=dict(timing),
            gaps_digest=gaps_digest([r["gap"][k] if r.get("ok") else np.nan for r in records]),
            **spec.certificate_family(),
        )
    return out
