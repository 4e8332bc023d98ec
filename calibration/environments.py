"""Per-environment work of a calibration run (Definition optimality_gap_RV made concrete).

For environment ``i`` of a :class:`~nmpc_gap.calibration.spec.RunSpec`, whatever the family
(:mod:`~nmpc_gap.calibration.family`; the arena is one):

1. the family poses the problem of every ``N_p`` (``family.pose``: a drawn scenario's problem,
   shared by every ``N_p``, or, e.g. for the arena in closed loop, one per ``N_p``);
2. the run's reference (:mod:`~nmpc_gap.calibration.references`) computes ``J*`` of each
   distinct problem, on stream ``(i, REFERENCE_STREAM, *suffix)``;
3. the controller solves it for every ``N_p`` (``family.solve``, stream
   ``(i, PERCENTILE_STREAM, N_p)``), and the gap is ``J(s*) - min(J*_ref, J*_check, J(s*))
   >= 0``, every value measured with the problem's own ``cost`` (checked:
   :func:`consistent_cost`);
4. on the dense-check share, before the gaps, the reference's check (``reference.dense_check``,
   else the best of uniform samples of the space) on stream ``(i, DENSE_STREAM, *suffix)``:
   a value it finds below the reference enters the gap (``source = "check"``), and the
   certificate records how often that happened (a reference beaten too often is refused for
   use: :meth:`~nmpc_gap.mpc.certificate.CalibrationCertificate.check_usable`).

The result is one JSON-able record per environment (:func:`compute_environment`), with the
same fields for every family: the gaps, costs and decisions, the reference's figures and the
family's ``describe`` fields, each a list over ``N_p``. An environment whose gap cannot be
computed (an exception while posing, solving or referencing it, a non-finite cost) gives a
record with ``ok = False`` and the ``reason``.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nmpc_gap.calibration.family import consistent_cost
from nmpc_gap.calibration.references import ReferenceResult, finite_or_none, uniform_dense_check
from nmpc_gap.calibration.spec import RunSpec
from nmpc_gap.calibration.streams import DENSE_STREAM, PERCENTILE_STREAM, REFERENCE_STREAM

__all__ = ["compute_environment", "run_environments"]


def _list(x: Any) -> list[float] | None:
    return None if x is None else np.asarray(x, dtype=float).reshape(-1).tolist()


def _fields(spec: RunSpec, index: int) -> dict[str, Any]:
    """The record fields of environment ``index`` (raises on a bad family or problem)."""
    fam, streams = spec.family, spec.streams(index)
    posed = fam.pose(streams, spec.n_samples)
    refs: dict[tuple[int, ...], ReferenceResult] = {}
    for p in posed:
        if p.suffix not in refs:
            ref = spec.reference.optimum(p.problem, streams.generator(REFERENCE_STREAM,
                                                                      *p.suffix))
            if not isinstance(ref, ReferenceResult):
                raise TypeError(f"reference.optimum must return a ReferenceResult, got "
                                f"{type(ref).__name__}")
            refs[p.suffix] = ref
    checks = _dense(spec, streams, posed, refs) if spec.dense.checks(index) else None
    rec: dict[str, list[Any]] = {k: [] for k in (
        "percentile_cost", "reference", "gap", "search_value", "best_sample", "source",
        "reference_x", "percentile_x")}
    extras: list[dict[str, Any]] = []
    for p, n in zip(posed, spec.n_samples, strict=True):
        ref = refs[p.suffix]
        j_star, x = fam.solve(p, n, streams.generator(PERCENTILE_STREAM, n))
        consistent_cost(p.problem, x, j_star, n)
        best, source, best_x = ref.value, ref.source, ref.x
        found = None if checks is None else checks[p.suffix]
        if found is not None and found[0] < best:  # the check's value enters the gap
            best, source, best_x = found[0], "check", found[1]
        rec["percentile_cost"].append(j_star)
        rec["reference"].append(min(best, j_star))
        rec["gap"].append(j_star - min(best, j_star))
        rec["search_value"].append(ref.value)
        sample = ref.figures.get("best_sample")
        rec["best_sample"].append(ref.value if sample is None else float(sample))
        rec["source"].append("percentile" if j_star < best else source)
        rec["reference_x"].append(_list(x) if j_star < best else _list(best_x))
        rec["percentile_x"].append(_list(x))
        figures = {k: v for k, v in ref.figures.items() if k != "best_sample"}
        if "time" in figures:  # wall clock: recorded, not compared on resume
            figures["reference_seconds"] = figures.pop("time")
        extras.append({**figures, **fam.describe(p, rec["reference_x"][-1])})
    for key in extras[0] if extras else ():
        rec[key] = [e.get(key) for e in extras]
    out: dict[str, Any] = dict(rec)
    if checks is not None:
        out["dense"] = [_dense_record(spec, refs[p.suffix].value, checks[p.suffix])
                        for p in posed]
    return out


def _dense(spec: RunSpec, streams: Any, posed: list[Any],
           refs: dict[tuple[int, ...], ReferenceResult]
           ) -> dict[tuple[int, ...], tuple[float, Any]]:
    """The check of each distinct problem's reference: ``suffix -> (best value, decision)``."""
    check = getattr(spec.reference, "dense_check", None)
    done: dict[tuple[int, ...], tuple[float, Any]] = {}
    for p in posed:
        if p.suffix in done:
            continue
        value = refs[p.suffix].value
        g = streams.generator(DENSE_STREAM, *p.suffix)
        n = spec.dense.n_points
        found = (check(p.problem, value, n_points=n, rng=g) if callable(check)
                 else uniform_dense_check(p.problem, value, n_points=n, rng=g))
        best, x = found if isinstance(found, tuple) else (found, None)
        done[p.suffix] = (float(best), x)
    return done


def _dense_record(spec: RunSpec, value: float, found: tuple[float, Any]) -> dict[str, Any]:
    return {"n_points": spec.dense.n_points, "best": finite_or_none(found[0]),
            "beaten_by": max(0.0, float(value) - float(found[0]))}


def _failure_reason(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" at {Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"[:500]


def compute_environment(spec: RunSpec, index: int) -> dict[str, Any]:
    """Gaps of environment ``index`` for every ``N_p`` of ``spec`` (a JSON-able record).

    Never raises for a problem with the environment itself: the record then has
    ``ok = False`` and the ``reason``.
    """
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"index": int(index), "ok": False, "reason": None}
    try:
        rec.update(_fields(spec, index), ok=True)
    except Exception as exc:  # noqa: BLE001 - recorded, never dropped
        rec.update(ok=False, reason=_failure_reason(exc))
    rec["seconds"] = time.perf_counter() - t0
    return rec


def run_environments(spec: RunSpec, indices: Sequence[int]) -> list[dict[str, Any]]:
    """The task a worker runs: :func:`compute_environment` for a batch of indices."""
    return [compute_environment(spec, int(i)) for i in indices]
