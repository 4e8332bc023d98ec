"""The run spec of a calibration or validation run and its seeding (paper Theorem 3, Sec. IV-C).

A :class:`RunSpec` is everything a worker needs to compute environment ``i``: the controller's
settings, the scene distribution, the ``N_p`` values, the states mode and the reference and
dense-check settings. It is frozen, picklable and hashable, and :meth:`RunSpec.key` is what a
checkpoint header records.

Randomness: environment ``i`` of a run with root seed ``seed`` uses
``np.random.SeedSequence(seed, spawn_key=(i,))`` — the same as
``np.random.SeedSequence(seed).spawn(R)[i]`` — and separate child streams
(``spawn_key=(i, stream, ...)``) for the scene (:data:`SCENE_STREAM`), the reference search
(:data:`REFERENCE_STREAM`), the closed-loop episode (:data:`EPISODE_STREAM`), the percentile
solve of each ``N_p`` (``(PERCENTILE_STREAM, N_p)``), the dense check (:data:`DENSE_STREAM`) and
the closed-loop step draw (:data:`STEP_STREAM`). Results therefore depend on ``(seed, i)`` only,
never on workers, batches or executors, and the ``N_p = 300`` gaps of a run with
``n_samples=[200, 300, 500]`` equal those of a run with ``n_samples=300``. Validation runs
(``kind="validation"``) use ``spawn_key=(2**31, j, ...)``, disjoint from every calibration
environment.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from nmpc_gap._version import __version__
from nmpc_gap.arena.scene import SceneDistribution
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC
from nmpc_gap.calibration.family import ArenaFamily, FamilySpec
from nmpc_gap.calibration.family_reference import FamilyReferenceSettings
from nmpc_gap.calibration.reference import ReferenceSettings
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
    "make_spec",
]

STATES = ("start", "closed_loop")
"""Where problems are posed: at the start pose (the paper) or at a drawn closed-loop step."""

VALIDATION_KEY = 2**31
"""First spawn-key word of validation environments (calibration uses indices < 2**31)."""

SCENE_STREAM = 0
"""Child stream of an environment's SeedSequence: the scene draw."""
REFERENCE_STREAM = 1
"""Child stream: the reference search."""
EPISODE_STREAM = 2
"""Child stream: the closed-loop episode (environment reset seed; ``(2, N_p)``: its driver)."""
PERCENTILE_STREAM = 3
"""Child stream: the percentile solve (``(3, N_p)``)."""
DENSE_STREAM = 4
"""Child stream: the dense check."""
STEP_STREAM = 5
"""Child stream: the draw of the closed-loop step at which the problem is posed."""


@dataclass(frozen=True)
class ClosedLoopSettings:
    """How ``states="closed_loop"`` picks the state of each environment's problem.

    The controller (``PercentileMPC`` with the run's settings and ``N_p``, its own generator)
    drives ``nmpc_gap/UnicycleGrid-v0`` from the environment's scene
    (``env.reset(seed=..., options={"scene": scene})``) until the episode ends (goal, collision)
    or ``max_steps`` steps; the problem is posed at a uniformly drawn step ``t`` of that episode,
    ``t ~ U{0, ..., L-1}`` over the ``L`` states at which the controller acted, with the robot
    pose and the others' positions (and velocities) it observed there. With several ``N_p``
    each controller drives its own episode (same scene, same environment seed), so each ``N_p``
    gets its own state and reference.
    """

    max_steps: int = 1500
    """Episode length limit T (the environment's own ``max_episode_steps``)."""

    others_motion: str = "random_walk"
    """Motion of the uncontrolled robots in the environment (``"random_walk"`` or ``"static"``)."""

    def __post_init__(self) -> None:
        check_positive_int("max_steps", self.max_steps)
        if self.others_motion not in ("random_walk", "static"):
            raise ValueError(f"others_motion must be 'random_walk' or 'static', got "
                             f"{self.others_motion!r}")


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
    """Everything a worker needs to compute environment ``i`` (picklable, hashable)."""

    n_environments: int
    n_samples: tuple[int, ...]
    seed: int
    states: str
    mpc: MPCConfig
    scene_distribution: SceneDistribution
    reference: ReferenceSettings | FamilyReferenceSettings
    dense: DenseCheckSettings
    closed_loop: ClosedLoopSettings
    kind: str = "calibration"
    family: FamilySpec | None = None
    """A family other than the arena (:mod:`~nmpc_gap.calibration.family`); None: the arena."""

    def __post_init__(self) -> None:
        if self.kind not in ("calibration", "validation"):
            raise ValueError(f"kind must be 'calibration' or 'validation', got {self.kind!r}")
        if self.states not in STATES:
            raise ValueError(f"states must be one of {STATES}, got {self.states!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or \
                not 0 <= self.seed < 2**63:  # stored as int64 (gaps.npz, checkpoint)
            raise ValueError(f"seed must be an integer in [0, 2**63), got {self.seed!r:.40}")
        check_positive_int("n_environments", self.n_environments)
        if self.n_environments >= VALIDATION_KEY:
            raise ValueError(f"n_environments must be < 2**31, got {self.n_environments}")

    @property
    def root_key(self) -> tuple[int, ...]:
        """Spawn-key prefix of the run: ``()`` for calibration, ``(2**31,)`` for validation."""
        return (VALIDATION_KEY,) if self.kind == "validation" else ()

    def seed_sequence(self, index: int, *stream: int) -> np.random.SeedSequence:
        """``SeedSequence(seed, spawn_key=(root..., index, *stream))``."""
        return np.random.SeedSequence(self.seed, spawn_key=(*self.root_key, index, *stream))

    def generator(self, index: int, *stream: int) -> np.random.Generator:
        """A generator on :meth:`seed_sequence` ``(index, *stream)``."""
        return np.random.default_rng(self.seed_sequence(index, *stream))

    def mpc_config(self, n_samples: int) -> MPCConfig:
        """The controller's settings with ``N_p = n_samples``."""
        return replace(self.mpc, n_samples=int(n_samples))

    def controller(self, n_samples: int, **kwargs: Any) -> PercentileMPC:
        """The controller with ``N_p = n_samples`` on the run's scene distribution."""
        return PercentileMPC(config=self.mpc_config(n_samples),
                             scene_distribution=self.scene_distribution, **kwargs)

    def controller_configuration(self, n_samples: int) -> dict[str, Any]:
        """What the certificate for ``N_p`` records (``PercentileMPC.configuration()``, or the
        family's :func:`~nmpc_gap.mpc.family.family_config`)."""
        if self.family is not None:
            return self.family.certificate_config(n_samples)
        return self.controller(n_samples).configuration()

    def certificate_family(self) -> dict[str, Any]:
        """The certificate's family fields: none for the arena (their defaults)."""
        if self.family is None:
            return {}
        return {"family": self.family.name, "family_identity": self.family.identity_hash}

    def key(self) -> dict[str, Any]:
        """The run's configuration, as the checkpoint header records it."""
        if self.family is not None:
            return {
                "kind": self.kind,
                "n_environments": self.n_environments,
                "n_samples": list(self.n_samples),
                "seed": self.seed,
                "family": self.family.key(),
                "reference": self.reference.to_dict(),
                "dense_check": asdict(self.dense),
                "package_version": __version__,
            }
        mpc = self.mpc.to_dict()
        mpc.pop("n_samples")
        return {
            "kind": self.kind,
            "n_environments": self.n_environments,
            "n_samples": list(self.n_samples),
            "seed": self.seed,
            "states": self.states,
            "mpc": mpc,
            "scene_distribution": self.scene_distribution.to_dict(),
            "reference": self.reference.to_dict(),
            "dense_check": asdict(self.dense),
            "closed_loop": asdict(self.closed_loop) if self.states == "closed_loop" else None,
            "package_version": __version__,
        }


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


def make_spec(
    n_environments: int,
    n_samples: int | Sequence[int],
    *,
    seed: int = 0,
    states: str = "start",
    config: MPCConfig | None = None,
    scene_distribution: SceneDistribution | None = None,
    reference: ReferenceSettings | None = None,
    dense_check: float | DenseCheckSettings = 0.1,
    closed_loop: ClosedLoopSettings | None = None,
    kind: str = "calibration",
    family: Any = None,
) -> RunSpec:
    """Validate the user-facing arguments (:class:`~nmpc_gap.calibration.options.SpecOptions`)
    into a :class:`RunSpec`."""
    if isinstance(family, ArenaFamily):
        if config is not None or scene_distribution is not None:
            raise ValueError("give the arena's config and scene_distribution in the "
                             "ArenaFamily or as keywords, not both")
        config, scene_distribution = family.config, family.scene_distribution
        reference = reference or family.reference_settings
        family = None
    if family is not None:
        _refuse_arena_options(family, config=config, scene_distribution=scene_distribution,
                              closed_loop=closed_loop, states=states, reference=reference)
    else:
        if config is not None and not isinstance(config, MPCConfig):
            raise TypeError(f"config must be an MPCConfig, got {type(config).__name__}")
        if scene_distribution is not None and not isinstance(scene_distribution,
                                                             SceneDistribution):
            raise TypeError(f"scene_distribution must be a SceneDistribution, got "
                            f"{type(scene_distribution).__name__}")
    default_reference = ReferenceSettings if family is None else FamilyReferenceSettings
    return RunSpec(
        n_environments=check_positive_int("n_environments", n_environments),
        n_samples=_n_samples_tuple(n_samples),
        seed=seed,
        states=states,
        mpc=config if config is not None else MPCConfig(),
        scene_distribution=scene_distribution or SceneDistribution(),
        reference=reference or default_reference(),
        dense=DenseCheckSettings.coerce(dense_check),
        closed_loop=closed_loop or ClosedLoopSettings(),
        kind=kind,
        family=None if family is None else FamilySpec.of(family),
    )


def _refuse_arena_options(family: Any, *, config: Any, scene_distribution: Any,
                          closed_loop: Any, states: str, reference: Any) -> None:
    """Refuse the arena-only options for a family other than the arena."""
    for name, value in (("config", config), ("scene_distribution", scene_distribution),
                        ("closed_loop", closed_loop)):
        if value is not None:
            raise ValueError(f"{name} applies to the arena only, not to family "
                             f"{getattr(family, 'name', family)!r}")
    if states != "start":
        raise ValueError(f"states={states!r} applies to the arena only; a family's sample() "
                         "draws the states")
    if reference is not None and not isinstance(reference, FamilyReferenceSettings):
        raise TypeError(f"reference for a family must be FamilyReferenceSettings, got "
                        f"{type(reference).__name__}")
