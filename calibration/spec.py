"""The run spec of a calibration or validation run (paper Theorem 3, Sec. IV-C).

A :class:`RunSpec` is everything a worker needs to compute environment ``i``: the problem
family (:class:`~nmpc_gap.calibration.family.FamilySpec`; the arena is one), the ``N_p``
values, the reference (:mod:`~nmpc_gap.calibration.references`) and the dense-check settings.
It is frozen and picklable, and :meth:`RunSpec.key` is what a checkpoint header records.
Seeding is :mod:`~nmpc_gap.calibration.streams`: results depend on ``(seed, i)`` only, and
the ``N_p = 300`` gaps of a run with ``n_samples=[200, 300, 500]`` equal those of a run with
``n_samples=300``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from nmpc_gap._version import __version__
from nmpc_gap.calibration.arena_family import STATES, ArenaFamily, ClosedLoopSettings
from nmpc_gap.calibration.family import FamilySpec
from nmpc_gap.calibration.streams import (
    DENSE_STREAM,
    EPISODE_STREAM,
    PERCENTILE_STREAM,
    REFERENCE_STREAM,
    SCENE_STREAM,
    STEP_STREAM,
    VALIDATION_KEY,
    EnvironmentStreams,
)
from nmpc_gap.certify._validation import check_positive_int

__all__ = [
    "STATES",
    "VALIDATION_KEY",
    "SCENE_STREAM",
    "REFERENCE_STREAM",
    "EPISODE_STREAM",
    "PERCENTILE_STREAM",
    "DENSE_STREAM",
    "STEP_STREAM",
    "ClosedLoopSettings",
    "DenseCheckSettings",
    "RunSpec",
    "as_reference",
    "make_spec",
]


@dataclass(frozen=True)
class DenseCheckSettings:
    """Reference-quality check: a dense uniform search on a subsample of environments."""

    fraction: float = 0.1
    """Share of environments checked (evenly spaced indices, see :meth:`checks`; 0 = none,
    1 = all)."""

    n_points: int = 200_000
    """Uniform waypoints per checked environment."""

    def __post_init__(self) -> None:
        f = self.fraction
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0.0 <= f <= 1.0:
            raise ValueError(f"dense check fraction must be in [0, 1], got {f!r}")
        check_positive_int("n_points", self.n_points)

    @classmethod
    def coerce(cls, value: float | DenseCheckSettings, *,
               n_points: int = 200_000) -> DenseCheckSettings:
        """``value`` itself, or the settings checking the share ``value`` with ``n_points``."""
        return value if isinstance(value, cls) else cls(fraction=value, n_points=n_points)

    @classmethod
    def for_certificate(cls, value: float | DenseCheckSettings,
                        reference: Mapping[str, Any]) -> DenseCheckSettings:
        """:meth:`coerce` with the ``n_points`` a certificate's ``reference`` figures record."""
        return cls.coerce(value, n_points=int(reference.get("dense_check", {})
                                              .get("n_points", 200_000)))

    def checks(self, index: int) -> bool:
        """Whether environment ``index`` is checked: evenly spaced, ``floor(R * fraction)`` of
        the first R (``fraction = 0.1``: indices 9, 19, 29, ...), independent of R."""
        f = self.fraction
        return math.floor((index + 1) * f + 1e-9) > math.floor(index * f + 1e-9)


@dataclass(frozen=True)
class RunSpec:
    """Everything a worker needs to compute environment ``i`` (picklable)."""

    n_environments: int
    n_samples: tuple[int, ...]
    seed: int
    family: FamilySpec
    reference: Any
    """The reference: an object with ``optimum(problem, rng)`` (and ``to_dict()``)."""
    dense: DenseCheckSettings
    kind: str = "calibration"

    def __post_init__(self) -> None:
        if self.kind not in ("calibration", "validation"):
            raise ValueError(f"kind must be 'calibration' or 'validation', got {self.kind!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or \
                not 0 <= self.seed < 2**63:  # stored as int64 (gaps.npz, checkpoint)
            raise ValueError(f"seed must be an integer in [0, 2**63), got {self.seed!r:.40}")
        check_positive_int("n_environments", self.n_environments)
        if self.n_environments >= VALIDATION_KEY:
            raise ValueError(f"n_environments must be < 2**31, got {self.n_environments}")
        if not isinstance(self.family, FamilySpec):
            raise TypeError(f"family must be a FamilySpec, got {type(self.family).__name__}")
        if not callable(getattr(self.reference, "optimum", None)):
            raise TypeError(f"reference must have a method optimum(problem, rng), got "
                            f"{type(self.reference).__name__}")

    @property
    def root_key(self) -> tuple[int, ...]:
        """Spawn-key prefix of the run: ``()`` for calibration, ``(2**31,)`` for validation."""
        return (VALIDATION_KEY,) if self.kind == "validation" else ()

    @property
    def states(self) -> str:
        """Where the family poses its problems (the certificate's ``states``)."""
        return self.family.states

    def streams(self, index: int) -> EnvironmentStreams:
        """The seed streams of environment ``index``."""
        return EnvironmentStreams(self.seed, self.root_key, int(index))

    def seed_sequence(self, index: int, *stream: int) -> np.random.SeedSequence:
        """``SeedSequence(seed, spawn_key=(root..., index, *stream))``."""
        return self.streams(index).seed_sequence(*stream)

    def generator(self, index: int, *stream: int) -> np.random.Generator:
        """A generator on :meth:`seed_sequence` ``(index, *stream)``."""
        return self.streams(index).generator(*stream)

    def controller_configuration(self, n_samples: int) -> dict[str, Any]:
        """What the certificate for ``N_p`` records as its ``config``."""
        return self.family.certificate_config(n_samples)

    def reference_settings(self) -> dict[str, Any]:
        """The reference's settings, as the certificate records them."""
        fn = getattr(self.reference, "to_dict", None)
        return dict(fn()) if callable(fn) else {}

    def key(self) -> dict[str, Any]:
        """The run's configuration, as the checkpoint header records it."""
        return {
            "kind": self.kind,
            "n_environments": self.n_environments,
            "n_samples": list(self.n_samples),
            "seed": self.seed,
            "family": self.family.key(),
            "reference": self.reference_settings(),
            "reference_method": reference_method(self.reference),
            "dense_check": asdict(self.dense),
            "package_version": __version__,
        }


def reference_method(reference: Any) -> str:
    """How ``reference`` searches (its ``method`` string, else its type's name)."""
    method = getattr(reference, "method", None)
    return method if isinstance(method, str) else type(reference).__name__


def _n_samples_tuple(n_samples: int | Sequence[int]) -> tuple[int, ...]:
    if isinstance(n_samples, (int, np.integer)) and not isinstance(n_samples, bool):
        vals: tuple[Any, ...] = (int(n_samples),)
    else:
        try:
            vals = tuple(n_samples)  # type: ignore[arg-type]
        except TypeError:
            raise TypeError(f"n_samples must be an integer or a sequence of integers, got "
                            f"{n_samples!r}") from None
        if not vals:
            raise ValueError("n_samples must not be empty")
    out = tuple(check_positive_int("n_samples", v) for v in vals)
    if len(set(out)) != len(out):
        raise ValueError(f"n_samples must not repeat a value, got {list(out)}")
    return out


def as_reference(reference: Any, family: FamilySpec) -> Any:
    """The run's reference: the family's default for None, the reference that settings of the
    family's :attr:`~FamilySpec.reference_settings_type` give, or an object with
    ``optimum(problem, rng)`` as it is."""
    if reference is None:
        return family.default_reference()
    if callable(getattr(reference, "optimum", None)):
        return reference
    return family.reference_from_settings(reference)


def make_spec(
    n_environments: int,
    n_samples: int | Sequence[int],
    *,
    seed: int = 0,
    states: str | None = None,
    config: Any = None,
    scene_distribution: Any = None,
    reference: Any = None,
    dense_check: float | DenseCheckSettings = 0.1,
    closed_loop: ClosedLoopSettings | None = None,
    kind: str = "calibration",
    family: Any = None,
) -> RunSpec:
    """Validate the user-facing arguments (:class:`~nmpc_gap.calibration.options.SpecOptions`)
    into a :class:`RunSpec`. ``family=None`` is the arena, ``ArenaFamily(config,
    scene_distribution, states=states, closed_loop=closed_loop)``: those four keywords are the
    arena's, refused with any other family."""
    arena = {k: v for k, v in (("config", config), ("scene_distribution", scene_distribution),
                               ("states", states), ("closed_loop", closed_loop))
             if v is not None}
    if family is None:  # the compatibility default: the arena's keywords make its family
        family = ArenaFamily(**arena)
    elif arena:
        name = getattr(family, "name", family)
        raise ValueError(f"{', '.join(arena)} {'is' if len(arena) == 1 else 'are'} the arena's "
                         f"keyword{'s' if len(arena) > 1 else ''}, not family {name!r}'s: give "
                         "them to ArenaFamily(...) or to your family")
    fam = FamilySpec.of(family)
    return RunSpec(
        n_environments=check_positive_int("n_environments", n_environments),
        n_samples=_n_samples_tuple(n_samples),
        seed=seed,
        family=fam,
        reference=as_reference(reference, fam),
        dense=DenseCheckSettings.coerce(dense_check),
        kind=kind,
    )
