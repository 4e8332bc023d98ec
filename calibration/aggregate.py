"""From per-environment records to figures and certificates (paper Theorem 3).

By Theorem 3 the largest of the R gaps bounds a fresh step's gap with probability ``1 - epsilon``
at confidence ``1 - (1 - epsilon)^R`` (:meth:`nmpc_gap.RepeatedGapCertificate.from_gaps`); the
``k``-th largest does at confidence ``P[Bin(R, epsilon) >= k]`` (``rank``, chosen by
:func:`~nmpc_gap.calibration.ranks.choose_rank`).
:func:`build_certificates` makes one :class:`~nmpc_gap.mpc.certificate.CalibrationCertificate`
per ``N_p``, whose ``config`` is the family's ``certificate_config(N_p)`` (for the arena exactly
``PercentileMPC(config=MPCConfig(n_samples=N_p, ...), scene_distribution=...).configuration()``,
so :meth:`PercentileMPC.from_certificate` accepts it).
Failed environments are counted and listed as ``[index, reason]``;
:meth:`CalibrationCertificate.check_usable` then refuses the certificate.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from nmpc_gap._version import __version__
from nmpc_gap.calibration.references import DENSE_THRESHOLD
from nmpc_gap.calibration.spec import RunSpec, reference_method
from nmpc_gap.certify._validation import check_positive_int
from nmpc_gap.certify.binomial import clopper_pearson_upper
from nmpc_gap.certify.repeated import RepeatedGapCertificate
from nmpc_gap.mpc.certificate import CalibrationCertificate, config_hash, gaps_digest

__all__ = [
    "DENSE_THRESHOLD",
    "DENSE_TARGET",
    "QUANTILE_METHOD",
    "gap_quantile",
    "split_records",
    "gap_summary",
    "reference_figures",
    "build_certificates",
]

DENSE_TARGET = 0.01
"""Target: fewer than 1 % of environments beaten by the dense check."""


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


def dense_figures(ok: Sequence[dict[str, Any]], k: int, spec: RunSpec, threshold: float,
                  target: float) -> dict[str, Any]:
    """The dense-check figures of the ``k``-th ``N_p`` over the successful records ``ok``."""
    dense = [(r["index"], r["dense"][k]) for r in ok if r.get("dense")]
    beaten = [(i, d["beaten_by"]) for i, d in dense if d["beaten_by"] > threshold]
    n = len(dense)
    return {
        "n_checked": n,
        "fraction": spec.dense.fraction,
        "n_points": spec.dense.n_points,
        "threshold": threshold,
        "beaten_count": len(beaten),
        "beaten_fraction": len(beaten) / n if n else None,
        "beaten_fraction_upper95": clopper_pearson_upper(len(beaten), n, 0.95) if n else None,
        "max_beaten_by": max((d["beaten_by"] for _, d in dense), default=0.0),
        "beaten_indices": [int(i) for i, _ in beaten],
        "target_fraction": target,
    }


def improvement_figures(ok: Sequence[dict[str, Any]], k: int, threshold: float,
                        above_key: str) -> dict[str, Any]:
    """How often and by how much the reference search beat the best uniform sample of the
    ``k``-th ``N_p`` (by more than ``threshold`` under ``above_key``), and the references'
    sources."""
    sv = np.array([r["search_value"][k] for r in ok])
    bs = np.array([r["best_sample"][k] for r in ok])
    imp = bs - sv
    sources: dict[str, int] = {}
    for r in ok:
        sources[r["source"][k]] = sources.get(r["source"][k], 0) + 1
    return {
        "improved_fraction": float(np.mean(imp > 1e-12)) if ok else 0.0,
        above_key: float(np.mean(imp > threshold)) if ok else 0.0,
        "improvement_mean": float(imp.mean()) if ok else 0.0,
        "improvement_max": float(imp.max()) if ok else 0.0,
        "source_counts": dict(sorted(sources.items())),
    }


def beat_search_figures(ok: Sequence[dict[str, Any]], k: int) -> dict[str, Any]:
    """How often, and by how much at most, the percentile solution beat the search."""
    sv = np.array([r["search_value"][k] for r in ok])
    pct = np.array([r["percentile_cost"][k] for r in ok])
    beat = pct < sv
    return {
        "count": int(beat.sum()),
        "max_amount": float(np.max(sv[beat] - pct[beat])) if beat.any() else 0.0,
    }


def reference_figures(records: Sequence[dict[str, Any]], k: int,
                      spec: RunSpec) -> dict[str, Any]:
    """Reference-quality figures for the ``k``-th ``N_p`` of a run (into ``certificate.reference``).

    ``settings`` and ``method`` of the reference; ``improved``: how often and by how much the
    whole search beat the best of its uniform samples (the paper's starting point); the
    reference's own figures (``reference.summarize``: the arena's IPOPT runs, the sampled
    reference's polish runs); ``percentile_beat_search``: environments where the percentile
    solution itself was lower than the search (the reference then is the percentile solution,
    gap 0); ``dense_check``: the fraction of checked environments in which the check beat the
    reference by more than :data:`DENSE_THRESHOLD` (target below 1 %), with its
    Clopper-Pearson 95 % upper limit.
    """
    ok, _ = split_records(records)
    ref = spec.reference
    key = getattr(ref, "improvement_key", "improved_by_more_than_threshold_fraction")
    summarize = getattr(ref, "summarize", None)
    return {
        "settings": spec.reference_settings(),
        "closed_loop": spec.family.reference_context(),
        "method": reference_method(ref),
        "n_environments": len(ok),
        **improvement_figures(ok, k, DENSE_THRESHOLD, key),
        **(summarize(ok, k) if callable(summarize) else {}),
        "percentile_beat_search": beat_search_figures(ok, k),
        "dense_check": dense_figures(ok, k, spec, float(getattr(ref, "check_threshold",
                                                                 DENSE_THRESHOLD)),
                                     DENSE_TARGET),
    }


def _gap_summary_of(spec: RunSpec, ok: list[dict[str, Any]], k: int, gaps: np.ndarray,
                    n_failed: int) -> dict[str, Any]:
    summary = gap_summary(gaps)
    summary["n_failed"] = n_failed
    summary.update(spec.family.gap_extras(ok, k))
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
            states=spec.family.states,
            seed=spec.seed,
            package_version=__version__,
            failures=len(failed),
            failed=failed,
            gap_summary=_gap_summary_of(spec, ok, k, gaps, len(failed)),
            reference=reference_figures(records, k, spec),
            timing=dict(timing),
            gaps_digest=gaps_digest([r["gap"][k] if r.get("ok") else np.nan for r in records]),
            **spec.family.certificate_fields(),
        )
    return out
