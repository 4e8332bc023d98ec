"""Trust policy for certificates loaded from files: a certificate is a controller artefact.

``from_certificate`` builds the controller from a certificate's ``config`` (barrier margin,
radii, N_p, line-of-sight rule...). The content digest and ``gaps.npz`` catch mistakes, but
anyone can edit ``config`` and recompute both hashes; only a signature checked with a key binds
the configuration to whoever made the calibration. So a certificate *loaded* (``from_dict`` /
``from_json``) and then attached without its signature having verified under a key is
untrusted: :func:`check_trust` warns (:class:`UntrustedCertificateWarning`), or, with
``require_signature=True``, refuses it. A certificate made in this process (``calibrate``) or
built in memory is the caller's own and is not warned about.
"""

from __future__ import annotations

import warnings
import weakref
from typing import Any

from nmpc_gap.certify.records import CertificateError

__all__ = ["UntrustedCertificateWarning", "note_loaded", "note_verified", "untrusted_reason",
           "check_trust"]


class UntrustedCertificateWarning(UserWarning):
    """A loaded certificate configures a controller without a verified signature."""


_LOADED: weakref.WeakSet[Any] = weakref.WeakSet()
_VERIFIED: weakref.WeakKeyDictionary[Any, str] = weakref.WeakKeyDictionary()


def note_loaded(cert: Any) -> None:
    """Record that ``cert`` was read from a file or dict (not made in this process)."""
    _LOADED.add(cert)


def note_verified(cert: Any) -> None:
    """Record that ``cert``'s signature verified under a key (for its current digest)."""
    _VERIFIED[cert] = cert.digest


def untrusted_reason(cert: Any) -> str | None:
    """Why ``cert`` is untrusted (unsigned / signed but not verified), None if it is not."""
    if cert not in _LOADED:
        return None
    if _VERIFIED.get(cert) == cert.digest:
        return None
    if cert.signature is None:
        return "the certificate is unsigned"
    return (f"the certificate is signed ({cert.signature.get('scheme')!s:.20} key id "
            f"{cert.signature.get('key_id')!s:.20}) but was loaded without a verify key, so the "
            "signature was not checked")


def check_trust(cert: Any, *, require_signature: bool = False, stacklevel: int = 3) -> None:
    """Warn (or, with ``require_signature``, raise :class:`CertificateError`) when a loaded
    ``cert`` about to configure a controller has no verified signature."""
    if not isinstance(require_signature, bool):
        raise TypeError(f"require_signature must be True or False, got {require_signature!r}")
    reason = untrusted_reason(cert)
    if reason is None:
        return
    if require_signature:
        raise CertificateError(f"require_signature: {reason}; refused (pass verify_key= the "
                               "key that signed it)")
    warnings.warn(f"{reason}: its config (barrier margin, radii, N_p...) configures the "
                  "controller and anyone can edit it and recompute its hashes; verify it with a "
                  "key (verify_key=) or refuse such files with require_signature=True",
                  UntrustedCertificateWarning, stacklevel=stacklevel)
