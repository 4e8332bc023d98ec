"""Grid distance fields of many obstacle / goal masks, recorded as values.

``tests/arena/data/field_reference.npz`` holds, for every mask pair of :func:`masks` and every
``(subdivisions, max_offset)`` of :data:`CONFIGS` that :func:`record` builds, the field's
``reachable`` mask and ``unreachable_value`` and a *sketch* of its ``values``: ``SKETCHES`` dot
products with fixed integer weights (:func:`weights`; exact in any arithmetic) and their scales
``sum |w_i v_i|``, so that a change of any node beyond the tolerance changes a dot product by
more than the rounding allows (the full values of every field would be ~5 MB); plus the full
arrays of the first :data:`N_FULL` pairs. The fields are those of the build *before* its compiled
search walked fixed offsets and its obstacle fill was compiled (issue 16): first recorded as
SHA-256 digests, re-recorded (``python tests/arena/field_reference.py``) by code that reproduced
every digest. ``test_field_reference.py`` builds the same fields with the current code (compiled
and numpy / scipy) and compares them within a stated tolerance.
"""

from __future__ import annotations

import pathlib

import numpy as np

FIXTURE = pathlib.Path(__file__).parent / "data" / "field_reference.npz"
CONFIGS = ((8, 4), (4, 2), (6, 3), (8, 2))
"""``(subdivisions, max_offset)``; the default (8, 4) for every mask pair, the others for the
first :data:`N_ALL_CONFIGS`."""
N_ALL_CONFIGS = 12
N_FULL = 2
SKETCHES = 8
SHAPES = ((5, 8), (4, 6), (7, 9))

# (grid shape, obstacle cells, goal cells, how many)
_SPECS = (((5, 8), 8, 3, 120), ((5, 8), 20, 1, 40), ((5, 8), 0, 1, 10), ((5, 8), 28, 4, 30),
          ((5, 8), 36, 1, 10), ((5, 8), 38, 2, 5), ((4, 6), 6, 2, 10), ((7, 9), 15, 3, 10))


def masks() -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]:
    """Per grid shape, ``(obstacle_masks, goal_masks)`` of shape ``(n, rows, cols)``: random
    cells (obstacles and goals distinct, no connectivity rule, so some goals are unreachable),
    the paper's grid first with obstacles touching at corners (squeeze corners)."""
    rng = np.random.default_rng(20261215)
    out: dict[tuple[int, int], tuple[list[np.ndarray], list[np.ndarray]]] = {
        s: ([], []) for s in SHAPES}
    squeeze, goal = np.zeros((5, 8), dtype=bool), np.zeros((5, 8), dtype=bool)
    squeeze[[1, 2, 3, 2, 0], [1, 2, 3, 4, 5]] = True
    goal[4, 7] = True
    out[(5, 8)][0].append(squeeze)
    out[(5, 8)][1].append(goal)
    for (rows, cols), n_obstacles, n_goals, n in _SPECS:
        for _ in range(n):
            cells = rng.permutation(rows * cols)
            obstacle = np.zeros(rows * cols, dtype=bool)
            obstacle[cells[:n_obstacles]] = True
            goal = np.zeros(rows * cols, dtype=bool)
            goal[cells[n_obstacles:n_obstacles + n_goals]] = True
            out[(rows, cols)][0].append(obstacle.reshape(rows, cols))
            out[(rows, cols)][1].append(goal.reshape(rows, cols))
    return {s: (np.array(o), np.array(g)) for s, (o, g) in out.items()}


def weights(n: int) -> np.ndarray:
    """``(SKETCHES, n)`` integer weights, magnitude 1..1000 and random signs (exact floats)."""
    g = np.random.default_rng(n)
    return (g.integers(1, 1001, (SKETCHES, n)) * g.choice([-1, 1], (SKETCHES, n))).astype(float)


def sketch(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(W @ v, |W| @ |v|)`` of a field's values ``v`` (flattened) with :func:`weights`."""
    v = np.ascontiguousarray(values, dtype=np.float64).ravel()
    w = weights(v.size)
    return w @ v, np.abs(w) @ np.abs(v)


def record(compiled: bool | None = None) -> dict[str, np.ndarray]:
    """The fixture's arrays, built with ``DistanceField._build(..., compiled=compiled)``."""
    from nmpc_gap.arena.distance_field import DistanceField

    out: dict[str, np.ndarray] = {}
    for shape, (obstacles, goals) in masks().items():
        name = f"{shape[0]}x{shape[1]}"
        out[f"{name}/obstacles"], out[f"{name}/goals"] = obstacles, goals
        for k, r in CONFIGS:
            n = obstacles.shape[0] if (k, r) == CONFIGS[0] else min(N_ALL_CONFIGS,
                                                                      obstacles.shape[0])
            fields = [DistanceField._build(obstacles[i], goals[i], subdivisions=k, max_offset=r,
                                           compiled=compiled) for i in range(n)]
            sketches = [sketch(f.values) for f in fields]
            out[f"{name}/k{k}_r{r}/sketch"] = np.array([a for a, _ in sketches])
            out[f"{name}/k{k}_r{r}/scale"] = np.array([b for _, b in sketches])
            out[f"{name}/k{k}_r{r}/reachable"] = np.array([f.reachable for f in fields])
            out[f"{name}/k{k}_r{r}/unreachable"] = np.array(
                [float(f.unreachable_value) for f in fields])
            if shape == (5, 8) and (k, r) == CONFIGS[0]:
                out[f"{name}/k{k}_r{r}/values"] = np.array([f.values for f in fields[:N_FULL]])
    return out


if __name__ == "__main__":
    FIXTURE.parent.mkdir(exist_ok=True)
    np.savez_compressed(FIXTURE, **record())
    print(f"wrote {FIXTURE}")
