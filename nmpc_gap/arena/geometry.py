"""General scene geometry: axis-aligned rectangles, circles and goal points, vectorised.

A general :class:`~nmpc_gap.arena.scene.Scene` (one with a ``workspace`` other than the paper's,
or with ``obstacle_shapes`` / ``goal_shapes``) describes its world with these shapes instead of
(or besides) grid cells. The edge conventions are those of :mod:`nmpc_gap.arena.grid`:

* **Obstacles are open**, and their *union* is what counts: a point is in an obstacle iff the
  four probes ``p + (+-t, +-t)`` (``t =`` :data:`~nmpc_gap.arena.grid.EDGE_TOLERANCE`) each lie in
  a closed obstacle shape or outside the workspace (:func:`in_union_interior`). So a point on the
  free edge of a rectangle is free (a robot may drive along it), a point on the seam between two
  touching rectangles, or between a rectangle and the workspace's border, is not.
* **Goals are closed** (up to the same tolerance); a :class:`Point` goal is the closed disc of
  radius ``tolerance`` around its position.
* **The workspace is closed** (a :class:`Rectangle`).

Shapes are frozen, hashable dataclasses; :func:`shape_from_dict` / ``to_dict`` give their JSON
form (``{"type": "rectangle" | "circle" | "point", ...}``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nmpc_gap.certify._validation import check_positive_float, check_real

__all__ = [
    "Rectangle",
    "Circle",
    "Point",
    "Shape",
    "as_shape",
    "shape_from_dict",
    "in_any",
    "in_union_interior",
    "segment_enters",
    "rasterise",
    "squeeze_points",
    "centre_of",
    "overlaps",
    "POINT_TOLERANCE",
]

POINT_TOLERANCE: float = 0.05
"""Default tolerance radius (m) of a :class:`Point` goal."""


def _pair(name: str, value: Any) -> tuple[float, float]:
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise TypeError(f"{name} must be a pair (x, y), got {value!r:.80}")
    if len(value) != 2:
        raise ValueError(f"{name} must be a pair (x, y), got {value!r:.80}")
    return check_real(f"{name}[0]", value[0]), check_real(f"{name}[1]", value[1])


@dataclass(frozen=True)
class Rectangle:
    """Axis-aligned rectangle ``[low_x, high_x] x [low_y, high_y]`` (metres); ``low < high``."""

    low: tuple[float, float]
    high: tuple[float, float]

    def __post_init__(self) -> None:
        lo, hi = _pair("low", self.low), _pair("high", self.high)
        if not (lo[0] < hi[0] and lo[1] < hi[1]):
            raise ValueError(f"Rectangle needs low < high in both axes, got low={lo}, high={hi}")
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    @property
    def centre(self) -> np.ndarray:
        return 0.5 * (np.array(self.low) + np.array(self.high))

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounding box ``(low, high)``."""
        return np.array(self.low), np.array(self.high)

    def contains(self, P: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Bool (...,): ``P`` (..., 2) in the closed rectangle grown by ``tol``."""
        x, y = P[..., 0], P[..., 1]
        (x0, y0), (x1, y1) = self.low, self.high
        return (x >= x0 - tol) & (x <= x1 + tol) & (y >= y0 - tol) & (y <= y1 + tol)

    def distance(self, P: np.ndarray) -> np.ndarray:
        """Euclidean distance (...,) from ``P`` to the closed rectangle (0 inside)."""
        d = np.maximum(np.maximum(np.array(self.low) - P, P - np.array(self.high)), 0.0)
        return np.hypot(d[..., 0], d[..., 1])

    def nearest(self, P: np.ndarray) -> np.ndarray:
        """The point (..., 2) of the closed rectangle nearest to ``P``."""
        return np.clip(P, np.array(self.low), np.array(self.high))

    def segment_enters(self, A: np.ndarray, B: np.ndarray, tol: float) -> np.ndarray:
        """Bool (n,): segment ``A -> B`` meets the open rectangle shrunk by ``tol`` (slab test)."""
        lo, hi = np.array(self.low) + tol, np.array(self.high) - tol
        D = B - A
        t0 = np.zeros(A.shape[0])
        t1 = np.ones(A.shape[0])
        ok = np.ones(A.shape[0], dtype=bool)
        for k in range(2):
            d = D[:, k]
            moving = d != 0.0
            inside = (A[:, k] > lo[k]) & (A[:, k] < hi[k])
            ok &= moving | inside
            with np.errstate(divide="ignore", invalid="ignore"):
                a = (lo[k] - A[:, k]) / d
                b = (hi[k] - A[:, k]) / d
            t0 = np.where(moving, np.maximum(t0, np.minimum(a, b)), t0)
            t1 = np.where(moving, np.minimum(t1, np.maximum(a, b)), t1)
        return ok & (t0 < t1)

    def to_dict(self) -> dict[str, Any]:
        return {"type": "rectangle", "low": list(self.low), "high": list(self.high)}


@dataclass(frozen=True)
class Circle:
    """Closed disc of ``radius > 0`` around ``centre`` (metres)."""

    centre: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "centre", _pair("centre", self.centre))
        object.__setattr__(self, "radius", check_positive_float("radius", self.radius))

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        c = np.array(self.centre)
        return c - self.radius, c + self.radius

    def contains(self, P: np.ndarray, tol: float = 0.0) -> np.ndarray:
        dx, dy = P[..., 0] - self.centre[0], P[..., 1] - self.centre[1]
        return dx * dx + dy * dy <= (self.radius + tol) ** 2

    def distance(self, P: np.ndarray) -> np.ndarray:
        d = P - np.array(self.centre)
        return np.maximum(np.hypot(d[..., 0], d[..., 1]) - self.radius, 0.0)

    def nearest(self, P: np.ndarray) -> np.ndarray:
        """The point (..., 2) of the closed disc nearest to ``P``."""
        c = np.array(self.centre)
        d = P - c
        n = np.hypot(d[..., 0], d[..., 1])[..., None]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(n > self.radius, c + d * (self.radius / n), P)

    def segment_enters(self, A: np.ndarray, B: np.ndarray, tol: float) -> np.ndarray:
        """Bool (n,): segment ``A -> B`` meets the open disc of radius ``radius - tol``."""
        c = np.array(self.centre)
        D = B - A
        dd = np.einsum("ni,ni->n", D, D)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(dd > 0, np.einsum("ni,ni->n", c - A, D) / dd, 0.0)
        t = np.clip(t, 0.0, 1.0)
        closest = A + t[:, None] * D - c
        return np.einsum("ni,ni->n", closest, closest) < (self.radius - tol) ** 2

    def to_dict(self) -> dict[str, Any]:
        return {"type": "circle", "centre": list(self.centre), "radius": self.radius}


@dataclass(frozen=True)
class Point:
    """A goal point: reached within ``tolerance`` (m) of ``position`` (a closed disc)."""

    position: tuple[float, float]
    tolerance: float = POINT_TOLERANCE

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _pair("position", self.position))
        object.__setattr__(self, "tolerance", check_positive_float("tolerance", self.tolerance))

    @property
    def disc(self) -> Circle:
        return Circle(self.position, self.tolerance)

    @property
    def centre(self) -> tuple[float, float]:
        return self.position

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.disc.bounds

    def contains(self, P: np.ndarray, tol: float = 0.0) -> np.ndarray:
        return self.disc.contains(P, tol)

    def distance(self, P: np.ndarray) -> np.ndarray:
        return self.disc.distance(P)

    def nearest(self, P: np.ndarray) -> np.ndarray:
        return self.disc.nearest(P)

    def segment_enters(self, A: np.ndarray, B: np.ndarray, tol: float) -> np.ndarray:
        return self.disc.segment_enters(A, B, tol)

    def to_dict(self) -> dict[str, Any]:
        return {"type": "point", "position": list(self.position), "tolerance": self.tolerance}


Shape = Rectangle | Circle | Point
_TYPES: dict[str, type] = {"rectangle": Rectangle, "circle": Circle, "point": Point}


def shape_from_dict(data: Mapping[str, Any]) -> Shape:
    """Inverse of a shape's ``to_dict``."""
    if not isinstance(data, Mapping) or data.get("type") not in _TYPES:
        raise ValueError(f"a shape dict needs 'type' in {sorted(_TYPES)}, got {data!r:.80}")
    kwargs = {k: v for k, v in data.items() if k != "type"}
    return _TYPES[data["type"]](**kwargs)


def as_shape(name: str, value: Any, *, points: bool = False) -> Shape:
    """``value`` (a shape or its dict) as a shape; :class:`Point` only if ``points``."""
    if isinstance(value, Mapping):
        value = shape_from_dict(value)
    allowed = (Rectangle, Circle, Point) if points else (Rectangle, Circle)
    if not isinstance(value, allowed):
        kinds = " or ".join(t.__name__ for t in allowed)
        raise TypeError(f"{name} must be a {kinds}, got {value!r:.80}")
    return value


def centre_of(shape: Shape) -> np.ndarray:
    """A point of the shape: centre of a rectangle or disc, a goal point's position."""
    return np.asarray(shape.centre, dtype=float)


def overlaps(shape: Shape, low: np.ndarray, high: np.ndarray) -> bool:
    """Whether the shape meets the closed rectangle ``[low, high]`` (the point of the rectangle
    nearest to the shape's centre lies in the shape iff they meet, for discs and rectangles)."""
    return bool(shape.distance(np.clip(centre_of(shape), low, high)) <= 0.0)


# ------------------------------------------------------------------------- sets of shapes
def in_any(P: np.ndarray, shapes: Sequence[Shape], tol: float = 0.0) -> np.ndarray:
    """Bool (...,): ``P`` in at least one closed shape (grown by ``tol``)."""
    out = np.zeros(P.shape[:-1], dtype=bool)
    for s in shapes:
        out |= s.contains(P, tol)
    return out


def in_union_interior(
    P: np.ndarray, shapes: Sequence[Shape], low: np.ndarray, high: np.ndarray, tol: float
) -> np.ndarray:
    """Bool (...,): ``P`` (in the workspace ``[low, high]``) in the open union of ``shapes``
    and the outside of the workspace: every probe ``P + (+-tol, +-tol)`` is covered."""
    out = np.zeros(P.shape[:-1], dtype=bool)
    if not shapes:
        return out
    # only points near a shape can have all four probes covered
    cand = _inside(P, low, high) & in_any(P, shapes, 2.0 * tol)
    Pc = P[cand]
    hit = np.ones(Pc.shape[0], dtype=bool)
    for sx in (-tol, tol):
        for sy in (-tol, tol):
            Q = Pc + np.array([sx, sy])
            hit &= ~_inside(Q, low, high) | in_any(Q, shapes)
    out[cand] = hit
    return out


def _inside(P: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    x, y = P[..., 0], P[..., 1]
    return (x >= low[0]) & (x <= high[0]) & (y >= low[1]) & (y <= high[1])


def squeeze_points(
    P: np.ndarray, shapes: Sequence[Shape], low: np.ndarray, high: np.ndarray, tol: float
) -> np.ndarray:
    """Bool (...,): exactly two diagonally opposite probes covered (a zero-width squeeze)."""
    cov = []
    for sx, sy in ((-tol, -tol), (tol, tol), (tol, -tol), (-tol, tol)):
        Q = P + np.array([sx, sy])
        cov.append(~_inside(Q, low, high) | in_any(Q, shapes))
    ll, hh, hl, lh = cov
    return (ll & hh & ~hl & ~lh) | (hl & lh & ~ll & ~hh)


def segment_enters(A: np.ndarray, B: np.ndarray, shapes: Sequence[Shape], tol: float) -> np.ndarray:
    """Bool (n,): segment ``A[i] -> B[i]`` meets the open interior of some shape."""
    out = np.zeros(A.shape[0], dtype=bool)
    for s in shapes:
        lo, hi = s.bounds
        near = np.all((np.minimum(A, B) < hi) & (np.maximum(A, B) > lo), axis=1)
        if near.any():
            idx = np.flatnonzero(near)
            out[idx] |= s.segment_enters(A[idx], B[idx], tol)
    return out


def rasterise(
    shapes: Sequence[Shape], low: np.ndarray, high: np.ndarray, grid_shape: tuple[int, int],
    *, samples: int = 9,
) -> np.ndarray:
    """Bool ``(rows, cols)``: cells of a ``grid_shape`` grid over ``[low, high]`` that a shape
    covers at one of ``samples x samples`` interior points of the cell (centres of a regular
    sub-grid) or that holds a shape's centre (so a small goal marks its cell)."""
    rows, cols = grid_shape
    w = (high[0] - low[0]) / cols
    h = (high[1] - low[1]) / rows
    f = (np.arange(samples) + 0.5) / samples
    xs = low[0] + (np.arange(cols)[:, None] + f[None, :]).ravel() * w  # (cols * samples,)
    ys = low[1] + (np.arange(rows)[:, None] + f[None, :]).ravel() * h
    X, Y = np.meshgrid(xs, ys)
    hit = in_any(np.stack([X, Y], axis=-1), shapes)
    mask = hit.reshape(rows, samples, cols, samples).any(axis=(1, 3))
    for s in shapes:
        c = centre_of(s)
        if np.all(c >= low) and np.all(c <= high):
            col = min(int((c[0] - low[0]) / w), cols - 1)
            row = min(int((c[1] - low[1]) / h), rows - 1)
            mask[row, col] = True
    return mask
