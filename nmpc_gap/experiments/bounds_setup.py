"""What ``nmpc-gap reproduce bounds`` compares, and on which problems.

The settings (:class:`BoundsConfig`), the per-instance bounds (:data:`BOUNDS`) and the problems
(:class:`Problem`: the six benchmark functions and the TSP instance, each with its exact optimum
and an a-priori gap range ``B``). :mod:`nmpc_gap.experiments.bounds` runs the comparison and
:mod:`nmpc_gap.experiments.bounds_report` writes it up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nmpc_gap.certify import sample_size
from nmpc_gap.certify.spaces import Permutations
from nmpc_gap.experiments.functions import BENCHMARKS, BenchmarkFunction
from nmpc_gap.experiments.tours import TourLength, enumerate_tours, random_nodes

__all__ = [
    "BoundsConfig",
    "BoundSpec",
    "BOUNDS",
    "Problem",
    "benchmark_problems",
    "tsp_problem",
    "thm2_confidence",
    "nominal",
]


@dataclass(frozen=True)
class BoundsConfig:
    """Parameters of the side-by-side experiment."""

    n_percentile: int = 300
    """``N_p`` of every percentile solution."""
    n_verify: int = 300
    """``N_v``: fresh samples of Theorem 2, and the fresh part of the pooled EVT bounds."""
    subset: float = 0.1
    """Fraction ``chi`` of ``I_1`` in ``D`` (Theorem 2 rows)."""
    epsilon: float = 0.01
    """Theorem 2's assumed lower bound on ``p`` (paper: 0.01)."""
    evt_k: int = 10
    """Order statistics used by the EVT interval."""
    evt_confidence: float = 0.95
    """Asymptotic coverage of the EVT interval."""
    n_trials: int = 2000
    """Trials (independent percentile solutions) per problem."""
    trial_chunk: int = 1000
    """Trials per batched cost call."""
    fairness_samples: int = 300
    """Held-out samples per fairness estimate (Theorem 2 rows)."""
    fairness_confidence: float = 0.95
    """Level of the Clopper-Pearson lower bound ``p_lower``."""
    tsp_nodes: int = 10
    """Nodes of the TSP instance (``tsp.random_nodes(seed)``)."""
    n_problems: int = 200
    """``R``, gaps per repeated-problem certificate."""
    repeated_epsilon: float = 0.05
    """Theorem 3's ``epsilon`` (quantile level ``1 - epsilon``)."""
    repeated_confidence: float = 0.95
    """Confidence targeted by the Wilks rank and the mean bounds."""
    gap_pool: int = 20000
    """Percentile gaps per problem forming the reference gap law."""
    n_repeated_trials: int = 2000
    """Repeated-problem certificates per problem."""
    tightness_target: float = 3.0
    """A bound counts as tight when its median bound / true gap is below this."""
    evt_k_sweep: tuple[int, ...] = (3, 5, 10, 20, 40)
    """``k`` values of the EVT sensitivity table (pooled, same trials)."""

    @classmethod
    def quick(cls) -> BoundsConfig:
        """The test-suite version (seconds)."""
        return cls(n_trials=100, trial_chunk=100, gap_pool=2000, n_repeated_trials=200)


@dataclass(frozen=True)
class BoundSpec:
    """One per-instance bound of the comparison: Theorem 2 with a subset rule, or EVT."""

    key: str
    label: str
    kind: str  # "thm2" | "evt"
    rule: str | None = None
    tail: str | None = None
    pooled: bool = True


BOUNDS: tuple[BoundSpec, ...] = (
    BoundSpec("thm2_best", "Thm 2, best 10 % (paper)", "thm2", rule="best"),
    BoundSpec("thm2_random", "Thm 2, random 10 %", "thm2", rule="random"),
    BoundSpec("thm2_all", "Thm 2, D = I_1", "thm2", rule="all"),
    BoundSpec("evt_smooth", "EVT, alpha = dim/2, pooled", "evt", tail="smooth"),
    BoundSpec("evt_conservative", "EVT, alpha = dim, pooled", "evt", tail="conservative"),
    BoundSpec("evt_conservative_i1", "EVT, alpha = dim, I_1 only", "evt", tail="conservative",
              pooled=False),
)
"""The per-instance bounds compared."""


@dataclass(frozen=True, eq=False)
class Problem(BenchmarkFunction):
    """One row of the comparison: a benchmark with its exact optimum and a gap range."""

    gap_range: float
    """A-priori bound ``B`` on any gap (``sup J - J*``) for the mean-gap bounds."""
    note: str = ""


def _benchmark_gap_range(f: BenchmarkFunction) -> float:
    """Analytic ``sup J - J*`` over the function's box (crude but valid, for Hoeffding's B)."""
    a = np.maximum(np.abs(f.space.low), np.abs(f.space.high))
    name = f.name
    if name.startswith("rastrigin"):
        sup = float(np.sum(a * a + 20.0))  # x^2 + 10 - 10 cos <= x^2 + 20
    elif name.startswith("ackley"):
        sup = 20.0 + math.e  # -20 exp(.) <= 0, -exp(mean cos) < 0
    elif name == "beale":
        x, y = a
        sup = (1.5 + x + x * y) ** 2 + (2.25 + x + x * y**2) ** 2 + (2.625 + x + x * y**3) ** 2
    elif name == "levi13":
        x, y = a
        sup = 1.0 + 2.0 * (x + 1.0) ** 2 + 2.0 * (y + 1.0) ** 2
    elif name == "himmelblau":
        x, y = a
        sup = (x * x + y + 11.0) ** 2 + (x + y * y + 7.0) ** 2
    else:  # unknown function: a dense-sample estimate, inflated (not a proof)
        g = np.random.default_rng(0)
        sup = 1.5 * float(np.max(f.cost(f.space.sample(200_000, g))))
    return float(sup - f.minimum)


def benchmark_problems() -> list[Problem]:
    """The six benchmark functions of :data:`nmpc_gap.experiments.functions.BENCHMARKS`."""
    return [Problem(f.name, f.label, f.cost, f.space, f.minimum, f.minimizer,
                    _benchmark_gap_range(f)) for f in BENCHMARKS.values()]


def tsp_problem(seed: int, n_nodes: int = 10) -> Problem:
    """The TSP instance of :mod:`nmpc_gap.experiments.tsp` (same node set for ``seed``)."""
    cost = TourLength(random_nodes(seed, n_nodes))
    enum = enumerate_tours(cost)
    lengths = enum.lengths
    return Problem(
        "tsp", f"TSP-{n_nodes}", cost, Permutations(n_nodes, fixed_first=0),
        float(lengths.min()), tuple(int(i) for i in enum.optimum_tour),
        float(lengths.max() - lengths.min()),
        note=f"exact J* and B by enumerating {lengths.size:,} tours",
    )


def thm2_confidence(config: BoundsConfig) -> float:
    """Theorem 2's nominal confidence ``1 - (1 - epsilon)**N_v``."""
    return sample_size.confidence(config.n_verify, config.epsilon)


def nominal(spec: BoundSpec, config: BoundsConfig) -> float:
    """The coverage ``spec`` promises (EVT: asymptotically)."""
    return thm2_confidence(config) if spec.kind == "thm2" else config.evt_confidence
