"""Decision spaces with uniform samplers (Assumption percentile: ``s_i ~ U[S]``).

Every space has ``.dim``, ``.sample(n, rng) -> (n, dim)`` and ``.contains(X) -> bool (n,)``.
``sample`` draws i.i.d. uniform decisions, which is what Theorems 1 and 2 assume: uniform in
volume for continuous spaces (:class:`Box`, :class:`Annulus`) and uniform over elements for
discrete ones (:class:`Permutations`, :class:`Finite`).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from nmpc_gap.certify._validation import (
    as_generator,
    check_nonnegative_float,
    check_positive_float,
    check_positive_int,
)

__all__ = ["Space", "Box", "Annulus", "Permutations", "Finite", "check_space"]

_TWO_PI = 2.0 * math.pi


@runtime_checkable
class Space(Protocol):
    """What :func:`percentile_minimize` and :func:`bound_gap` need of a decision space."""

    @property
    def dim(self) -> int: ...

    def sample(self, n: int, rng: Any = None) -> np.ndarray: ...

    def contains(self, x: Any) -> np.ndarray: ...


_CHECKED_TYPES: set[type] = set()
"""Types already seen to have ``dim``, ``sample`` and ``contains`` (filled by check_space)."""


def check_space(space: Any, name: str = "space") -> Any:
    """Return ``space`` if it is a decision space (:class:`Space`), else raise a TypeError.

    A structural check (``dim``, ``sample``, ``contains``), cached per type: ``isinstance`` on
    the runtime-checkable protocol costs ~20 us, too much for the percentile hot path.
    """
    cls = type(space)
    if cls in _CHECKED_TYPES:
        return space
    if (
        isinstance(space, type)
        or not hasattr(space, "dim")
        or not callable(getattr(space, "sample", None))
        or not callable(getattr(space, "contains", None))
    ):
        raise TypeError(
            f"{name} must be a Space (Box, Annulus, Permutations, Finite), got {space!r:.80}"
        )
    _CHECKED_TYPES.add(cls)
    return space


def _float_vector(name: str, value: Any) -> np.ndarray:
    """``value`` as a 1-D float array, or a TypeError naming ``name``."""
    try:
        arr = np.asarray(value)
        kind = arr.dtype.kind
        if kind not in "biuf" and not (
            kind == "O" and all(isinstance(v, numbers.Real) for v in arr.flat)
        ):
            raise TypeError(kind)
        arr = arr.astype(float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be an array of real numbers, got {value!r:.80}") from None
    return np.atleast_1d(arr)


def _as_rows(x: Any, dim: int, name: str = "x") -> np.ndarray:
    arr = np.asarray(x)
    if arr.ndim == 1 and arr.shape[0] == dim:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{name} must have shape (n, {dim}) or ({dim},), got shape {arr.shape}")
    return arr


@dataclass(frozen=True, eq=False)
class Box:
    """Axis-aligned box ``[low, high]`` (any dimension), sampled uniformly.

    Parameters
    ----------
    low, high : array_like of shape (dim,)
        Corner coordinates; ``low < high`` element-wise.
    """

    low: np.ndarray
    high: np.ndarray

    def __init__(self, low: Any, high: Any) -> None:
        lo = _float_vector("low", low)
        hi = _float_vector("high", high)
        if lo.ndim != 1 or hi.shape != lo.shape:
            raise ValueError(
                f"low and high must be 1-D of the same shape, got {lo.shape} and {hi.shape}"
            )
        if lo.size == 0:
            raise ValueError(
                f"low and high must have at least one coordinate, got the empty shape {lo.shape}"
            )
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"low and high must be finite, got low={lo}, high={hi}")
        if np.any(lo >= hi):
            raise ValueError(f"low must be < high in every coordinate, got low={lo}, high={hi}")
        width = hi - lo
        for a in (lo, hi, width):
            a.setflags(write=False)
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)
        object.__setattr__(self, "_width", width)
        # a hypercube scales by scalars, which numpy does ~2x faster than a row broadcast
        cube = bool(np.all(width == width[0]) and np.all(lo == lo[0]))
        object.__setattr__(self, "_scale", (float(width[0]), float(lo[0])) if cube else None)

    @property
    def dim(self) -> int:
        return int(self.low.shape[0])

    @property
    def volume(self) -> float:
        return float(np.prod(self.high - self.low))

    def sample(self, n: int, rng: Any = None) -> np.ndarray:
        n = check_positive_int("n", n, minimum=0)
        out = as_generator(rng).random((n, self.low.shape[0]))
        if self._scale is not None:
            out *= self._scale[0]
            out += self._scale[1]
        else:
            out *= self._width
            out += self.low
        return out

    def contains(self, x: Any) -> np.ndarray:
        X = _as_rows(x, self.dim)
        return np.all((X >= self.low) & (X <= self.high), axis=1)

    def __repr__(self) -> str:
        return f"Box(low={self.low.tolist()}, high={self.high.tolist()})"


@dataclass(frozen=True, eq=False)
class Annulus:
    """Planar annulus ``r_min <= ||x - center|| <= r_max``, uniform in area.

    Optionally intersected with an axis-aligned ``bounds`` box (``(low, high)``), as the MPC's
    waypoint set ``{0.05 <= ||w - p|| <= 0.2} ∩ W``; the intersection is sampled uniformly by
    vectorised rejection.

    Parameters
    ----------
    center : array_like of shape (2,)
    r_min, r_max : float
        Inner and outer radius, ``0 <= r_min <= r_max``, ``r_max > 0``.
    bounds : tuple (low, high) of shape-(2,) arrays, optional
        Clip region; must overlap the annulus.
    """

    center: np.ndarray
    r_min: float
    r_max: float
    bounds: tuple[np.ndarray, np.ndarray] | None = field(default=None)

    def __init__(self, center: Any, r_min: float, r_max: float, bounds: Any = None) -> None:
        c = _float_vector("center", center).reshape(-1)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ValueError(f"center must be a finite point of shape (2,), got {center!r}")
        r_min = check_nonnegative_float("r_min", r_min)
        r_max = check_positive_float("r_max", r_max)
        if r_min > r_max:
            raise ValueError(f"r_min must be <= r_max, got r_min={r_min}, r_max={r_max}")
        c.setflags(write=False)
        b = None
        if bounds is not None:
            if isinstance(bounds, (str, bytes)) or not hasattr(bounds, "__len__") or len(
                    bounds) != 2:
                raise TypeError(f"bounds must be a pair (low, high), got {bounds!r:.80}")
            box = Box(bounds[0], bounds[1])
            if box.dim != 2:
                raise ValueError(f"bounds must be 2-D, got dimension {box.dim}")
            near = np.clip(c, box.low, box.high)
            far = np.where(np.abs(box.low - c) > np.abs(box.high - c), box.low, box.high)
            if np.linalg.norm(near - c) > r_max or np.linalg.norm(far - c) < r_min:
                raise ValueError(
                    f"bounds {box.low.tolist()}..{box.high.tolist()} do not overlap the annulus "
                    f"around {c.tolist()} with radii [{r_min}, {r_max}]"
                )
            # a box that contains the whole disc clips nothing: sample without rejection
            if np.all(c - r_max >= box.low) and np.all(c + r_max <= box.high):
                b_active = False
            else:
                b_active = True
            b = (box.low, box.high)
        else:
            b_active = False
        object.__setattr__(self, "_clipped", b_active)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "r_min", r_min)
        object.__setattr__(self, "r_max", r_max)
        object.__setattr__(self, "bounds", b)

    @classmethod
    def unchecked(
        cls, center: np.ndarray, r_min: float, r_max: float, low: np.ndarray, high: np.ndarray
    ) -> Annulus:
        """The annulus around ``center[:2]`` clipped to the box ``[low, high]``, unvalidated.

        For hot paths whose arguments are valid by construction (the MPC's waypoint set around
        a pose inside ``[low, high]``, rebuilt every step): ``0 <= r_min <= r_max``, ``r_max >
        0``, a finite centre whose annulus overlaps the box, and ``low`` / ``high`` float arrays
        of shape (2,) (kept by reference, not copied). Nothing is checked; invalid arguments
        give a space that samples wrongly. Use the constructor anywhere else.
        """
        self = object.__new__(cls)
        c = np.array(center[:2], dtype=float)
        c.setflags(write=False)
        clipped = bool(
            c[0] - r_max < low[0]
            or c[1] - r_max < low[1]
            or c[0] + r_max > high[0]
            or c[1] + r_max > high[1]
        )
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "r_min", float(r_min))
        object.__setattr__(self, "r_max", float(r_max))
        object.__setattr__(self, "bounds", (low, high))
        object.__setattr__(self, "_clipped", clipped)
        return self

    @property
    def dim(self) -> int:
        return 2

    def _sample_ring(self, n: int, g: np.random.Generator) -> np.ndarray:
        # inverse CDF of the radius for uniform area: r^2 uniform in [r_min^2, r_max^2]
        u = g.random((2, n))
        r = u[0]
        t = u[1]
        r_min2 = self.r_min**2
        r *= self.r_max**2 - r_min2
        r += r_min2
        np.sqrt(r, out=r)
        t *= _TWO_PI
        out = np.empty((n, 2))
        x = out[:, 0]
        y = out[:, 1]
        np.cos(t, out=x)
        np.sin(t, out=y)
        x *= r
        y *= r
        cx, cy = self.center.tolist()  # (the same float64 additions as with numpy scalars)
        x += cx
        y += cy
        return out

    def sample(self, n: int, rng: Any = None) -> np.ndarray:
        n = check_positive_int("n", n, minimum=0)
        g = as_generator(rng)
        if not self._clipped:
            return self._sample_ring(n, g)
        lo, hi = self.bounds
        lx, ly = np.asarray(lo, dtype=float).tolist()  # the same comparisons, per coordinate
        hx, hy = np.asarray(hi, dtype=float).tolist()
        out = np.empty((n, 2))
        filled = 0
        draw = n
        for _ in range(1000):
            if filled >= n:
                break
            cand = self._sample_ring(max(draw, 16), g)
            x, y = cand[:, 0], cand[:, 1]
            inside = x >= lx
            inside &= x <= hx
            inside &= y >= ly
            inside &= y <= hy
            keep = cand[inside]
            take = min(len(keep), n - filled)
            out[filled : filled + take] = keep[:take]
            filled += take
            # acceptance rate estimate for the next draw
            rate = max(len(keep) / len(cand), 1e-3)
            draw = int(math.ceil((n - filled) / rate * 1.2)) + 8
        else:  # pragma: no cover - needs a vanishing overlap
            raise RuntimeError("Annulus.sample: the bounded annulus has (almost) no area")
        return out

    def contains(self, x: Any) -> np.ndarray:
        X = _as_rows(x, 2)
        d2 = np.sum((X - self.center) ** 2, axis=1)
        tol = 1e-12
        ok = (d2 >= self.r_min**2 - tol) & (d2 <= self.r_max**2 + tol)
        if self.bounds is not None:
            ok &= np.all((X >= self.bounds[0]) & (X <= self.bounds[1]), axis=1)
        return ok

    def __repr__(self) -> str:
        b = (
            ""
            if self.bounds is None
            else f", bounds=({self.bounds[0].tolist()}, {self.bounds[1].tolist()})"
        )
        return f"Annulus(center={self.center.tolist()}, r_min={self.r_min}, r_max={self.r_max}{b})"


@dataclass(frozen=True)
class Permutations:
    """Uniformly random permutations of ``0..n-1`` as integer rows (e.g. TSP tours).

    Parameters
    ----------
    n : int
        Number of elements (``dim``).
    fixed_first : int, optional
        If given, every permutation starts with this element and the rest are uniform; for a
        closed tour this removes the rotation symmetry without changing the tour-length law.
    """

    n: int
    fixed_first: int | None = None

    def __post_init__(self) -> None:
        check_positive_int("n", self.n)
        if self.fixed_first is not None:
            check_positive_int("fixed_first", self.fixed_first, minimum=0)
            if self.fixed_first >= self.n:
                raise ValueError(
                    f"fixed_first must be in [0, {self.n - 1}], got {self.fixed_first}"
                )

    @property
    def dim(self) -> int:
        return int(self.n)

    @property
    def size(self) -> int:
        """Number of elements of the space."""
        return math.factorial(self.n - (self.fixed_first is not None))

    def sample(self, n: int, rng: Any = None) -> np.ndarray:
        k = check_positive_int("n", n, minimum=0)
        g = as_generator(rng)
        if self.fixed_first is None:
            return np.argsort(g.random((k, self.n)), axis=1)
        rest = np.array([i for i in range(self.n) if i != self.fixed_first])
        perm = rest[np.argsort(g.random((k, self.n - 1)), axis=1)]
        return np.concatenate([np.full((k, 1), self.fixed_first, dtype=perm.dtype), perm], axis=1)

    def contains(self, x: Any) -> np.ndarray:
        X = _as_rows(x, self.n)
        if not np.issubdtype(X.dtype, np.integer):
            Xi = np.rint(X)
            integral = np.all(Xi == X, axis=1)
            X = Xi.astype(np.int64)
        else:
            integral = np.ones(len(X), dtype=bool)
        ok = integral & np.all(np.sort(X, axis=1) == np.arange(self.n), axis=1)
        if self.fixed_first is not None:
            ok &= X[:, 0] == self.fixed_first
        return ok


@dataclass(frozen=True, eq=False)
class Finite:
    """A finite set of decisions, sampled uniformly with replacement.

    The law is uniform over the *distinct* elements, as ``U[S]`` over a finite ``S`` means
    (Assumption boundedness: "a finite number of elements"): repeated rows of ``values`` are
    dropped (the first occurrence is kept, in order), so a duplicated value does not get twice
    the weight. ``size`` and ``values`` are the distinct elements.

    Parameters
    ----------
    values : array_like of shape (m,) or (m, dim)
        The elements; a 1-D array is a set of scalars (``dim = 1``). Numeric values must be
        finite.
    """

    values: np.ndarray

    def __init__(self, values: Any) -> None:
        v = np.asarray(values)
        if v.ndim == 1:
            v = v[:, None]
        if v.ndim != 2 or v.shape[0] == 0 or v.shape[1] == 0:
            raise ValueError(
                f"values must be a non-empty (m,) or (m, dim) array, got shape {v.shape}"
            )
        if v.dtype.kind in "fc" and not np.all(np.isfinite(v)):
            raise ValueError(
                f"values must be finite, got {int(np.count_nonzero(~np.isfinite(v)))} "
                "non-finite entries (NaN or inf)"
            )
        v = _distinct_rows(v).copy()
        v.setflags(write=False)
        object.__setattr__(self, "values", v)

    @property
    def dim(self) -> int:
        return int(self.values.shape[1])

    @property
    def size(self) -> int:
        """Number of distinct elements."""
        return int(self.values.shape[0])

    def sample(self, n: int, rng: Any = None) -> np.ndarray:
        n = check_positive_int("n", n, minimum=0)
        g = as_generator(rng)
        return self.values[g.integers(0, self.size, size=n)]

    def contains(self, x: Any) -> np.ndarray:
        X = _as_rows(x, self.dim)
        return np.any(np.all(X[:, None, :] == self.values[None, :, :], axis=2), axis=1)

    def __repr__(self) -> str:
        return f"Finite(<{self.size} values of dim {self.dim}>)"


def _distinct_rows(v: np.ndarray) -> np.ndarray:
    """The distinct rows of ``v`` in first-seen order (``==`` equality, so ``-0.0 == 0.0``)."""
    if v.dtype.kind != "O":
        _, first = np.unique(v, axis=0, return_index=True)
        return v[np.sort(first)]
    keep: list[int] = []
    for i in range(v.shape[0]):
        if not any(np.array_equal(v[i], v[j]) for j in keep):
            keep.append(i)
    return v[keep]
