"""Per-environment work and reference figures for a family other than the arena (Theorem 3).

Environment ``i`` of a run with ``spec.family`` set, with the arena's seed streams
(:mod:`~nmpc_gap.calibration.spec`):

1. ``problem = family.sample(SeedSequence(seed, spawn_key=(i, SCENE_STREAM)))`` (in the worker,
   so a problem may hold closures);
2. its reference (:func:`~nmpc_gap.calibration.family_reference.family_reference`, stream
   ``(i, REFERENCE_STREAM)``), shared by every ``N_p``;
3. for each ``N_p``: ``percentile_minimize(problem.cost, problem.space, N_p)`` on stream
   ``(i, PERCENTILE_STREAM, N_p)`` (with the problem's ``tie_break`` if it has one, as
   :meth:`~nmpc_gap.SamplingMPC.solve` does) and the gap ``J(s*) - min(J_ref, J(s*)) >= 0``;
4. on the dense-check share, the best of ``n_points`` uniform samples (stream
   ``(i, DENSE_STREAM)``) against the reference.

:func:`family_record` returns the record's fields (the caller records failures);
:func:`family_reference_figures` the certificate's ``reference`` figures.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from nmpc_gap.calibration.family_reference import (
    DEFAULT_METHOD,
    checked_cost,
    checked_problem,
    family_dense_check,
    family_reference,
)
from nmpc_gap.calibration.spec import (
    DENSE_STREAM,
    PERCENTILE_STREAM,
    REFERENCE_STREAM,
    SCENE_STREAM,
    RunSpec,
)
from nmpc_gap.certify.binomial import clopper_pearson_upper
from nmpc_gap.certify.percentile import percentile_minimize

__all__ = ["beat_search_figures", "dense_figures", "family_record", "family_reference_figures",
           "improvement_figures"]


def _list(x: Any) -> list[float] | None:
    return None if x is None else np.asarray(x, dtype=float).reshape(-1).tolist()


def family_record(spec: RunSpec, index: int) -> dict[str, Any]:
    """The fields of environment ``index``'s record (raises on a bad family or problem)."""
    fam = spec.family
    assert fam is not None
    problem = checked_problem(fam.obj.sample(spec.generator(index, SCENE_STREAM)))
    ref = family_reference(problem, spec.reference, spec.generator(index, REFERENCE_STREAM),
                           fam.obj)
    tie_break = getattr(problem, "tie_break", None)
    rec: dict[str, list[Any]] = {k: [] for k in ("percentile_cost", "reference", "gap",
                                                 "source", "reference_x", "percentile_x")}
    for n in spec.n_samples:
        res = percentile_minimize(lambda Z: checked_cost(problem, Z), problem.space, n,
                                  rng=spec.generator(index, PERCENTILE_STREAM, n),
                                  tie_break=tie_break)
        j_star = float(res.cost)
        if not math.isfinite(j_star):
            raise ValueError(f"non-finite percentile cost {j_star!r} for N_p={n}")
        beat = j_star < ref.value
        ref_value = min(ref.value, j_star)
        rec["percentile_cost"].append(j_star)
        rec["reference"].append(ref_value)
        rec["gap"].append(j_star - ref_value)
        rec["source"].append("percentile" if beat else ref.source)
        rec["reference_x"].append(_list(res.x) if beat else _list(ref.x))
        rec["percentile_x"].append(_list(res.x))
    m = len(spec.n_samples)
    out: dict[str, Any] = {
        **rec,
        "search_value": [ref.value] * m,
        "best_sample": [ref.best_sample_value] * m,
        "polish_success": [ref.polish_success] * m,
        "polish_iterations": [ref.polish_iterations] * m,
        "polish_values": [ref.polish_values] * m,
        "n_evaluations": [ref.n_evaluations] * m,
    }
    if spec.dense.checks(index):
        best, beaten = family_dense_check(problem, ref.value, n_points=spec.dense.n_points,
                                          rng=spec.generator(index, DENSE_STREAM))
        out["dense"] = [{"n_points": spec.dense.n_points, "best": best,
                         "beaten_by": beaten}] * m
    return out


def dense_figures(ok: list[dict[str, Any]], k: int, spec: RunSpec, threshold: float,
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


def improvement_figures(ok: list[dict[str, Any]], k: int, threshold: float,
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


def beat_search_figures(ok: list[dict[str, Any]], k: int) -> dict[str, Any]:
    """How often, and by how much at most, the percentile solution beat the search."""
    sv = np.array([r["search_value"][k] for r in ok])
    pct = np.array([r["percentile_cost"][k] for r in ok])
    beat = pct < sv
    return {
        "count": int(beat.sum()),
        "max_amount": float(np.max(sv[beat] - pct[beat])) if beat.any() else 0.0,
    }


def family_reference_figures(records: Sequence[dict[str, Any]], k: int, spec: RunSpec, *,
                             threshold: float, target: float) -> dict[str, Any]:
    """Reference-quality figures of the ``k``-th ``N_p`` (the arena's keys where they apply):
    how often and by how much the polish beat the best uniform sample, the polish runs, how
    often the percentile solution beat the search, and the dense check (share of checked
    environments where a dense uniform search beat the reference by more than
    ``threshold``)."""
    fam = spec.family
    assert fam is not None
    ok = [r for r in records if r.get("ok")]
    success = [s for r in ok for s in r["polish_success"][k]]
    iters = [i for r in ok for i in r["polish_iterations"][k]]
    return {
        "settings": spec.reference.to_dict(),
        "closed_loop": None,
        "method": "family.reference(problem, rng)" if fam.has_reference else DEFAULT_METHOD,
        "n_environments": len(ok),
        **improvement_figures(ok, k, threshold, "improved_by_more_than_threshold_fraction"),
        "polish": {
            "runs": len(success),
            "converged": int(sum(success)),
            "iterations_mean": float(np.mean(iters)) if iters else 0.0,
            "iterations_max": int(max(iters)) if iters else 0,
        },
        "percentile_beat_search": beat_search_figures(ok, k),
        "dense_check": dense_figures(ok, k, spec, threshold, target),
    }
