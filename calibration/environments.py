"""Per-environment work of a calibration run (Definition optimality_gap_RV made concrete).

For environment ``i`` of a :class:`~nmpc_gap.calibration.spec.RunSpec`, whatever the family
(:mod:`~nmpc_gap.calibration.family`; the arena is one):

1. the family poses the problem of every ``N_p`` (``family.pose``: a drawn scenario's problem,
   shared by every ``N_p``, or, e.g. for the arena in closed loop, one per ``N_p``);
2. the run's reference (:mod:`~nmpc_gap.calibration.references`) computes ``J*`` of each
   distinct problem, on stream ``(i, REFERENCE_STREAM, *suffix)``;
3. the controller solves it for every ``N_p`` (``family.solve``, stream
   ``(i, PERCENTILE_STREAM, N_p)``), and the gap is ``J(s*) - min(J*_ref, J(s*)) >= 0``, every
   value measured with the problem's own ``cost`` (checked: :func:`consistent_cost`);
4. on the dense-check share, the reference's check (``reference.dense_check``, else the best of
   uniform samples of the space) on stream ``(i, DENSE_STREAM, *suffix)``.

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
    rec: dict[str, list[Any]] = {k: [] for k in (
        "percentile_cost", "reference", "gap", "search_value", "best_sample", "source",
        "reference_x", "percentile_x")}
    extras: list[dict[str, Any]] = []
    for p, n in zip(posed, spec.n_samples, strict=True):
        ref = refs[p.suffix]
        j_star, x = fam.solve(p, n, streams.generator(PERCENTILE_STREAM, n))
        consistent_cost(p.problem, x, j_star, n)
        beat = j_star < ref.value
        rec["percentile_cost"].append(j_star)
        rec["reference"].append(min(ref.value, j_star))
        rec["gap"].append(j_star - min(ref.value, j_star))
        rec["search_value"].append(ref.value)
        rec["best_sample"].append(float(ref.figures.get("best_sample", ref.value)))
        rec["source"].append("percentile" if beat else ref.source)
        rec["reference_x"].append(_list(x) if beat else _list(ref.x))
        rec["percentile_x"].append(_list(x))
        extras.append({**{k: v for k, v in ref.figures.items() if k != "best_sample"},
                       **fam.describe(p, rec["reference_x"][-1])})
    for key in extras[0] if extras else ():
        rec[key] = [e.get(key) for e in extras]
    out: dict[str, Any] = dict(rec)
    if spec.dense.checks(index):
        out["dense"] = _dense(spec, streams, posed, refs)
    return out


def _dense(spec: RunSpec, streams: Any, posed: list[Any],
           refs: dict[tuple[int, ...], ReferenceResult]) -> list[dict[str, Any]]:
    """The dense check of each distinct problem's reference, listed per ``N_p``."""
    check = getattr(spec.reference, "dense_check", None)
    done: dict[tuple[int, ...], dict[str, Any]] = {}
    for p in posed:
        if p.suffix in done:
            continue
        value = refs[p.suffix].value
        g = streams.generator(DENSE_STREAM, *p.suffix)
        n = spec.dense.n_points
        best = (check(p.problem, value, n_points=n, rng=g) if callable(check)
                else uniform_dense_check(p.problem, value, n_points=n, rng=g))
        done[p.suffix] = {"n_points": n, "best": finite_or_none(best),
                          "beaten_by": max(0.0, float(value) - float(best))}
    return [done[p.suffix] for p in posed]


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
