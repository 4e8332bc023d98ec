"""What the shipped families share: a drawn scenario posed as the controller's step problem."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.certify._validation import check_positive_float, check_positive_int
from nmpc_gap.mpc.problem import StepProblem
from nmpc_gap.mpc.sampling import SamplingMPC

__all__ = ["ScenarioFamily"]


class ScenarioFamily:
    """Base of a frozen-dataclass family with ``horizon`` and ``infeasible_cost`` fields.

    A subclass gives ``name``, ``controller(n_samples, rng)`` and ``scenario(rng)`` (a start
    state and the step's ``params``); this class checks the fields named in
    :attr:`POSITIVE_INTS` and :attr:`POSITIVE_FLOATS` and gives the rest of the family contract
    of :mod:`nmpc_gap.mpc.family`: ``identity()`` (every field), ``configuration()`` and
    ``sample(rng)``.
    """

    horizon: int
    infeasible_cost: float
    POSITIVE_INTS: ClassVar[tuple[str, ...]] = ("horizon", "n_obstacles")
    """Fields checked to be positive ints, then :attr:`POSITIVE_FLOATS` positive floats."""
    POSITIVE_FLOATS: ClassVar[tuple[str, ...]] = ("infeasible_cost",)

    def __post_init__(self) -> None:
        for key in self.POSITIVE_INTS:
            check_positive_int(key, getattr(self, key))
        for key in self.POSITIVE_FLOATS:
            check_positive_float(key, getattr(self, key))

    def controller(self, n_samples: int = 300, rng: Any = None) -> SamplingMPC:
        raise NotImplementedError

    def scenario(self, rng: np.random.Generator) -> tuple[np.ndarray, dict[str, Any]]:
        raise NotImplementedError

    def identity(self) -> dict[str, Any]:
        return asdict(self)  # type: ignore[call-overload]

    def configuration(self) -> dict[str, Any]:
        return {"horizon": self.horizon, "infeasible_cost": self.infeasible_cost}

    def sample(self, rng: np.random.Generator) -> StepProblem:
        x0, params = self.scenario(rng)
        return self.controller().problem(x0, params=params)
