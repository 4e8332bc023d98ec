"""The keyword options of :func:`~nmpc_gap.calibration.calibrate`,
:func:`~nmpc_gap.calibration.run_calibration` and :func:`~nmpc_gap.calibration.validate`.

They come in two groups, each stated once here and consumed by one function:

* :class:`SpecOptions` — *what* is computed, turned into a
  :class:`~nmpc_gap.calibration.spec.RunSpec` by :func:`~nmpc_gap.calibration.spec.make_spec`;
* :class:`ExecutionOptions` — *how* the run is carried out (parallelism, checkpoint, progress),
  consumed by :func:`~nmpc_gap.calibration.driver.execute`. The results never depend on them.

The functions take them as ``**options: Unpack[CalibrationOptions]`` (or
``Unpack[ExecutionOptions]`` for validation, whose spec comes from the certificate).
"""

from __future__ import annotations

import os
from concurrent.futures import Executor
from typing import TYPE_CHECKING, Any, TypedDict

if TYPE_CHECKING:  # pragma: no cover - typing only
    from nmpc_gap.arena.scene import SceneDistribution
    from nmpc_gap.arena.waypoint import MPCConfig
    from nmpc_gap.calibration.arena_family import ClosedLoopSettings
    from nmpc_gap.calibration.spec import DenseCheckSettings
    from nmpc_gap.mpc.certificate import KeySource

__all__ = ["ExecutionOptions", "SpecOptions", "CalibrationOptions", "ValidationOptions",
           "VALIDATION_DEFAULTS", "split_options"]


class ExecutionOptions(TypedDict, total=False):
    """How a run is carried out; the certified content never depends on these."""

    workers: int | Executor | None
    """Where batches run (scipy style). An int: ``1`` (default; ``None`` alike) in this process,
    ``N`` a process pool of up to N workers, ``-1`` one worker per available CPU. A pool never
    has more workers than there are batches to run, nor more than
    :data:`~nmpc_gap.calibration.executors.CPU_OVERSUBSCRIPTION` (4) per available CPU (so
    ``workers=1000`` for 4 batches starts 4 processes); a worker that dies is replaced by a
    fresh pool for the unfinished batches (twice at most). Or any
    :class:`concurrent.futures.Executor` the caller owns (a process pool, ``dask.distributed
    .Client(...).get_executor()``, :class:`~nmpc_gap.calibration.executors.DaskExecutor`); it is
    used, not shut down."""

    checkpoint: str | os.PathLike[str] | None
    """JSON-lines checkpoint (default none). An existing compatible one is resumed (unless
    ``resume=False``), an incompatible or corrupted one is refused
    (:class:`~nmpc_gap.calibration.checkpoint.CheckpointError`)."""

    resume: bool
    """Continue from an existing checkpoint (default True); False deletes it first, once every
    argument has been checked."""

    progress: bool
    """Show a progress bar (default True)."""

    batch_size: int | None
    """Environments per submitted task (default: about 16 batches per worker, 8..256 each)."""


class SpecOptions(TypedDict, total=False):
    """What a calibration computes (see :class:`~nmpc_gap.calibration.spec.RunSpec`)."""

    seed: int
    """Root seed (default 0); environment ``i`` uses ``SeedSequence(seed).spawn(R)[i]``."""

    states: str | None
    """The arena's: ``"start"`` (default, the paper): problems at start poses;
    ``"closed_loop"``: at a uniformly drawn step of a closed-loop episode."""

    config: MPCConfig | None
    """The arena's controller settings other than ``N_p`` (default: the paper's)."""

    scene_distribution: SceneDistribution | None
    """The arena's environment distribution (default: the paper's)."""

    reference: Any
    """The reference optimum: None (the family's default; the arena's CasADi reference), the
    family's reference settings (:class:`~nmpc_gap.calibration.reference.ReferenceSettings`
    for the arena, :class:`~nmpc_gap.calibration.family_reference.FamilyReferenceSettings`
    otherwise) or any object with ``optimum(problem, rng) -> ReferenceResult``
    (:mod:`~nmpc_gap.calibration.references`)."""

    dense_check: float | DenseCheckSettings
    """Share of environments whose reference is checked by a 200 000-point dense search
    (default 0.1), or the full :class:`~nmpc_gap.calibration.spec.DenseCheckSettings`."""

    closed_loop: ClosedLoopSettings | None
    """The arena's episode settings for ``states="closed_loop"`` (default
    ``ClosedLoopSettings()``)."""

    family: Any
    """The problem family (:mod:`~nmpc_gap.calibration.family`): an object with ``name`` and
    ``sample(rng)`` (optional ``identity()``, ``configuration()``, ``reference``, ...);
    default None, the built-in arena, ``ArenaFamily(config, scene_distribution, states=...,
    closed_loop=...)`` of the four arena keywords above (refused with another family)."""


class CalibrationOptions(SpecOptions, ExecutionOptions, total=False):
    """Every keyword option of :func:`~nmpc_gap.calibration.calibrate` and
    :func:`~nmpc_gap.calibration.run_calibration`."""


_REMOVED = {
    "executor": "pass the executor as workers=...",
    "scheduler": "pass workers=DaskExecutor(address) (nmpc_gap.calibration.executors)",
}



class ValidationOptions(ExecutionOptions, total=False):
    """The keyword options of :func:`~nmpc_gap.calibration.validate` and
    :func:`~nmpc_gap.calibration.validate_many`, besides the execution options."""

    seed: int | None
    """Root seed (default: the certificate's); environments are disjoint from calibration's."""

    interval_level: float
    """Level of the Clopper-Pearson interval of ``P[gap <= bound]`` (default 0.95)."""

    dense_check: float | DenseCheckSettings
    """Share of validation environments whose reference gets the dense check (default 0)."""

    verify_key: KeySource | None
    """The certificate must be signed and its signature verify (:mod:`nmpc_gap.mpc.signing`)."""

    family: Any
    """The certificate's problem family (needed, and checked, for a family other than the
    arena)."""

    reference: Any
    """The reference to measure the validation gaps against (default: the calibration's, from
    the certificate's settings): an object with ``optimum(problem, rng)`` or the family's
    reference settings. Validating with the calibration's own reference checks the sampling,
    not the reference; a stronger, independent one also checks the reference."""


VALIDATION_DEFAULTS: dict[str, Any] = {"seed": None, "interval_level": 0.95, "dense_check": 0.0,
                                       "verify_key": None, "family": None, "reference": None}
"""The defaults of :class:`ValidationOptions` beyond the execution options."""

def split_options(options: dict[str, Any], caller: str, *, spec: bool = True
                  ) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(spec options, execution options)`` of ``options``; an unknown key raises TypeError.

    With ``spec=False`` only :class:`ExecutionOptions` are accepted.
    """
    allowed = ExecutionOptions.__annotations__.keys()
    if spec:
        allowed = allowed | SpecOptions.__annotations__.keys()
    for name in options:
        if name not in allowed:
            hint = f" ({_REMOVED[name]})" if name in _REMOVED else ""
            raise TypeError(f"{caller}() got an unexpected keyword argument {name!r}{hint}")
    execution = {k: v for k, v in options.items() if k in ExecutionOptions.__annotations__}
    spec_options = {k: v for k, v in options.items() if k not in execution}
    return spec_options, execution
