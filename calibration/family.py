"""Problem families in a calibration run: the arena as one family, yours as another (Theorem 3).

The contract (:mod:`nmpc_gap.mpc.family`): ``name``, ``sample(rng)`` returning a problem with
``.cost(Z) -> (n,)`` and ``.space``, optional ``identity()``, ``configuration()`` and
``reference(problem, rng)``. :func:`~nmpc_gap.calibration.calibrate` takes one as ``family=``;
``family=None`` (or :class:`ArenaFamily`) is the built-in arena, computed exactly as before
families existed (same records, same certificates).

:class:`FamilySpec` is what a :class:`~nmpc_gap.calibration.spec.RunSpec` carries for a family
other than the arena: the object itself (pickled to the workers, by reference for a module-level
class, by value otherwise), its name, identity hash and stated configuration, fixed once in the
parent process. :func:`load_family` resolves the CLI's ``--family module:attribute``.
"""

from __future__ import annotations

import importlib
import pickle
from dataclasses import dataclass, field
from typing import Any, ClassVar

from nmpc_gap.arena.scene import SceneDistribution
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC, WaypointProblem
from nmpc_gap.calibration.reference import ReferenceSettings, reference_optimum
from nmpc_gap.mpc.family import (
    ARENA_FAMILY,
    family_config,
    family_name,
    identity_hash,
    stated_configuration,
)

__all__ = ["ArenaFamily", "FamilySpec", "load_family"]


@dataclass(frozen=True)
class ArenaFamily:
    """The built-in arena as a family: scenes of ``scene_distribution``, the waypoint problem at
    the start pose, the CasADi/IPOPT reference of :func:`~nmpc_gap.calibration.reference_optimum`.

    ``calibrate(..., family=ArenaFamily(config, dist))`` is ``calibrate(..., config=config,
    scene_distribution=dist)``: the arena's own path, its certificates unchanged.
    """

    config: MPCConfig = field(default_factory=MPCConfig)
    scene_distribution: SceneDistribution = field(default_factory=SceneDistribution)
    reference_settings: ReferenceSettings | None = None

    name: ClassVar[str] = ARENA_FAMILY

    def sample(self, rng: Any) -> WaypointProblem:
        """The waypoint problem (eq. NMPC-B) at the start pose of a drawn scene."""
        scene = self.scene_distribution.sample(rng)
        return WaypointProblem(scene, scene.agent, scene.other_positions, self.config)

    def reference(self, problem: WaypointProblem, rng: Any) -> float:
        """The arena's reference optimum (samples, rim, IPOPT, local search)."""
        return reference_optimum(problem, settings=self.reference_settings, rng=rng).value

    def configuration(self) -> dict[str, Any]:
        """The controller's certified settings (``PercentileMPC.configuration()``)."""
        return PercentileMPC(config=self.config,
                             scene_distribution=self.scene_distribution).configuration()


@dataclass(frozen=True)
class FamilySpec:
    """A family other than the arena, as a run carries it (compared by name, identity and
    configuration; the object travels to the workers)."""

    name: str
    identity_hash: str
    configuration: dict[str, Any] = field(hash=False)
    obj: Any = field(compare=False, hash=False, repr=False)

    @classmethod
    def of(cls, family: Any) -> FamilySpec:
        """Check ``family`` against the contract (``name``, ``sample``) and fix what it states."""
        name = family_name(family)
        if name == ARENA_FAMILY:
            raise ValueError(f"family name {ARENA_FAMILY!r} is reserved for the built-in arena; "
                             "pass family=ArenaFamily(...) or another name")
        if not callable(getattr(family, "sample", None)):
            raise TypeError(f"family {name!r} must have a method sample(rng) returning a problem "
                            "with .cost(Z) and .space")
        ref = getattr(family, "reference", None)
        if ref is not None and not callable(ref):
            raise TypeError(f"family {name!r}: reference must be a method reference(problem, "
                            f"rng), got {type(ref).__name__}")
        return cls(name=name, identity_hash=identity_hash(family),
                   configuration=stated_configuration(family), obj=family)

    @property
    def has_reference(self) -> bool:
        """Whether the family provides its own ``reference(problem, rng)``."""
        return callable(getattr(self.obj, "reference", None))

    def certificate_config(self, n_samples: int) -> dict[str, Any]:
        """The ``config`` of the certificate for ``N_p = n_samples``."""
        return family_config(self.obj, n_samples, self.configuration)

    def key(self) -> dict[str, Any]:
        """What a checkpoint header records of the family."""
        return {"name": self.name, "identity_hash": self.identity_hash,
                "configuration": self.configuration,
                "reference": "family" if self.has_reference else "default"}

    def __hash__(self) -> int:
        return hash((self.name, self.identity_hash))

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        """Pickled for the workers by reference (a module-level class) or, where that fails (a
        class of ``__main__`` under spawn, of an exec'd script, a local class), by value with
        cloudpickle."""
        try:
            payload = pickle.dumps(self.obj)
        except (pickle.PicklingError, AttributeError, TypeError):
            try:
                import cloudpickle
            except ImportError:
                raise TypeError(f"family {self.name!r} cannot be pickled for worker processes: "
                                "define its class at module level, install cloudpickle, or "
                                "use workers=1") from None
            payload = cloudpickle.dumps(self.obj)
        return (_restore, (self.name, self.identity_hash, self.configuration, payload))


def _restore(name: str, identity: str, configuration: dict[str, Any], payload: bytes
             ) -> FamilySpec:
    return FamilySpec(name=name, identity_hash=identity, configuration=configuration,
                      obj=pickle.loads(payload))


def load_family(text: str) -> Any:
    """The family named ``module:attribute`` (a family object, or a zero-argument callable such
    as a class returning one), e.g. ``nmpc_gap.families:BicycleCorridor``."""
    module, sep, attr = str(text).partition(":")
    if not sep or not module or not attr:
        raise ValueError(f"family must be given as module:attribute, got {text!r}")
    try:
        obj: Any = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"family {text!r}: cannot import module {module!r} ({exc})") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ValueError(f"family {text!r}: module {module!r} has no attribute "
                             f"{attr!r}") from None
    if not hasattr(obj, "sample") or isinstance(obj, type):
        if not callable(obj):
            raise ValueError(f"family {text!r} is neither a family (with sample) nor a "
                             "zero-argument callable returning one")
        obj = obj()
    family_name(obj)
    return obj
