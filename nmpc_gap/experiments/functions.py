"""Benchmark cost functions of the paper's Table (benchmark data), vectorised, with their domains.

The names (Rastrigin, Ackley, Beale, Lévi N.13, Himmelblau) and domains follow the table of
"Test functions for optimization" (Wikipedia), which is where the paper's names come from; in
particular Ackley is searched on [-5, 5]^2, not the [-32.768, 32.768]^2 of other collections (on
the wide domain the landscape is a near-flat plateau at ~20 and the best-10 % variance bound holds
in only ~30 % of trials, against ~100 % reported by the paper).

Each :class:`BenchmarkFunction` carries its standard search domain (a :class:`Box`) and its known
global minimum, so the true optimality gap of any decision is ``f(x) - minimum``. Domains:

========== ======= ===================== ===================================
name       dim     domain                global minimum
========== ======= ===================== ===================================
rastrigin2 2       [-5.12, 5.12]^2       0 at (0, 0)
rastrigin10 10     [-5.12, 5.12]^10      0 at 0
ackley     2       [-5, 5]^2             0 at (0, 0)
beale      2       [-4.5, 4.5]^2         0 at (3, 0.5)
levi13     2       [-10, 10]^2           0 at (1, 1)
himmelblau 2       [-5, 5]^2             0 at (3, 2) and three more points
========== ======= ===================== ===================================
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nmpc_gap.certify.spaces import Box, Space

__all__ = [
    "BenchmarkFunction",
    "rastrigin",
    "ackley",
    "beale",
    "levi13",
    "himmelblau",
    "BENCHMARKS",
    "get_benchmark",
]

TWO_PI = 2.0 * np.pi


def rastrigin(X: np.ndarray) -> np.ndarray:
    """``10 d + sum(x_i^2 - 10 cos(2 pi x_i))`` (eq. rastigrin_example for d = 2)."""
    X = np.asarray(X, dtype=float)
    return 10.0 * X.shape[1] + np.sum(X * X - 10.0 * np.cos(TWO_PI * X), axis=1)


def ackley(X: np.ndarray) -> np.ndarray:
    """Ackley: ``-20 exp(-0.2 sqrt(mean x^2)) - exp(mean cos 2 pi x) + 20 + e``."""
    X = np.asarray(X, dtype=float)
    r = np.sqrt(np.mean(X * X, axis=1))
    c = np.mean(np.cos(TWO_PI * X), axis=1)
    return -20.0 * np.exp(-0.2 * r) - np.exp(c) + 20.0 + np.e


def beale(X: np.ndarray) -> np.ndarray:
    """Beale: ``(1.5 - x + xy)^2 + (2.25 - x + xy^2)^2 + (2.625 - x + xy^3)^2``."""
    x, y = np.asarray(X, dtype=float).T
    return (1.5 - x + x * y) ** 2 + (2.25 - x + x * y**2) ** 2 + (2.625 - x + x * y**3) ** 2


def levi13(X: np.ndarray) -> np.ndarray:
    """Lévi N.13: ``sin^2(3 pi x) + (x-1)^2 (1 + sin^2(3 pi y)) + (y-1)^2 (1 + sin^2(2 pi y))``."""
    x, y = np.asarray(X, dtype=float).T
    return (
        np.sin(3 * np.pi * x) ** 2
        + (x - 1) ** 2 * (1 + np.sin(3 * np.pi * y) ** 2)
        + (y - 1) ** 2 * (1 + np.sin(2 * np.pi * y) ** 2)
    )


def himmelblau(X: np.ndarray) -> np.ndarray:
    """Himmelblau: ``(x^2 + y - 11)^2 + (x + y^2 - 7)^2``."""
    x, y = np.asarray(X, dtype=float).T
    return (x * x + y - 11) ** 2 + (x + y * y - 7) ** 2


@dataclass(frozen=True, eq=False)
class BenchmarkFunction:
    """A vectorised benchmark cost with its domain and known global minimum."""

    name: str
    label: str
    cost: Callable[[np.ndarray], np.ndarray]
    space: Space
    """The search domain (a :class:`Box` for the functions of :data:`BENCHMARKS`)."""
    minimum: float
    minimizer: tuple[float, ...]

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return self.cost(X)

    @property
    def dim(self) -> int:
        return self.space.dim

    def gap(self, X: np.ndarray) -> np.ndarray:
        """True optimality gap ``f(x) - f*``."""
        return self.cost(X) - self.minimum


def _box(half: float, dim: int = 2) -> Box:
    return Box([-half] * dim, [half] * dim)


BENCHMARKS: dict[str, BenchmarkFunction] = {
    f.name: f
    for f in (
        BenchmarkFunction("rastrigin2", "R-2", rastrigin, _box(5.12), 0.0, (0.0, 0.0)),
        BenchmarkFunction("rastrigin10", "R-10", rastrigin, _box(5.12, 10), 0.0, (0.0,) * 10),
        BenchmarkFunction("ackley", "Ack", ackley, _box(5.0), 0.0, (0.0, 0.0)),
        BenchmarkFunction("beale", "Ble", beale, _box(4.5), 0.0, (3.0, 0.5)),
        BenchmarkFunction("levi13", "Levi", levi13, _box(10.0), 0.0, (1.0, 1.0)),
        BenchmarkFunction("himmelblau", "Himm", himmelblau, _box(5.0), 0.0, (3.0, 2.0)),
    )
}


def get_benchmark(name: str) -> BenchmarkFunction:
    """Look up a benchmark by name (``rastrigin2``, ``rastrigin10``, ``ackley``, ``beale``,
    ``levi13``, ``himmelblau``)."""
    try:
        return BENCHMARKS[name]
    except KeyError:
        raise ValueError(f"name must be one of {sorted(BENCHMARKS)}, got {name!r}") from None
