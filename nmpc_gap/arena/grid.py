"""The workspace ``W`` and the cell grid over it (paper Section IV-C), and its edge conventions.

The workspace is ``W = [-1.6, 1.6] x [-1.2, 1.2]`` (metres) overlaid with a grid of
``rows x cols = 5 x 8`` cells of ``0.4 m x 0.48 m``. Cells are addressed ``(row, col)``: row 0 is
the bottom strip (``y`` from -1.2), col 0 the left strip (``x`` from -1.6); every per-cell array is
indexed ``[row, col]``, i.e. ``[y, x]`` like an image with the origin at the bottom-left.

Edge conventions (all points are ``(x, y)`` in metres):

* **Obstacles are open.** A point is in an obstacle iff it lies in the interior of the union of
  the (closed) obstacle cells and the outside of ``W``, and in ``W``: inside an obstacle cell, on
  an edge / corner shared only by obstacle cells, or on an obstacle edge that lies on ``W``'s
  boundary (a zero-width strip between an obstacle and the outside is no passage, as in
  ``S``). Points on an obstacle's edge towards a free or goal cell are free, so a robot can
  drive *along* an obstacle edge. Points within :data:`EDGE_TOLERANCE` (1e-9 m) of a cell line
  count as on it.
* **Goals are closed.** A point is in a goal iff it lies in a closed goal cell (up to the same
  tolerance); the shortest-path cost ``S`` is 0 there.
* **The workspace is closed:** ``low <= p <= high``.
* :func:`cell_index` uses half-open cells ``[x0, x1) x [y0, y1)`` (the top row and right column
  also own the workspace's top and right edges) and clips points outside ``W`` to the nearest
  cell.

The functions here take the grid's shape and cell masks (and, for a general scene's own
workspace, its corners; the default is ``W`` with the same arithmetic);
:class:`~nmpc_gap.arena.scene.Scene` wraps them as methods.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "WORKSPACE_LOW",
    "WORKSPACE_HIGH",
    "WORKSPACE_DIAGONAL",
    "GRID_SHAPE",
    "EDGE_TOLERANCE",
    "cell_size",
    "check_points",
    "check_grid_shape",
    "check_cells",
    "check_cell",
    "padded_masks",
    "probe_indices",
    "cell_index",
    "cell_bounds",
    "in_workspace",
]

WORKSPACE_LOW = np.array([-1.6, -1.2])
"""Lower-left corner of the workspace ``W``."""
WORKSPACE_LOW.setflags(write=False)

WORKSPACE_HIGH = np.array([1.6, 1.2])
"""Upper-right corner of the workspace ``W``."""
WORKSPACE_HIGH.setflags(write=False)

WORKSPACE_DIAGONAL: float = float(np.hypot(*(WORKSPACE_HIGH - WORKSPACE_LOW)))
"""Length of ``W``'s diagonal (4 m): no two points of ``W`` are farther apart."""

GRID_SHAPE: tuple[int, int] = (5, 8)
"""``(rows, cols)`` of the paper's 8 x 5 grid."""

EDGE_TOLERANCE: float = 1e-9
"""Points closer than this (metres) to a cell line are treated as lying on it."""


def cell_size(
    grid_shape: tuple[int, int] = GRID_SHAPE,
    low: np.ndarray = WORKSPACE_LOW,
    high: np.ndarray = WORKSPACE_HIGH,
) -> tuple[float, float]:
    """``(width, height)`` of one cell of a ``grid_shape`` grid over the workspace ``[low, high]``
    (default ``W``: 0.4, 0.48)."""
    rows, cols = grid_shape
    w, h = np.asarray(high) - np.asarray(low)
    return float(w / cols), float(h / rows)


# --------------------------------------------------------------------------- validation
def _is_int(v: Any) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def check_points(name: str, points: Any) -> np.ndarray:
    """``points`` as a float array of shape ``(..., 2)``, else a ValueError naming ``name``."""
    arr = np.asarray(points, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 2:
        raise ValueError(f"{name} must have shape (..., 2) (points (x, y)), got shape {arr.shape}")
    return arr


def check_grid_shape(value: Any) -> tuple[int, int]:
    """``value`` as a pair of positive ints ``(rows, cols)``."""
    if not isinstance(value, Sequence | np.ndarray) or len(value) != 2:
        raise ValueError(f"grid_shape must be a pair (rows, cols), got {value!r}")
    if not all(_is_int(v) for v in value):
        raise TypeError(f"grid_shape must be a pair of integers (rows, cols), got {value!r}")
    rows, cols = int(value[0]), int(value[1])
    if rows < 1 or cols < 1:
        raise ValueError(f"grid_shape must have rows >= 1 and cols >= 1, got {value!r}")
    return rows, cols


def check_cells(name: str, value: Any, shape: tuple[int, int]) -> tuple[tuple[int, int], ...]:
    """``value`` as sorted, distinct ``(row, col)`` cells of a ``shape`` grid."""
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise TypeError(f"{name} must be a sequence of (row, col) cells, got {value!r:.80}")
    rows, cols = shape
    out = []
    for k, cell in enumerate(value):
        if type(cell) is tuple and len(cell) == 2 and type(cell[0]) is int and type(
                cell[1]) is int and 0 <= cell[0] < rows and 0 <= cell[1] < cols:
            out.append(cell)  # the common case, without the checks below
            continue
        if (
            isinstance(cell, str | bytes)
            or not isinstance(cell, Sequence | np.ndarray)
            or len(cell) != 2
            or not all(_is_int(v) for v in cell)
        ):
            raise TypeError(f"{name}[{k}] must be a pair of integers (row, col), got {cell!r}")
        r, c = int(cell[0]), int(cell[1])
        if not (0 <= r < rows and 0 <= c < cols):
            raise ValueError(
                f"{name}[{k}] = ({r}, {c}) is outside the {rows} x {cols} grid "
                f"(rows 0..{rows - 1}, cols 0..{cols - 1})"
            )
        out.append((r, c))
    seen: set[tuple[int, int]] = set()
    for cell in out:
        if cell in seen:
            raise ValueError(f"{name} contains the cell {cell} more than once")
        seen.add(cell)
    return tuple(sorted(out))


def check_cell(row: Any, col: Any, shape: tuple[int, int]) -> tuple[int, int]:
    """``(row, col)`` as ints inside a ``shape`` grid."""
    rows, cols = shape
    if not (_is_int(row) and _is_int(col)):
        raise TypeError(f"row and col must be integers, got row={row!r}, col={col!r}")
    if not 0 <= row < rows:
        raise ValueError(f"row must be in [0, {rows - 1}], got {row}")
    if not 0 <= col < cols:
        raise ValueError(f"col must be in [0, {cols - 1}], got {col}")
    return int(row), int(col)


# --------------------------------------------------------------------------- geometry
def padded_masks(
    obstacle_mask: np.ndarray, goal_mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The ``(rows, cols)`` masks with a one-cell border: ``(rows + 2, cols + 2)`` bool each,
    read-only.

    The border makes probe indices -1 and ``rows`` / ``cols`` valid. For obstacles the border is
    blocked (outside ``W``), so an obstacle edge lying on ``W``'s boundary is inside the blocked
    set: a zero-width strip between obstacle and outside is no path. For goals it is empty.
    """
    rows, cols = obstacle_mask.shape
    pad_obs = np.ones((rows + 2, cols + 2), dtype=bool)
    pad_obs[1:-1, 1:-1] = obstacle_mask
    pad_goal = np.zeros_like(pad_obs)
    pad_goal[1:-1, 1:-1] = goal_mask
    for m in (pad_obs, pad_goal):  # read-only: per-array caches (probe tables) stay valid
        m.setflags(write=False)
    return pad_obs, pad_goal


def probe_indices(P: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, ...]:
    """Padded ``(r_lo, r_hi, c_lo, c_hi)`` of the cells around ``P +- EDGE_TOLERANCE`` per axis.

    A point is in the open obstacle set iff all four probed cells of :func:`padded_masks`' obstacle
    mask are blocked, and in a closed goal iff any of the four is a goal.
    """
    rows, cols = shape
    w, h, tx, ty = _probe_scales(shape)
    ux = (P[..., 0] - _LOW_X) / w
    uy = (P[..., 1] - _LOW_Y) / h
    # clip to [-1, n] (the padding) before the int cast; NaN / far-away points land outside
    # (np.minimum / np.maximum: np.clip's wrapper costs more than the work on a few points)
    c_lo = np.minimum(np.maximum(np.floor(ux - tx), -1), cols).astype(np.intp) + 1
    c_hi = np.minimum(np.maximum(np.floor(ux + tx), -1), cols).astype(np.intp) + 1
    r_lo = np.minimum(np.maximum(np.floor(uy - ty), -1), rows).astype(np.intp) + 1
    r_hi = np.minimum(np.maximum(np.floor(uy + ty), -1), rows).astype(np.intp) + 1
    return r_lo, r_hi, c_lo, c_hi


_LOW_X, _LOW_Y = WORKSPACE_LOW.tolist()
_PROBE: dict[tuple[int, int], tuple[float, float, float, float]] = {}


def _probe_scales(shape: tuple[int, int]) -> tuple[float, float, float, float]:
    """``(w, h, EDGE_TOLERANCE / w, EDGE_TOLERANCE / h)`` of :func:`cell_size` over ``W``."""
    hit = _PROBE.get(shape)
    if hit is None:
        w, h = cell_size(shape)
        hit = _PROBE[shape] = (w, h, EDGE_TOLERANCE / w, EDGE_TOLERANCE / h)
    return hit


_ROLLED: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _rolled(pad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``pad`` flattened and rolled: ``[r * (cols + 2) + c]`` is ``pad[r + 1, c + 1]`` for ``r``
    in ``[-1, rows]`` and ``c`` in ``[-1, cols]`` (negative indices wrap); and the same with the
    border cleared. Cached per array."""
    hit = _ROLLED.get(id(pad))
    if hit is not None and hit[0] is pad:
        return hit[1], hit[2]
    if len(_ROLLED) > 512:
        _ROLLED.clear()
    inner = np.zeros_like(pad)
    inner[1:-1, 1:-1] = pad[1:-1, 1:-1]
    shift = -(pad.shape[1] + 1)
    hit = (pad, np.roll(pad.reshape(-1), shift), np.roll(inner.reshape(-1), shift))
    _ROLLED[id(pad)] = hit
    return hit[1], hit[2]


def probe_obstacle(pad: np.ndarray, x: np.ndarray, y: np.ndarray, shape: tuple[int, int],
                   *, outside: bool) -> np.ndarray:
    """Bool (``x.shape``) of the points ``(x, y)`` on a ``shape`` grid over ``W`` with the padded
    obstacle mask ``pad`` (:func:`padded_masks`; its border is blocked): all four cells
    :func:`probe_indices` probes are blocked and the point is in ``W`` (``outside=False``: the
    open obstacle set of :meth:`~nmpc_gap.arena.scene.Scene.in_obstacle`), or all four are
    blocked or the point is outside ``W`` (``outside=True``: where the barrier is -5).

    The arithmetic of :func:`probe_indices` (the same floor, clip and cast of the same numbers)
    and :func:`in_workspace`. When no point lies within the tolerance of a cell line the four
    probed cells are one cell, and a point is outside ``W`` exactly when that cell is in the
    border (``u = (x - x_0) / w`` is below 0 or above ``cols`` by more than the tolerance, or
    within it of a line); then one look-up per point answers both (the border blocked for
    ``outside``, cleared for the obstacle set).
    """
    rows, cols = shape
    w, h, tx, ty = _probe_scales(shape)
    ux = np.subtract(x, _LOW_X)
    ux /= w
    uy = np.subtract(y, _LOW_Y)
    uy /= h
    c_lo = ux - tx
    np.floor(c_lo, out=c_lo)
    ux += tx
    c_hi = np.floor(ux, out=ux)
    r_lo = uy - ty
    np.floor(r_lo, out=r_lo)
    uy += ty
    r_hi = np.floor(uy, out=uy)
    # (NaN differs from itself: such points take the four-cell branch)
    one = not (np.count_nonzero(c_lo != c_hi) or np.count_nonzero(r_lo != r_hi))
    for a, n in ((c_lo, cols), (r_lo, rows)) if one else (
            (c_lo, cols), (c_hi, cols), (r_lo, rows), (r_hi, rows)):
        np.maximum(a, -1.0, out=a)  # clip to [-1, n] (the padding)
        np.minimum(a, n, out=a)
    blocked, inner = _rolled(pad)
    stride = cols + 2
    r_lo *= stride
    if one:
        r_lo += c_lo
        return (blocked if outside else inner)[r_lo.astype(np.intp)]
    r_hi *= stride
    out = blocked[(r_lo + c_lo).astype(np.intp)]
    out &= blocked[(r_lo + c_hi).astype(np.intp)]
    out &= blocked[(r_hi + c_lo).astype(np.intp)]
    out &= blocked[(r_hi + c_hi).astype(np.intp)]
    inside = inside_xy(x, y)
    if outside:
        out |= ~inside
    else:
        out &= inside
    return out


def inside_xy(x: np.ndarray, y: np.ndarray, low: np.ndarray = WORKSPACE_LOW,
              high: np.ndarray = WORKSPACE_HIGH) -> np.ndarray:
    """Bool (``x.shape``): :func:`in_workspace` of the points ``(x, y)`` (the same comparisons)."""
    lx, ly = low.tolist()
    hx, hy = high.tolist()
    m = np.greater_equal(x, lx)
    m &= x <= hx
    m &= y >= ly
    m &= y <= hy
    return m


def cell_index(
    P: np.ndarray,
    shape: tuple[int, int],
    low: np.ndarray = WORKSPACE_LOW,
    high: np.ndarray = WORKSPACE_HIGH,
) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, cols)`` int arrays of the half-open cells containing ``P`` (..., 2), clipped
    (grid over the workspace ``[low, high]``, default ``W``)."""
    rows, cols = shape
    w, h = cell_size(shape, low, high)
    col = np.clip(np.floor((P[..., 0] - low[0]) / w), 0, cols - 1)
    row = np.clip(np.floor((P[..., 1] - low[1]) / h), 0, rows - 1)
    return np.asarray(row, dtype=np.intp), np.asarray(col, dtype=np.intp)


def cell_bounds(
    row: int,
    col: int,
    shape: tuple[int, int],
    w_low: np.ndarray = WORKSPACE_LOW,
    w_high: np.ndarray = WORKSPACE_HIGH,
) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` corners (each shape (2,)) of cell ``(row, col)`` of a ``shape`` grid over
    the workspace ``[w_low, w_high]`` (default ``W``).

    The last row / column end exactly on the workspace's upper edges.
    """
    rows, cols = shape
    w, h = cell_size(shape, w_low, w_high)
    low = w_low + np.array([col * w, row * h])
    high = np.array([low[0] + w, low[1] + h])
    if col == cols - 1:
        high[0] = w_high[0]
    if row == rows - 1:
        high[1] = w_high[1]
    return low, high


def in_workspace(
    P: np.ndarray, low: np.ndarray = WORKSPACE_LOW, high: np.ndarray = WORKSPACE_HIGH
) -> np.ndarray:
    """Bool (...,): points ``P`` (..., 2) inside the closed workspace ``[low, high]`` (``W``)."""
    if (P.ndim >= 2 and P.dtype == np.float64 and type(low) is np.ndarray
            and type(high) is np.ndarray and low.dtype == np.float64
            and high.dtype == np.float64 and low.shape == (2,) and high.shape == (2,)):
        return inside_xy(P[..., 0], P[..., 1], low, high)  # the same comparisons
    return np.all((P >= low) & (P <= high), axis=-1)
