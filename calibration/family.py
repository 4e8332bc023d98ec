"""Problem families in a calibration run: the only thing calibration knows (Theorem 3).

The contract (:mod:`nmpc_gap.mpc.family`): ``name``, ``sample(rng)`` returning a problem with
``.cost(Z) -> (n,)`` and ``.space``, optional ``identity()``, ``configuration()``, ``units``
and ``reference`` (a method ``reference(problem, rng) -> value`` or an object with
``optimum(problem, rng)``). A family may also take over any step of an environment, each with
the default stated here (what every family without it gets):

* ``pose(streams, n_samples) -> [Posed, ...]``: the problem each ``N_p`` is solved at
  (default: one ``sample(streams.generator(SCENE_STREAM))``, shared by every ``N_p``);
* ``solve(posed, n_samples, rng) -> (cost, x)``: the controller's answer (default: the core's
  :func:`~nmpc_gap.percentile_minimize` of ``problem.cost`` over ``problem.space``, with the
  problem's ``tie_break`` if it has one, as :meth:`~nmpc_gap.SamplingMPC.solve` does);
* ``describe(posed, reference_x) -> dict``: extra per-``N_p`` record fields (default none);
* ``default_reference()`` / ``reference_from_settings(settings)`` / ``reference_settings_type``:
  the reference when the caller passes none, the one given settings describe, and the settings
  class ``reference=`` may be (default: the family's own ``reference`` if any, else
  :class:`~nmpc_gap.calibration.checked_reference.StructuredReference`, the constrained
  multistart checked by an independent larger one;
  :class:`~nmpc_gap.calibration.family_reference.FamilyReferenceSettings` select the sampled
  search of nmpc-gap <= 0.1);
* ``certificate_config(n_samples)``, ``certificate_fields()``, ``states``, ``key()``,
  ``reference_context()``, ``gap_extras(ok, k)``: what the certificate and the checkpoint
  header record (defaults: :func:`~nmpc_gap.mpc.family.family_config`, the name and identity
  hash, ``"start"``, nothing more).

:class:`~nmpc_gap.calibration.arena_family.ArenaFamily`, the built-in arena, is a family like any
other that takes over these steps (scenes, closed-loop states, the compiled controller, the
CasADi reference). :class:`FamilySpec` is what a run carries: the family object (pickled to
the workers, by reference for a module-level class, by value otherwise), its name, identity
hash and stated configuration, fixed once in the parent process. :func:`load_family` resolves
the CLI's ``--family module:attribute``.
"""

from __future__ import annotations

import importlib
import math
import pickle
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nmpc_gap.calibration.checked_reference import StructuredReference
from nmpc_gap.calibration.family_reference import (
    FamilyMethodReference,
    FamilyReferenceSettings,
    SampledReference,
    checked_cost,
    checked_problem,
)
from nmpc_gap.calibration.streams import SCENE_STREAM, EnvironmentStreams
from nmpc_gap.calibration.structured_reference import StructuredReferenceSettings
from nmpc_gap.certify.percentile import percentile_minimize
from nmpc_gap.mpc.family import family_config, family_name, identity_hash, stated_configuration

__all__ = ["FamilySpec", "Posed", "load_family"]


@dataclass(frozen=True, eq=False)
class Posed:
    """One problem an environment poses: ``problem`` (``.cost``/``.space``), the reference
    stream suffix ``suffix`` (``()``: shared by every ``N_p``; ``(N_p,)``: this ``N_p``'s own)
    and the family's ``context`` for its ``solve`` and ``describe``."""

    problem: Any
    suffix: tuple[int, ...] = ()
    context: Any = None


def _reference_of(family: Any, settings: Any = None) -> Any:
    """The family's own reference (an object with ``optimum``, or its ``reference`` method),
    else the reference ``settings`` give (default: :class:`StructuredReference`, the
    constrained multistart; :class:`FamilyReferenceSettings`: the sampled search)."""
    own = getattr(family, "reference", None)
    if own is not None and callable(getattr(own, "optimum", None)):
        return own
    if callable(own):
        sampled = settings if isinstance(settings, FamilyReferenceSettings) else None
        return FamilyMethodReference(sampled or FamilyReferenceSettings(), family=family)
    if isinstance(settings, FamilyReferenceSettings):
        return SampledReference(settings)
    return StructuredReference(settings or StructuredReferenceSettings())


@dataclass(frozen=True)
class FamilySpec:
    """A family as a run carries it (compared by name, identity and configuration; the object
    travels to the workers). Its methods are the family's steps, with the defaults of the
    module docstring where the family has none."""

    name: str
    identity_hash: str
    configuration: dict[str, Any] = field(hash=False)
    obj: Any = field(compare=False, hash=False, repr=False)

    @classmethod
    def of(cls, family: Any) -> FamilySpec:
        """Check ``family`` against the contract (``name``, ``sample``) and fix what it states."""
        if isinstance(family, FamilySpec):
            return family
        name = family_name(family)
        if not callable(getattr(family, "sample", None)):
            raise TypeError(f"family {name!r} must have a method sample(rng) returning a problem "
                            "with .cost(Z) and .space")
        ref = getattr(family, "reference", None)
        if ref is not None and not callable(ref) and not callable(getattr(ref, "optimum", None)):
            raise TypeError(f"family {name!r}: reference must be a method reference(problem, "
                            f"rng) or an object with optimum(problem, rng), got "
                            f"{type(ref).__name__}")
        return cls(name=name, identity_hash=identity_hash(family),
                   configuration=stated_configuration(family), obj=family)

    def _hook(self, name: str) -> Any:
        fn = getattr(self.obj, name, None)
        return fn if callable(fn) else None

    # -------------------------------------------------------------- one environment
    def pose(self, streams: EnvironmentStreams, n_samples: Sequence[int]) -> list[Posed]:
        """The problem of each ``N_p`` (one per entry of ``n_samples``)."""
        fn = self._hook("pose")
        if fn is not None:
            posed = list(fn(streams, tuple(n_samples)))
            if len(posed) != len(n_samples):
                raise ValueError(f"family {self.name!r}: pose returned {len(posed)} problems "
                                 f"for {len(n_samples)} values of N_p")
            return posed
        problem = checked_problem(self.obj.sample(streams.generator(SCENE_STREAM)))
        return [Posed(problem)] * len(n_samples)

    def solve(self, posed: Posed, n_samples: int, rng: np.random.Generator
              ) -> tuple[float, np.ndarray | None]:
        """``(cost, decision)`` of the controller with ``N_p = n_samples`` on ``posed``."""
        fn = self._hook("solve")
        if fn is not None:
            cost, x = fn(posed, n_samples, rng)
            return float(cost), x
        problem = posed.problem
        res = percentile_minimize(lambda Z: checked_cost(problem, Z), problem.space, n_samples,
                                  rng=rng, tie_break=getattr(problem, "tie_break", None))
        return float(res.cost), res.x

    def describe(self, posed: Posed, reference_x: Any) -> dict[str, Any]:
        """The family's extra per-``N_p`` record fields."""
        fn = self._hook("describe")
        return {} if fn is None else dict(fn(posed, reference_x))

    # -------------------------------------------------------------- the reference
    def default_reference(self) -> Any:
        """The reference when the caller passes none."""
        fn = self._hook("default_reference")
        return fn() if fn is not None else _reference_of(self.obj)

    @property
    def reference_settings_types(self) -> tuple[type, ...]:
        """The settings classes ``reference=`` may be for this family (the first: its
        default's)."""
        own = getattr(self.obj, "reference_settings_type", None)
        return (own,) if own is not None else (StructuredReferenceSettings,
                                                FamilyReferenceSettings)

    def reference_from_settings(self, settings: Any) -> Any:
        """The reference ``settings`` (of :attr:`reference_settings_types`) give."""
        kinds = self.reference_settings_types
        if not isinstance(settings, kinds):
            raise TypeError(f"reference for family {self.name!r} must be "
                            f"{' or '.join(k.__name__ for k in kinds)} or an object with "
                            f"optimum(problem, rng), got {type(settings).__name__}")
        fn = self._hook("reference_from_settings")
        return fn(settings) if fn is not None else _reference_of(self.obj, settings)

    def reference_from_dict(self, data: dict[str, Any]) -> Any:
        """The reference a certificate's ``reference["settings"]`` describe (by its
        ``kind``)."""
        kinds = self.reference_settings_types
        kind = next((k for k in kinds if k().to_dict().get("kind") == data.get("kind")),
                    kinds[0])
        settings = kind.from_dict({k: v for k, v in data.items() if k != "check"})
        ref = self.reference_from_settings(settings)
        if "check" in data and isinstance(ref, StructuredReference):
            ref = StructuredReference.from_dict(data)
        return ref

    # -------------------------------------------------------------- what is recorded
    @property
    def states(self) -> str:
        """Where problems are posed, as the certificate records it (default ``"start"``)."""
        return str(getattr(self.obj, "states", "start"))

    def certificate_config(self, n_samples: int) -> dict[str, Any]:
        """The ``config`` of the certificate for ``N_p = n_samples``."""
        fn = self._hook("certificate_config")
        if fn is not None:
            return fn(n_samples)
        return family_config(self.obj, n_samples, self.configuration)

    def certificate_fields(self) -> dict[str, Any]:
        """The certificate's family fields."""
        fn = self._hook("certificate_fields")
        if fn is not None:
            return dict(fn())
        return {"family": self.name, "family_identity": self.identity_hash}

    def reference_context(self) -> Any:
        """What the certificate's ``reference["closed_loop"]`` records (default None)."""
        fn = self._hook("reference_context")
        return None if fn is None else fn()

    def gap_extras(self, ok: Sequence[dict[str, Any]], k: int) -> dict[str, Any]:
        """The family's extra ``gap_summary`` figures of the ``k``-th ``N_p``."""
        fn = self._hook("gap_extras")
        return {} if fn is None else dict(fn(ok, k))

    def key(self) -> dict[str, Any]:
        """What a checkpoint header records of the family."""
        fn = self._hook("key")
        extra = {} if fn is None else dict(fn())
        return {"name": self.name, "identity_hash": self.identity_hash,
                "configuration": self.configuration, **extra}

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


def consistent_cost(problem: Any, x: Any, cost: float, n_samples: int) -> None:
    """Refuse a controller answer whose cost is not the problem's own cost at its decision
    (``|J(x) - cost| <= 1e-9 max(1, |cost|)``): the gap must be measured with one function."""
    if not math.isfinite(cost):
        raise ValueError(f"non-finite percentile cost {cost!r} for N_p={n_samples}")
    if x is None:
        return
    j = float(np.asarray(problem.cost(np.asarray(x, dtype=float).reshape(1, -1)),
                         dtype=float).reshape(-1)[0])
    if not abs(j - cost) <= 1e-9 * max(1.0, abs(cost)):
        raise ValueError(f"controller cost {cost!r} for N_p={n_samples} differs from the "
                         f"problem's J at its decision ({j!r})")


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
