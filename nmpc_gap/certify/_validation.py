"""Argument checks shared by the core: each error names the parameter and the value."""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

__all__ = [
    "check_probability",
    "check_positive_int",
    "check_real",
    "check_positive_float",
    "check_nonnegative_float",
    "as_generator",
    "real_array",
    "check_costs",
]


def check_probability(
    name: str, value: Any, *, low_open: bool = True, high_open: bool = False
) -> float:
    """Return ``value`` as a float in (0, 1] (or the interval the flags say), else raise."""
    if type(value) is float and 0.0 < value < 1.0:  # fast path for the hot loop
        return value
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    lo = "(" if low_open else "["
    hi = ")" if high_open else "]"
    ok = np.isfinite(v) and (v > 0 if low_open else v >= 0) and (v < 1 if high_open else v <= 1)
    if not ok:
        raise ValueError(f"{name} must be in {lo}0, 1{hi}, got {value!r}")
    return v


def check_positive_int(name: str, value: Any, *, minimum: int = 1) -> int:
    """Return ``value`` as an int >= ``minimum``; floats, bools and strings are refused."""
    if type(value) is int and value >= minimum:  # fast path for the hot loop
        return value
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value!r}")
    return v


def check_real(
    name: str, value: Any, *, low: float | None = None, high: float | None = None,
    low_open: bool = False, high_open: bool = False,
) -> float:
    """Return ``value`` as a finite float within the stated limits, else raise naming ``name``.

    ``low`` / ``high`` are the limits (None: unbounded); ``*_open`` makes a limit strict.
    Booleans, strings and complex numbers are refused with a TypeError.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    ok = math.isfinite(v)
    if ok and low is not None:
        ok = v > low if low_open else v >= low
    if ok and high is not None:
        ok = v < high if high_open else v <= high
    if not ok:
        parts = ["finite"]
        if low is not None:
            parts.append(f"{'>' if low_open else '>='} {low:g}")
        if high is not None:
            parts.append(f"{'<' if high_open else '<='} {high:g}")
        raise ValueError(f"{name} must be {' and '.join(parts)}, got {value!r}")
    return v


def check_positive_float(name: str, value: Any) -> float:
    """``value`` as a finite float > 0 (``check_real(name, value, low=0, low_open=True)``)."""
    return check_real(name, value, low=0.0, low_open=True)


def check_nonnegative_float(name: str, value: Any) -> float:
    """``value`` as a finite float >= 0."""
    return check_real(name, value, low=0.0)


def as_generator(
    rng: int | np.random.Generator | np.random.SeedSequence | None,
) -> np.random.Generator:
    """numpy's ``default_rng`` with a clear error for anything else."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (numbers.Integral, np.random.SeedSequence)):
        if isinstance(rng, bool):
            raise TypeError(f"rng must be an int, a numpy Generator or None, got {rng!r}")
        return np.random.default_rng(rng)
    raise TypeError(f"rng must be an int, a numpy Generator or None, got {rng!r}")


NAN_POLICIES = ("raise", "worst")


def real_array(values: Any, name: str = "cost", *, returned: bool = True) -> np.ndarray:
    """``values`` as a float array; complex or non-numeric values raise a TypeError naming ``name``.

    ``np.asarray(x, dtype=float)`` only warns on complex input and drops the imaginary part, so
    a complex-valued cost would be ranked by its real part alone. ``returned`` words the error
    for a function's output ("cost returned complex values") or for an argument.
    """
    if type(values) is np.ndarray and values.dtype == np.float64:  # fast path for the hot loop
        return values
    arr = np.asarray(values)
    what = f"{name} returned" if returned else f"{name} must be real numbers, got"
    if arr.dtype.kind == "c":
        raise TypeError(
            f"{what} complex values (dtype {arr.dtype}); costs must be real-valued (take the "
            "real part yourself only if the imaginary part is known to be zero)"
        )
    try:
        return arr.astype(float, copy=False)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{what} values that are not real numbers (dtype {arr.dtype}): "
                        f"{exc}") from None


def check_costs(costs: Any, n: int, *, nan_policy: str = "raise", name: str = "cost") -> np.ndarray:
    """Validate what a vectorised cost returned for ``n`` inputs; return a float ``(n,)`` array.

    Complex values are refused (:func:`real_array`). ``nan_policy="raise"`` refuses NaN/inf
    with the count; ``"worst"`` replaces each NaN and ``+inf`` by the largest finite cost of the
    same call, so they are never the minimum and never create an infinite variance. ``-inf``
    always raises: it is the best possible cost, so making it the worst would call a sample
    that beats every other one the worst (an optimistic certificate), and it cannot be ranked
    among the finite costs either.
    """
    if nan_policy not in NAN_POLICIES:
        raise ValueError(f"nan_policy must be one of {NAN_POLICIES}, got {nan_policy!r}")
    arr = real_array(costs, name)
    if arr.shape != (n,):
        raise ValueError(
            f"{name} must return an array of shape ({n},) for {n} samples, got shape {arr.shape}"
        )
    # a finite sum proves every term finite; only an inf/nan (or overflowing) sum needs a scan
    if math.isfinite(np.add.reduce(arr)):
        return arr
    bad = ~np.isfinite(arr)
    if bad.any():
        n_neg = int(np.count_nonzero(np.isneginf(arr)))
        if nan_policy == "raise":
            hint = (
                f"; {n_neg} of them -inf, which no nan_policy can rank: fix the cost"
                if n_neg else "; fix the cost or pass nan_policy='worst' to treat them as "
                "the worst cost"
            )
            raise ValueError(
                f"{name} returned {int(bad.sum())} non-finite value(s) (NaN or inf) out of {n}"
                + hint
            )
        if n_neg:
            raise ValueError(
                f"{name} returned -inf (the best possible value) for {n_neg} of {n} samples; "
                "it cannot be ranked, and nan_policy='worst' replaces only NaN and +inf: fix "
                "the cost (e.g. clip it to a finite lower bound)"
            )
        if bad.all():
            raise ValueError(
                f"{name} returned no finite value among {n}; nan_policy='worst' "
                "needs at least one finite cost"
            )
        arr = arr.copy()
        arr[bad] = arr[~bad].max()
    return arr
