"""Problem families: what a certificate for your own controller was made for (Theorem 3).

A *family* is the distribution of the problems a controller meets, written as an object:

* ``name`` (str): recorded in the certificate (``"arena"`` is the built-in arena's);
* ``sample(rng)``: one problem instance, with ``.cost(Z) -> (n,)`` and ``.space`` (e.g.
  ``SamplingMPC(...).problem(x0, params=...)`` for a drawn scenario);
* optional ``identity()``: JSON-able parameters, hashed into the certificate
  (:func:`identity_hash`, the SHA-256 of their canonical JSON, of ``{}`` without it);
* optional ``configuration()``: the controller settings the family states (e.g.
  ``{"horizon": 8}``); without it, the ``horizon`` and ``infeasible_cost`` of one probe instance
  (drawn with a fixed seed; up to three tried if ``sample`` raises) are recorded, when the
  instance has them;
* optional ``reference(problem, rng)``: a better optimum value than the default reference;
* optional ``units`` (str): the units of the cost, hence of the certified bound (default
  ``"cost"``; the arena's are ``"m"``), recorded in the certificate's ``config``.

A family's certificate records ``config = {"family": {"name", "identity_hash"}, "mpc":
{"n_samples": N_p, **configuration}, "package_version"}`` (:func:`family_config`);
:func:`check_family` is what ``attach(..., family=...)`` runs.
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
from typing import Any

import numpy as np

from nmpc_gap._version import __version__
from nmpc_gap.mpc.certificate import (
    ARENA_FAMILY,
    CalibrationCertificate,
    CertificateMismatchError,
    diff_configs,
)
from nmpc_gap.mpc.identity import PROBE_SEED, certified_fingerprint, step_differences

__all__ = ["ARENA_FAMILY", "PROBE_SEED", "family_name", "identity_hash", "stated_configuration",
           "family_config", "family_units", "certified_config", "check_family",
           "check_attachable"]

PROBES = 3
"""Probe instances tried (seeds ``PROBE_SEED + j``) before recording no probed settings."""
PROBED = ("horizon", "infeasible_cost")
"""Attributes of a probe instance recorded when the family has no ``configuration()``."""


def family_name(family: Any) -> str:
    """``family.name``, a non-empty str; else a TypeError naming it."""
    name = getattr(family, "name", None)
    if not isinstance(name, str) or not name:
        raise TypeError(f"family must have a non-empty str attribute 'name', got {name!r} "
                        f"({type(family).__name__})")
    return name


def _canonical(value: Any, what: str) -> str:
    try:
        return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{what} must be JSON-serialisable, got {value!r:.80} ({exc})") from None


def identity_hash(family: Any) -> str:
    """SHA-256 of the canonical JSON of ``family.identity()`` (of ``{}`` without one)."""
    fn = getattr(family, "identity", None)
    value = fn() if callable(fn) else {}
    return hashlib.sha256(_canonical(value, "family.identity()").encode()).hexdigest()


def _plain(value: Any) -> Any:
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    return value


def stated_configuration(family: Any) -> dict[str, Any]:
    """``family.configuration()`` (a JSON dict), or the :data:`PROBED` attributes of one probe
    instance ``family.sample(default_rng(PROBE_SEED))``."""
    fn = getattr(family, "configuration", None)
    if callable(fn):
        cfg = fn()
        if not isinstance(cfg, dict):
            raise TypeError(f"family.configuration() must return a dict, got "
                            f"{type(cfg).__name__}")
    else:
        cfg = {}
        for j in range(PROBES):  # a sample that raises is an environment's failure, not ours
            try:
                probe = family.sample(np.random.default_rng(PROBE_SEED + j))
            except Exception:  # noqa: BLE001 - the calibration records such failures
                continue
            cfg = {k: _plain(getattr(probe, k)) for k in PROBED if hasattr(probe, k)}
            break
    if "n_samples" in cfg:
        raise ValueError("family.configuration() must not state n_samples (N_p is the "
                         "calibration's argument)")
    return json.loads(_canonical(cfg, "family.configuration()"))


def family_config(family: Any, n_samples: int, configuration: dict[str, Any] | None = None
                  ) -> dict[str, Any]:
    """The ``config`` a certificate for ``family`` at ``N_p = n_samples`` records."""
    name = family_name(family)
    if name == ARENA_FAMILY:
        raise ValueError(f"family name {ARENA_FAMILY!r} is reserved for the built-in arena "
                         "(nmpc_gap.calibration.ArenaFamily)")
    stated = stated_configuration(family) if configuration is None else configuration
    config = {
        "family": {"name": name, "identity_hash": identity_hash(family)},
        "mpc": {"n_samples": int(n_samples), **stated},
        "package_version": __version__,
    }
    if getattr(family, "fingerprinted", True):
        config["family"]["fingerprint"] = certified_fingerprint(family)
    units = family_units(family)
    if units is not None:
        config["units"] = units
    return config


def family_units(family: Any) -> str | None:
    """``family.units`` (a non-empty str), None when the family states none; else a TypeError."""
    units = getattr(family, "units", None)
    if units is None:
        return None
    if not isinstance(units, str) or not units.strip() or len(units) > 40:
        raise TypeError(f"family.units must be a short non-empty str (e.g. 'm', 'rad', "
                        f"'cost'), got {units!r:.60}")
    return units


def _mismatch(field: str, recorded: Any, actual: Any) -> CertificateMismatchError:
    return CertificateMismatchError(f"certificate was made for another {field}: certificate "
                                    f"{recorded!r}, controller {actual!r}")


def certified_config(family: Any, n_samples: int) -> dict[str, Any]:
    """The ``config`` a certificate for ``family`` at ``N_p = n_samples`` must record: the
    family's own ``certificate_config(n_samples)`` where it has one (the arena's: its
    controller's configuration), else :func:`family_config`."""
    fn = getattr(family, "certificate_config", None)
    return fn(n_samples) if callable(fn) else family_config(family, n_samples)


def check_family(cert: CalibrationCertificate, family: Any, *, n_samples: int | None = None,
                 horizon: int | None = None, infeasible_cost: float | None = None) -> None:
    """Refuse ``cert`` unless it was made for ``family`` (name, identity hash and its whole
    configuration, :func:`certified_config`) and, where given, the controller's
    ``n_samples``, ``horizon`` and ``infeasible_cost``; the error names the field."""
    name = family_name(family)
    if cert.family != name:
        raise _mismatch("family", cert.family, name)
    ident = identity_hash(family)
    if cert.family_identity != ident:
        raise _mismatch("family identity (identity_hash)", cert.family_identity, ident)
    if n_samples is not None and cert.n_samples != n_samples:
        raise _mismatch("N_p (n_samples)", cert.n_samples, n_samples)
    mpc = cert.config.get("mpc", {})
    for field_name, mine in (("horizon", horizon), ("infeasible_cost", infeasible_cost)):
        if mine is None:
            continue
        if field_name not in mpc:
            if field_name == "horizon":
                raise CertificateMismatchError(
                    "certificate records no horizon, so it cannot be checked against the "
                    f"controller's horizon {mine!r}: give the family a configuration() "
                    "returning {'horizon': H} (or problems with a .horizon) and recalibrate")
            continue
        theirs = mpc[field_name]
        if not math.isclose(float(theirs), float(mine), rel_tol=0.0, abs_tol=0.0):
            raise _mismatch(field_name, theirs, mine)
    diffs = diff_configs(cert.config, certified_config(family, cert.n_samples))
    if diffs:
        raise CertificateMismatchError("certificate was made for another configuration of "
                                       f"family {name!r}; differing fields: "
                                       + "; ".join(diffs))


def check_attachable(cert: CalibrationCertificate, family: Any, *, n_samples: int,
                     horizon: int, infeasible_cost: float | None = None,
                     configuration: dict[str, Any] | None = None, model: Any = None) -> None:
    """What a controller's ``attach(cert, family=...)`` checks after loading: the family given
    (:func:`check_family` with the controller's ``n_samples`` / ``horizon`` /
    ``infeasible_cost``) and, given the controller's step ``model``, that its dynamics, cost,
    constraints, policy and space are the ones the certificate's fingerprint records; or,
    given no family, that the certificate names no family of its own; then, if given, the
    controller's whole ``configuration``."""
    if family is not None:
        check_family(cert, family, n_samples=n_samples, horizon=horizon,
                     infeasible_cost=infeasible_cost)
        recorded = cert.config.get("family", {}).get("fingerprint")
        if model is not None and isinstance(recorded, dict):
            diffs = step_differences(recorded, model)
            if diffs:
                raise CertificateMismatchError(
                    "certificate was made for another step than this controller's: its "
                    + ", ".join(diffs) + " differ from the family's certified problem "
                    "(another model, cost, constraints or decision space): recalibrate")
    elif cert.records_family:
        raise CertificateMismatchError(
            f"certificate was made for family {cert.family!r}: attach it with that family, "
            "attach(certificate, family=...)")
    if configuration is not None:
        cert.check_matches(configuration)
