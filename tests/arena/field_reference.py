"""Grid distance fields of many obstacle / goal masks, recorded number for number.

``tests/arena/data/field_reference.npz`` holds, for every mask pair of :func:`masks` and every
``(subdivisions, max_offset)`` of :data:`CONFIGS` that :func:`record` builds, a SHA-256 digest
of the field's ``values``, ``reachable`` and ``unreachable_value`` bytes, and the full arrays of
the first :data:`N_FULL` pairs, from the build *before* its compiled search walked fixed
offsets and its obstacle fill was compiled (issue 16). ``test_field_reference.py`` builds the
same fields with the current code (compiled and numpy / scipy) and compares them exactly.
Regenerate only when the field is meant to change::

    python tests/arena/field_reference.py
"""

from __future__ import annotations

import hashlib
import pathlib

import numpy as np

FIXTURE = pathlib.Path(__file__).parent / "data" / "field_reference.npz"
CONFIGS = ((8, 4), (4, 2), (6, 3), (8, 2))
"""``(subdivisions, max_offset)``; the default (8, 4) for every mask pair, the others for the
first :data:`N_ALL_CONFIGS`."""
N_ALL_CONFIGS = 12
N_FULL = 2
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


def digest(field) -> str:  # noqa: ANN001  (a DistanceField)
    """SHA-256 of ``values``, ``reachable`` and ``unreachable_value`` (their bytes)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(field.values, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(field.reachable, dtype=bool).tobytes())
    h.update(np.float64(field.unreachable_value).tobytes())
    return h.hexdigest()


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
            out[f"{name}/k{k}_r{r}/digest"] = np.array([digest(f) for f in fields])
            if shape == (5, 8) and (k, r) == CONFIGS[0]:
                out[f"{name}/k{k}_r{r}/values"] = np.array([f.values for f in fields[:N_FULL]])
                out[f"{name}/k{k}_r{r}/reachable"] = np.array(
                    [f.reachable for f in fields[:N_FULL]])
    return out


if __name__ == "__main__":
    FIXTURE.parent.mkdir(exist_ok=True)
    np.savez_compressed(FIXTURE, **record())
    print(f"wrote {FIXTURE}")
