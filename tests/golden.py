"""Comparisons for the golden (recorded-fixture) tests, so that they hold on any CPU.

numpy picks SIMD kernels for ``sin``/``cos``/``exp``/``sort`` at run time; AVX-512, AVX2 and the
x86-64-v2 baseline round differently in the last bit and order ``-0.0``/``0.0`` differently. A
fixture recorded on one machine therefore holds *values*, and a test compares floats with a
tolerance it states and justifies (:func:`assert_close`), integers, booleans and strings exactly,
and ``-0.0 == 0.0`` (``==`` semantics: a sign of zero is not a result). Every golden test module
carries ``pytestmark = pytest.mark.golden``; ``.ci/run`` runs them a second time with numpy's
dispatch cut to the baseline (``NPY_DISABLE_CPU_FEATURES``).

Conventions:

- ``rtol``/``atol`` are module constants of the test with a comment deriving them from the
  arithmetic (a few operations: ``1e-12``; a long loop: what its error growth allows);
- a discrete outcome that follows from floats (a chosen index, a collision) must match exactly,
  except where the recorded margin is within the tolerance; the test counts those exceptions
  and bounds their number;
- the fixture is written by a function next to it (``python <the file>`` regenerates it).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def close_mask(got: Any, want: Any, *, rtol: float, atol: float) -> np.ndarray:
    """Elementwise ``|got - want| <= atol + rtol * |want|``; equal infinities and NaN at the same
    place count as close, ``-0.0`` equals ``0.0``."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    with np.errstate(invalid="ignore"):
        ok = np.abs(got - want) <= atol + rtol * np.abs(want)
    return ok | (got == want) | (np.isnan(got) & np.isnan(want))


def assert_close(got: Any, want: Any, *, rtol: float, atol: float, what: str = "") -> None:
    """``got`` equals ``want`` within the tolerance: same shape, floats within ``rtol``/``atol``
    (see :func:`close_mask`), anything else exactly; the message names the first bad element."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, f"{what}: shape {got.shape} != recorded {want.shape}"
    if want.dtype.kind in "fc" or got.dtype.kind in "fc":
        ok = close_mask(got, want, rtol=rtol, atol=atol)
    else:
        ok = got == want
    if not np.all(ok):
        bad = np.argwhere(~np.asarray(ok))
        first = tuple(int(i) for i in bad[0])
        raise AssertionError(f"{what}: {len(bad)} of {want.size} elements differ, first at "
                             f"{first}: {got[first]!r} != recorded {want[first]!r} "
                             f"(rtol={rtol}, atol={atol})")


def scalar_close(got: float, want: float, *, rtol: float, atol: float) -> bool:
    """:func:`close_mask` for two Python floats."""
    if math.isnan(want) or math.isnan(got):
        return math.isnan(want) and math.isnan(got)
    return got == want or abs(got - want) <= atol + rtol * abs(want)


def json_differences(got: Any, want: Any, *, rtol: float, atol: float, path: str = "") -> list[str]:
    """Where two JSON-like values differ: dict keys, list lengths, strings, integers and booleans
    exactly, floats within the tolerance (:func:`scalar_close`)."""
    if isinstance(want, dict):
        if not isinstance(got, dict) or sorted(got) != sorted(want):
            return [f"{path}: keys {sorted(got) if isinstance(got, dict) else got!r} != "
                    f"recorded {sorted(want)}"]
        return [d for k in want for d in json_differences(got[k], want[k], rtol=rtol,
                                                          atol=atol, path=f"{path}/{k}")]
    if isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            return [f"{path}: {got!r} != recorded {want!r}"]
        return [d for i, (a, b) in enumerate(zip(got, want, strict=True))
                for d in json_differences(a, b, rtol=rtol, atol=atol, path=f"{path}[{i}]")]
    if isinstance(want, float) and isinstance(got, float | int) and not isinstance(got, bool):
        ok = scalar_close(float(got), want, rtol=rtol, atol=atol)
    else:
        ok = type(got) is type(want) and got == want
    return [] if ok else [f"{path}: {got!r} != recorded {want!r}"]


def index_flips(got: Any, want: Any, costs: Any, *, rtol: float,
                atol: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows where a chosen index (``got``/``want`` of shape ``(n,)``, into the rows of the
    recorded ``costs`` ``(n, m)``) differs: ``(changed, near_ties)``. A near tie is a row whose
    recorded costs at the two indices differ by no more than the tolerance (an exact tie is
    decided by a deterministic rule, so it is a change); anything else is a change."""
    got, want, costs = np.asarray(got), np.asarray(want), np.asarray(costs, dtype=float)
    rows = np.flatnonzero(got != want)
    a, b = costs[rows, got[rows]], costs[rows, want[rows]]
    tie = (a != b) & close_mask(a, b, rtol=rtol, atol=atol)
    return rows[~tie], rows[tie]


def assert_steps_close(got: dict[str, Any], want: dict[str, Any], *, rtol: float, atol: float,
                       max_near_ties: int, what: str) -> None:
    """Recorded MPC steps (``samples``, ``costs``, ``feasible``, ``index``, ``control``):
    floats within the tolerance, the chosen index exact except at most ``max_near_ties`` near
    ties (:func:`index_flips`), the control compared where the index is the same."""
    for key in ("samples", "costs", "feasible"):
        assert_close(got[key], want[key], rtol=rtol, atol=atol, what=f"{what}: {key}")
    changed, ties = index_flips(got["index"], want["index"], want["costs"], rtol=rtol,
                                atol=atol)
    assert changed.size == 0, f"{what}: {changed.size} chosen indices differ, {changed[:5]}"
    assert ties.size <= max_near_ties, f"{what}: {ties.size} near ties flipped"
    same = got["index"] == want["index"]
    assert_close(got["control"][same], want["control"][same], rtol=rtol, atol=atol,
                 what=f"{what}: control")
