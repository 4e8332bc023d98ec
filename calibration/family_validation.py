"""The validation spec of a family's certificates (which family, checked before any work).

:func:`family_validation_spec` is :func:`~nmpc_gap.calibration.validation.validate`'s step for
``family=``: a certificate made for a family other than the arena needs that family (the
object: its ``sample`` is the distribution), and the family given must be the one the
certificate names (name, identity hash, configuration; :func:`~nmpc_gap.mpc.family.check_family`
names the differing field). The arena (``family=None`` or an :class:`ArenaFamily`) keeps the
arena's path.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from nmpc_gap.arena.scene import SceneDistribution
from nmpc_gap.arena.waypoint import MPCConfig, PercentileMPC
from nmpc_gap.calibration.family import ArenaFamily, FamilySpec
from nmpc_gap.calibration.family_reference import FamilyReferenceSettings
from nmpc_gap.calibration.spec import ClosedLoopSettings, DenseCheckSettings, RunSpec
from nmpc_gap.certify._validation import check_positive_int
from nmpc_gap.certify.records import CertificateError
from nmpc_gap.mpc.certificate import CalibrationCertificate
from nmpc_gap.mpc.family import ARENA_FAMILY, check_family

__all__ = ["family_validation_spec"]


def family_validation_spec(
    certificates: Sequence[CalibrationCertificate],
    n_environments: int,
    family: Any,
    *,
    seed: int | None,
    dense_check: float | DenseCheckSettings,
) -> RunSpec | None:
    """The validation :class:`RunSpec` for a family's certificates, or None for the arena's
    (after checking an :class:`ArenaFamily` against them)."""
    first = certificates[0]
    if first.family != ARENA_FAMILY and family is None:
        raise CertificateError(f"certificate was made for family {first.family!r}: pass that "
                               "family, validate(cert, n, family=...) (CLI: --family "
                               "module:attribute)")
    for c in certificates:
        check_family(c, family if family is not None else ArenaFamily())
    if first.family == ARENA_FAMILY:
        if isinstance(family, ArenaFamily):
            for c in certificates:
                cfg = replace(family.config, n_samples=c.n_samples)
                c.check_matches(PercentileMPC(config=cfg, scene_distribution=family
                                              .scene_distribution).configuration())
        return None
    try:
        ref = FamilyReferenceSettings.from_dict(first.reference["settings"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CertificateError(f"certificate has no usable family reference settings ({exc}); "
                               "it was not produced by nmpc_gap.calibration.calibrate") from None
    dense = DenseCheckSettings.for_certificate(dense_check, first.reference)
    spec = RunSpec(
        n_environments=check_positive_int("n_environments", n_environments),
        n_samples=tuple(int(c.n_samples) for c in certificates),
        seed=first.seed if seed is None else seed,
        states="start",
        mpc=MPCConfig(),
        scene_distribution=SceneDistribution(),
        reference=ref,
        dense=dense,
        closed_loop=ClosedLoopSettings(),
        kind="validation",
        family=FamilySpec.of(family),
    )
    for c in certificates:
        c.check_matches(spec.controller_configuration(c.n_samples))
    return spec
