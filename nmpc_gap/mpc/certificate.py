"""The calibration certificate an MPC carries at run time (Theorem 3 over sampled environments).

Produced offline by :func:`nmpc_gap.calibration.calibrate`, loaded here with numpy alone so that
:class:`nmpc_gap.PercentileMPC` can attach it in any stack. The certificate records the
configuration it was made for (``config``) and its SHA-256 (``config_hash``): controller settings
(N_p, horizon, radii, dt, margins, gains, prediction mode), scene-distribution parameters and the
package version. An MPC whose configuration differs refuses the certificate and names the fields.

What loading checks (:meth:`CalibrationCertificate.from_dict` / ``from_json``), in this order,
each refusal a :class:`CertificateError` naming the field and the values:

1. the schema (kind, version, field types); a schema-1 file (nmpc-gap 0.1, no digest) is
   refused after these checks, with the ``nmpc-gap calibrate`` command that remakes it;
2. what can be recomputed: ``0 < epsilon < 1``; ``n_environments >= 1``; ``1 <= rank <= R``;
   ``bound`` finite and ``>= 0``; ``confidence`` equal to Theorem 3's ``1 - (1-epsilon)^R``
   (rank 1) or ``P[Bin(R, epsilon) >= rank]``; ``failures`` equal to the entries of ``failed``;
   ``n_samples`` equal to the N_p in ``config``; ``config_hash`` equal to the SHA-256 of
   ``config``;
3. where ``gaps.npz`` lies beside the file (``from_json``): it is read with
   ``allow_pickle=False``, the digest of this N_p's gaps equals ``gaps_digest``, they count
   ``n_environments`` finite gaps and ``failures`` missing ones, and ``bound`` is their
   ``rank``-th largest;
4. the content digest (:attr:`CalibrationCertificate.digest`: SHA-256 over the canonical JSON of
   every field but ``timing`` and ``signature``) equals the recorded ``digest``;
5. with a verify key, the signature (:mod:`nmpc_gap.mpc.signing`) over that digest.

A certificate of a problem family other than the arena (:mod:`nmpc_gap.mpc.family`) also
records ``family`` and ``family_identity``; step 2 checks them against ``config["family"]``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import numbers
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.certify import sample_size
from nmpc_gap.certify.records import (
    NOT_SERIALISED,
    CertificateError,
    SerializableCertificate,
    check_regular_file,
    json_source_path,
    parse_json,
    read_json_file,
    to_jsonable,
)
from nmpc_gap.mpc.signing import SigningKey, as_signing_key, sign_digest, verify_digest
from nmpc_gap.mpc.trust import check_trust, note_loaded, note_verified

__all__ = [
    "CalibrationCertificate",
    "CertificateMismatchError",
    "config_hash",
    "diff_configs",
    "gaps_digest",
    "CONFIDENCE_RTOL",
    "KeySource",
    "GAPS_FILE",
    "ARENA_FAMILY",
    "EMPTY_IDENTITY",
    "FAMILY_TERMS",
    "FamilyTerms",
    "register_family_terms",
]

CONFIDENCE_RTOL = 1e-9
"""Relative tolerance between a recorded confidence and the one recomputed from (R, eps, rank)."""
MAX_GAPS_BYTES = 2**30
"""Largest ``gaps.npz`` read beside a certificate (1 GiB)."""
GAPS_FILE = "gaps.npz"
"""The per-environment gaps a calibration writes beside its certificates."""
_NEW_IN_SCHEMA_2 = {"gaps_digest": "", "signature": None}
ARENA_FAMILY = "arena"
"""The family a certificate that records none was made for (the schema's default: every
nmpc-gap 0.1 certificate, and the built-in arena's, which write no family fields)."""
EMPTY_IDENTITY = hashlib.sha256(b"{}").hexdigest()
"""Identity hash of a family without ``identity()`` (the SHA-256 of ``{}``), the arena's."""
_FAMILY_DEFAULTS = {"family": ARENA_FAMILY, "family_identity": EMPTY_IDENTITY}
"""Family fields at these values are neither written nor digested, so an arena certificate is
byte for byte the one made before families existed; absent on load means these."""


def _with_family_defaults(data: Any) -> Any:
    return {**_FAMILY_DEFAULTS, **data} if isinstance(data, dict) else data


def _check_family_fields(data: dict[str, Any]) -> None:
    """The family fields: a name, a SHA-256 identity hash, and ``config.family`` agreeing."""
    name, ident = data["family"], data["family_identity"]
    if not isinstance(name, str) or not isinstance(ident, str):
        raise CertificateError(f"{_NAME}: fields 'family' and 'family_identity' must be str, "
                               f"got {name!r:.60} / {ident!r:.80}")
    if not name or not _HEX64.fullmatch(ident):
        raise CertificateError(f"{_NAME}: family must be a non-empty name and family_identity a "
                               f"SHA-256 hex string, got {name!r} / {ident!r:.80}")
    if name == ARENA_FAMILY and ident == EMPTY_IDENTITY:
        return
    fam = data["config"].get("family")
    if not isinstance(fam, dict) or fam.get("name") != name or \
            fam.get("identity_hash") != ident:
        raise CertificateError(f"{_NAME}: family {name!r} / family_identity {ident[:16]}... do "
                               f"not match config.family {fam!r:.120}")
_HEX64 = re.compile(r"[0-9a-f]{64}")
_NAME = "CalibrationCertificate"

KeySource = SigningKey | bytes | str | os.PathLike[str]
"""A verify / sign key: a :class:`SigningKey`, HMAC secret bytes, or a key file path."""


class CertificateMismatchError(CertificateError):
    """A certificate was made for another controller / scene distribution / package version."""


def _canonical(config: dict[str, Any]) -> str:
    return json.dumps(config, sort_keys=True, separators=(",", ":"), default=str)


def config_hash(config: dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a configuration dict (key order does not matter)."""
    return hashlib.sha256(_canonical(config).encode()).hexdigest()


def gaps_digest(gaps: Any) -> str:
    """SHA-256 of gaps as little-endian float64 bytes, NaN (a failed environment) canonical."""
    g = np.asarray(gaps, dtype="<f8").reshape(-1)
    g = np.where(np.isnan(g), np.nan, g).astype("<f8")
    return hashlib.sha256(g.tobytes()).hexdigest()


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def diff_configs(expected: dict[str, Any], actual: dict[str, Any]) -> list[str]:
    """Human-readable differences ``"mpc.n_samples: certificate 300, controller 500"``."""
    a, b = _flatten(expected), _flatten(actual)
    lines = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key, "<missing>"), b.get(key, "<missing>")
        if _canonical({"v": va}) != _canonical({"v": vb}):
            lines.append(f"{key}: certificate {va!r}, controller {vb!r}")
    return lines


def _number(value: Any) -> float:
    """A float field of the JSON form (``"inf"`` / ``"-inf"`` strings included)."""
    if isinstance(value, str):
        return math.inf if value == "inf" else -math.inf
    return float(value)


def _check_numbers(data: dict[str, Any]) -> None:
    """Step 2 of the module docstring: the fields that can be recomputed or range-checked."""
    eps = _number(data["epsilon"])
    if not 0.0 < eps < 1.0:
        raise CertificateError(f"{_NAME}: epsilon must be in (0, 1), got {data['epsilon']!r}")
    failures, failed = data["failures"], data["failed"]
    if failures < 0 or failures != len(failed):
        raise CertificateError(f"{_NAME}: failures ({failures!r}) must equal the number of "
                               f"entries of failed ({len(failed)})")
    n_env = data["n_environments"]
    if n_env < 1 and not (n_env == 0 and failures > 0):
        raise CertificateError(f"{_NAME}: n_environments must be >= 1, got {n_env!r}")
    rank = data["rank"]
    if not 1 <= rank <= max(n_env, 1):
        raise CertificateError(f"{_NAME}: rank must be in 1..n_environments (= {n_env}), got "
                               f"{rank!r}")
    bound = _number(data["bound"])
    if not (math.isfinite(bound) and bound >= 0.0):
        raise CertificateError(f"{_NAME}: bound must be finite and >= 0, got {data['bound']!r}")
    conf = _number(data["confidence"])
    if not 0.0 <= conf <= 1.0:
        raise CertificateError(f"{_NAME}: confidence must be in [0, 1], got "
                               f"{data['confidence']!r}")
    expected = sample_size.confidence(n_env, eps, rank=rank) if n_env else 0.0
    if not math.isclose(conf, expected, rel_tol=CONFIDENCE_RTOL, abs_tol=0.0):
        form = "1 - (1 - epsilon)^R" if rank == 1 else "P[Bin(R, epsilon) >= rank]"
        raise CertificateError(
            f"{_NAME}: confidence {conf!r} does not match n_environments = {n_env}, epsilon = "
            f"{eps!r}, rank = {rank}: Theorem 3 gives {form} = {expected!r}")
    mpc = data["config"].get("mpc")
    n_p = mpc.get("n_samples", "<missing>") if isinstance(mpc, dict) else "<missing>"
    if isinstance(n_p, bool) or not isinstance(n_p, numbers.Integral) or \
            n_p != data["n_samples"]:
        raise CertificateError(f"{_NAME}: n_samples {data['n_samples']!r} does not match "
                               f"config.mpc.n_samples {n_p!r}")
    actual = config_hash(data["config"])
    if actual != data["config_hash"]:
        raise CertificateError(
            f"{_NAME}: config_hash does not match config (edited or corrupted): recorded "
            f"{data['config_hash'][:16]}..., config hashes to {actual[:16]}...")


@dataclass(frozen=True)
class FamilyTerms:
    """How certificates of one family speak: the ``units`` of their cost (hence of the bound)
    when ``config`` states none, and the ``recalibrate`` command that remakes one from its
    fields (a function of the certificate's dict)."""

    units: str
    recalibrate: Callable[[dict[str, Any]], str]


FAMILY_TERMS: dict[str, FamilyTerms] = {}
"""Family name -> its :class:`FamilyTerms`, registered by the family's own package (the arena's
by :mod:`nmpc_gap.arena.waypoint`); this module knows no robot."""


def register_family_terms(name: str, terms: FamilyTerms) -> None:
    """Register how certificates of family ``name`` state their units and recalibration."""
    FAMILY_TERMS[name] = terms


def _recalibrate_command(data: dict[str, Any]) -> str:
    terms = FAMILY_TERMS.get(data.get("family", ARENA_FAMILY))
    if terms is not None:
        return terms.recalibrate(data)
    return (f"nmpc-gap calibrate --family MODULE:ATTRIBUTE --environments "
            f"{data['n_environments'] + data['failures']} --samples {data['n_samples']} "
            f"--epsilon {_number(data['epsilon']):g} --seed {data['seed']} --out DIR")


def _read_gaps(path: Path, n_samples: int) -> np.ndarray:
    """The gaps of ``N_p = n_samples`` in ``gaps.npz`` (read without pickle)."""
    check_regular_file(path, _NAME, MAX_GAPS_BYTES)  # a FIFO would block np.load
    try:
        with np.load(path, allow_pickle=False) as z:
            n_values = np.asarray(z["n_samples"]).reshape(-1)
            gaps = np.asarray(z["gaps"], dtype=float)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is a refusal, with its cause
        raise CertificateError(f"{_NAME}: {path} cannot be read as the calibration's gaps "
                               f"without pickle ({type(exc).__name__}: {exc})") from None
    hits = np.flatnonzero(n_values == n_samples)
    if gaps.ndim != 2 or gaps.shape[0] != n_values.size or hits.size != 1:
        raise CertificateError(f"{_NAME}: {path} holds no gaps for n_samples = {n_samples} "
                               f"(its n_samples: {n_values.tolist()}, gaps shape {gaps.shape})")
    return gaps[int(hits[0])]


def _check_gaps(data: dict[str, Any], path: Path) -> None:
    """Step 3 of the module docstring."""
    row = _read_gaps(path, data["n_samples"])
    found = gaps_digest(row)
    if found != data["gaps_digest"]:
        raise CertificateError(
            f"{_NAME}: gaps_digest {data['gaps_digest'][:16] or '(none)'}... does not match the "
            f"gaps for n_samples = {data['n_samples']} in {path} ({found[:16]}...): the file "
            "was edited or belongs to another run")
    ok = row[np.isfinite(row)]
    if ok.size != data["n_environments"] or row.size != ok.size + data["failures"]:
        raise CertificateError(
            f"{_NAME}: n_environments {data['n_environments']} / failures {data['failures']} "
            f"do not match {path}: {ok.size} computed and {row.size - ok.size} missing gaps")
    rank = data["rank"]
    kth = float(np.sort(ok)[-rank]) if ok.size else 0.0
    if _number(data["bound"]) != kth:
        raise CertificateError(
            f"{_NAME}: bound {data['bound']!r} is not the rank-{rank} (largest = 1) gap of "
            f"{path}, which is {kth!r}")


@dataclass(frozen=True, eq=False)
class CalibrationCertificate(SerializableCertificate):
    """Theorem 3 for the percentile MPC: per-step gap <= ``bound`` w.p. ``1 - epsilon``.

    Attributes
    ----------
    bound : float
        ``Gamma*_R``: the ``rank``-th largest of the R per-environment gaps (metres of path).
    epsilon, confidence : float
        ``P[gap <= bound] >= 1 - epsilon`` holds with confidence ``confidence``
        (``1 - (1-epsilon)**R`` for rank 1).
    n_environments : int
        R, the number of sampled environments whose gaps were all computed.
    n_samples : int
        N_p of the controller the bound is for.
    rank : int
        Order statistic used for the bound (1 = the paper's maximum).
    config_hash : str
        SHA-256 of ``config``; the MPC compares it with its own.
    config : dict
        Controller settings, scene-distribution parameters and package version.
    states : str
        Where the problems were posed: ``"start"`` (the paper: start poses) or
        ``"closed_loop"`` (states met by the controller in closed loop).
    seed : int
        Root seed; environment ``i`` uses ``SeedSequence(seed).spawn(R)[i]``.
    package_version : str
    failures : int
        Environments whose gap could not be computed (a certificate with failures > 0 cannot be
        attached; it is kept only to report them).
    failed : list
        ``[index, reason]`` of each failure.
    gap_summary : dict
        Quantiles of the gaps (for reports; per-environment gaps live in ``gaps.npz``).
    reference : dict
        Reference-optimum quality figures (refinement improvements, IPOPT failures, dense check).
    timing : dict
        Wall-clock figures; not part of the certified content (see :meth:`content`).
    gaps_digest : str
        :func:`gaps_digest` of this N_p's row of ``gaps.npz`` ("" when made without gaps).
    signature : dict or None
        ``{"scheme", "key_id", "value"}`` over :attr:`digest` (:meth:`signed`), or None.
    family : str
        The problem family's name (:mod:`nmpc_gap.mpc.family`; ``"arena"``: the built-in one).
    family_identity : str
        SHA-256 of the canonical JSON of the family's ``identity()`` (of ``{}`` without one).
        Both family fields are written and digested only when not the arena's, so arena
        certificates are unchanged; a family's ``config`` repeats them under ``"family"``.

    The JSON form also carries ``digest`` (:attr:`digest`), checked on load.
    """

    bound: float
    epsilon: float
    confidence: float
    n_environments: int
    n_samples: int
    config_hash: str
    config: dict[str, Any]
    rank: int = 1
    states: str = "start"
    seed: int = 0
    package_version: str = ""
    failures: int = 0
    failed: list[Any] = field(default_factory=list)
    gap_summary: dict[str, Any] = field(default_factory=dict)
    reference: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, Any] = field(default_factory=dict)
    gaps_digest: str = ""
    signature: dict[str, Any] | None = None
    family: str = field(default=ARENA_FAMILY, metadata=NOT_SERIALISED)
    family_identity: str = field(default=EMPTY_IDENTITY, metadata=NOT_SERIALISED)

    KIND: ClassVar[str] = "nmpc_gap.CalibrationCertificate"
    SCHEMA_VERSION: ClassVar[int] = 2

    # ------------------------------------------------------------------ digest and JSON
    def _with_family(self, d: dict[str, Any]) -> dict[str, Any]:
        """``d`` with the family fields, unless they are the arena's (:data:`_FAMILY_DEFAULTS`)."""
        fam = {"family": self.family, "family_identity": self.family_identity}
        return d if fam == _FAMILY_DEFAULTS else {**d, **fam}

    def _digested(self) -> dict[str, Any]:
        d = self._with_family(super().to_dict())
        d.pop("timing")
        d.pop("signature")
        return d

    @property
    def digest(self) -> str:
        """SHA-256 of the canonical JSON of every field but ``timing`` and ``signature``."""
        text = json.dumps(to_jsonable(self._digested()), sort_keys=True,
                          separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON dict with ``kind``, ``schema_version`` and ``digest`` (the family fields
        only for a family other than the arena)."""
        d = self._with_family(super().to_dict())
        d["digest"] = self.digest
        return d

    def content(self) -> dict[str, Any]:
        """The certified content: the dict form without ``timing`` (equal across executors)."""
        d = self.to_dict()
        d.pop("timing")
        return d

    # ------------------------------------------------------------------ loading
    @classmethod
    def validate_dict(cls, data: Any) -> None:
        """Steps 1 and 2 of the module docstring (schema, recomputable fields)."""
        if isinstance(data, dict) and data.get("kind") == cls.KIND and \
                data.get("schema_version") == 1:
            probe = {**_NEW_IN_SCHEMA_2, **_FAMILY_DEFAULTS, **data,
                     "schema_version": cls.SCHEMA_VERSION}
            super().validate_dict(probe)
            _check_numbers(data)
            raise CertificateError(
                f"{_NAME}: written by nmpc-gap 0.1 (schema_version 1), which records no content "
                "digest, so an edit of its bound cannot be detected; it is not loaded. "
                f"Recalibrate: {_recalibrate_command(data)}")
        data = _with_family_defaults(data)
        super().validate_dict(data)
        digest = data.get("digest")
        if not isinstance(digest, str) or not _HEX64.fullmatch(digest):
            raise CertificateError(f"{_NAME}: field 'digest' must be a SHA-256 hex string, got "
                                   f"{digest!r:.80}")
        _check_numbers(data)
        _check_family_fields(data)

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, verify_key: KeySource | None = None,
                  gaps: str | os.PathLike[str] | None = None) -> CalibrationCertificate:
        """Load and check (module docstring); ``gaps``: a ``gaps.npz`` to check against."""
        data = _with_family_defaults(data)
        cls.validate_dict(data)
        if gaps is not None:
            _check_gaps(data, Path(gaps))
        cert = dataclasses.replace(super().from_dict(data), family=data["family"],
                                   family_identity=data["family_identity"])
        if cert.digest != data["digest"]:
            raise CertificateError(
                f"{_NAME}: digest mismatch: the recorded digest {data['digest'][:16]}... is not "
                f"that of the certificate's fields ({cert.digest[:16]}...): a field was edited "
                "or corrupted after the certificate was written")
        note_loaded(cert)  # a loaded certificate is untrusted until verified (mpc.trust)
        if verify_key is not None:
            cert.verify(verify_key)
        return cert

    @classmethod
    def from_json(cls, source: str | os.PathLike[str], *,
                  verify_key: KeySource | None = None) -> CalibrationCertificate:
        """Load from a JSON file (checked against ``gaps.npz`` beside it) or a JSON string."""
        key = None if verify_key is None else as_signing_key(verify_key)
        path = json_source_path(source)
        if path is None:
            return cls.from_dict(parse_json(str(source), _NAME), verify_key=key)
        data = read_json_file(path, _NAME)  # errors name the file (missing, directory, binary)
        beside = path.parent / GAPS_FILE
        try:
            return cls.from_dict(data, verify_key=key, gaps=beside if beside.exists() else None)
        except CertificateError as exc:
            raise type(exc)(f"{path}: {exc}") from None

    # ------------------------------------------------------------------ checks
    @classmethod
    def for_attach(cls, certificate: CalibrationCertificate | str | os.PathLike[str], *,
                   verify_key: KeySource | None = None,
                   require_signature: bool = False) -> CalibrationCertificate:
        """The certificate a controller's ``attach`` takes, checked: a path is loaded with
        :meth:`from_json`, an object gets :meth:`check_consistent` (and :meth:`verify` with
        ``verify_key``); either must then pass :meth:`check_usable`. A loaded certificate
        whose signature did not verify under a key is warned about, or refused with
        ``require_signature`` (:mod:`nmpc_gap.mpc.trust`)."""
        if isinstance(certificate, CalibrationCertificate):
            cert = certificate
            cert.check_consistent()
            if verify_key is not None:
                cert.verify(verify_key)
        else:
            cert = cls.from_json(certificate, verify_key=verify_key)
        cert.check_usable()
        check_trust(cert, require_signature=require_signature, stacklevel=4)
        return cert

    def check_consistent(self) -> None:
        """Steps 1-2 on this object (for certificates built or edited in memory)."""
        type(self).validate_dict(self.to_dict())

    def check_usable(self) -> None:
        """Raise unless every environment's gap was computed and the reference passed its
        quality check (:meth:`reference_check_failure`)."""
        if self.failures:
            raise CertificateError(
                f"certificate has {self.failures} failed environment(s) (first: "
                f"{self.failed[:3]}); a bound with missing gaps is not a certificate"
            )
        failure = self.reference_check_failure()
        if failure is not None:
            raise CertificateError(failure)

    def reference_check_failure(self) -> str | None:
        """Why the reference failed its check, or None. The check (``reference["dense_check"]``)
        searched again, independently, on ``n_checked`` environments; its values entered the
        gaps, but a reference it beat (by more than ``threshold``) in ``k >= 1`` of them, with
        the Clopper-Pearson 95 % upper limit of the share ``k / n_checked`` above
        ``target_fraction``, is shown to miss optima in the environments nobody checked: the
        bound would be optimistic, so the certificate is refused for use."""
        dc = self.reference.get("dense_check") if isinstance(self.reference, dict) else None
        if not isinstance(dc, dict):
            return None
        k, n = dc.get("beaten_count"), dc.get("n_checked")
        upper, target = dc.get("beaten_fraction_upper95"), dc.get("target_fraction")
        if not (isinstance(k, int) and isinstance(n, int) and k >= 1 and n >= 1
                and isinstance(upper, (int, float)) and isinstance(target, (int, float))):
            return None
        if upper <= target:
            return None
        return (f"the reference failed its check: an independent search beat it by more than "
                f"{dc.get('threshold')} {self.units} in {k} of {n} checked environments "
                f"({100 * k / n:.3g} %, 95 % upper limit {100 * upper:.3g} % > target "
                f"{100 * target:.3g} %), so the reference misses optima and the bound would be "
                "optimistic; recalibrate with a stronger reference (calibrate(..., "
                "reference=...), --reference, a larger reference budget) or check more "
                "environments (dense_check=...) to show the share is below the target")

    def check_matches(self, config: dict[str, Any]) -> None:
        """Raise :class:`CertificateMismatchError` naming the differing fields."""
        if config_hash(config) != self.config_hash:
            diffs = diff_configs(self.config, config)
            raise CertificateMismatchError(
                "certificate was made for another configuration; differing fields: "
                + ("; ".join(diffs) if diffs else "(hash differs)")
                + ". Its bound does not hold for this one (e.g. another dt): recalibrate "
                "(nmpc-gap calibrate) with this configuration"
            )

    # ------------------------------------------------------------------ signatures
    def signed(self, key: KeySource) -> CalibrationCertificate:
        """This certificate with a signature of its :attr:`digest` by ``key``."""
        return dataclasses.replace(self, signature=sign_digest(self.digest,
                                                               as_signing_key(key)))

    def verify(self, key: KeySource) -> None:
        """Raise :class:`CertificateError` unless signed and the signature verifies."""
        k = as_signing_key(key)
        if self.signature is None:
            raise CertificateError(f"certificate is not signed, but a verify key ({k.source}) "
                                   "was given: refused")
        verify_digest(self.digest, self.signature, k)
        note_verified(self)

    @property
    def records_family(self) -> bool:
        """Whether the certificate names a family of its own (family fields other than the
        schema's defaults, which every controller preset's certificate has)."""
        return (self.family, self.family_identity) != (_FAMILY_DEFAULTS["family"],
                                                       _FAMILY_DEFAULTS["family_identity"])

    @property
    def units(self) -> str:
        """Units of the cost, hence of ``bound`` and the gaps: ``config["units"]`` where the
        family states them (:func:`nmpc_gap.mpc.family.family_config`), else the registered
        :class:`FamilyTerms` of the family (the arena's: ``"m"``, a path length), else
        ``"cost"``."""
        stated = self.config.get("units")
        if isinstance(stated, str) and stated:
            return stated
        terms = FAMILY_TERMS.get(self.family)
        return "cost" if terms is None else terms.units

    def summary(self) -> str:
        """A few readable lines."""
        signed = "unsigned" if self.signature is None else \
            f"signed {self.signature.get('scheme')} key {self.signature.get('key_id')}"
        return (
            f"per-step optimality gap <= {self.bound:.4g} {self.units} with probability >= "
            f"{1 - self.epsilon:.4g} at confidence {self.confidence:.4g}\n"
            f"  R = {self.n_environments} environments ({self.states} states), N_p = "
            f"{self.n_samples}, rank {self.rank}, failures {self.failures}\n"
            f"  config {self.config_hash[:12]}, nmpc-gap {self.package_version}, seed {self.seed}, "
            f"digest {self.digest[:12]} ({signed})"
        )
