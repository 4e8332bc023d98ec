"""Signatures of calibration certificates: HMAC-SHA256 (standard library) or Ed25519.

A certificate's content digest (:attr:`CalibrationCertificate.digest`) catches mistakes and
partial edits, but anyone can recompute it after a deliberate edit. A signature over the digest
cannot be recomputed without the key. Two schemes, chosen by the key file:

* **HMAC-SHA256** — a shared secret; the file holds the raw bytes, or their hex form (the
  whole file, stripped, is hex of even length >= 32: ``python -c "import secrets;
  print(secrets.token_hex(32))" > key.hex``). The same file signs and verifies, so whoever can
  verify can also sign.
* **Ed25519** — a PEM private key signs (``openssl genpkey -algorithm ed25519 -out key.pem``),
  its PEM public key verifies (``openssl pkey -in key.pem -pubout -out key.pub.pem``); needs the
  ``cryptography`` package (``pip install "nmpc-gap[sign]"``), imported only here.

The verifier's key, never the certificate, chooses the scheme: a certificate signed with the
other scheme is refused.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import string
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nmpc_gap.certify.records import CertificateError

__all__ = [
    "HMAC_SHA256",
    "ED25519",
    "MIN_HMAC_KEY_BYTES",
    "KeyFileError",
    "SigningKey",
    "load_signing_key",
    "as_signing_key",
    "sign_digest",
    "verify_digest",
]

HMAC_SHA256 = "hmac-sha256"
ED25519 = "ed25519"
MIN_HMAC_KEY_BYTES = 16
"""Shortest accepted HMAC secret (32 random bytes are recommended)."""

_MESSAGE_PREFIX = b"nmpc-gap.CalibrationCertificate.digest:"
_HEX = set(string.hexdigits.encode())


class KeyFileError(ValueError):
    """A key file cannot be used (unreadable, too short, not Ed25519, encrypted...)."""


@dataclass(frozen=True, eq=False)
class SigningKey:
    """A loaded key: an HMAC secret, an Ed25519 private key, or an Ed25519 public key.

    Attributes
    ----------
    scheme : str
        ``"hmac-sha256"`` or ``"ed25519"``.
    source : str
        Where the key came from (for messages).
    """

    scheme: str
    source: str
    secret: bytes = field(default=b"", repr=False)
    private: Any = field(default=None, repr=False)
    public: Any = field(default=None, repr=False)

    @classmethod
    def hmac(cls, secret: bytes, source: str = "<bytes>") -> SigningKey:
        """An HMAC-SHA256 key from its secret bytes."""
        if not isinstance(secret, bytes):
            raise TypeError(f"secret must be bytes, got {type(secret).__name__}")
        if len(secret) < MIN_HMAC_KEY_BYTES:
            raise KeyFileError(f"HMAC key {source} is {len(secret)} bytes; use at least "
                               f"{MIN_HMAC_KEY_BYTES} (e.g. 32 random bytes)")
        return cls(scheme=HMAC_SHA256, source=source, secret=secret)

    @property
    def can_sign(self) -> bool:
        """False for an Ed25519 public key (it only verifies)."""
        return self.scheme == HMAC_SHA256 or self.private is not None

    @property
    def key_id(self) -> str:
        """A short fingerprint recorded with a signature (reveals nothing usable of a secret)."""
        if self.scheme == HMAC_SHA256:
            material = b"nmpc-gap hmac key id\0" + self.secret
        else:
            from cryptography.hazmat.primitives import serialization

            material = self.public.public_bytes(serialization.Encoding.Raw,
                                                serialization.PublicFormat.Raw)
        return hashlib.sha256(material).hexdigest()[:16]


def _ed25519_from_pem(data: bytes, source: str) -> SigningKey:
    try:
        from cryptography.hazmat.primitives import serialization
        from cryptography.hazmat.primitives.asymmetric import ed25519
    except ImportError:
        raise KeyFileError(f"{source} is a PEM key: Ed25519 needs the cryptography package "
                           "(pip install \"nmpc-gap[sign]\")") from None
    try:
        if b"PRIVATE KEY" in data.split(b"\n", 1)[0]:
            key: Any = serialization.load_pem_private_key(data, password=None)
        else:
            key = serialization.load_pem_public_key(data)
    except (ValueError, TypeError) as exc:
        raise KeyFileError(f"{source}: not a usable PEM key ({exc}); encrypted keys are not "
                           "supported") from None
    if isinstance(key, ed25519.Ed25519PrivateKey):
        return SigningKey(scheme=ED25519, source=source, private=key, public=key.public_key())
    if isinstance(key, ed25519.Ed25519PublicKey):
        return SigningKey(scheme=ED25519, source=source, public=key)
    raise KeyFileError(f"{source}: only Ed25519 PEM keys are supported, got "
                       f"{type(key).__name__}")


def load_signing_key(path: str | os.PathLike[str]) -> SigningKey:
    """Read a key file: PEM -> Ed25519; otherwise an HMAC secret (hex text or raw bytes)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise KeyFileError(f"key file {p}: {exc.strerror or exc}") from None
    if data.lstrip().startswith(b"-----BEGIN"):
        return _ed25519_from_pem(data.strip() + b"\n", str(p))
    text = data.strip()
    if len(text) >= 2 * MIN_HMAC_KEY_BYTES and len(text) % 2 == 0 and set(text) <= _HEX:
        return SigningKey.hmac(bytes.fromhex(text.decode()), str(p))
    return SigningKey.hmac(data, str(p))


def as_signing_key(key: SigningKey | bytes | str | os.PathLike[str]) -> SigningKey:
    """``key`` itself, an HMAC key from secret bytes, or the key in the file at that path."""
    if isinstance(key, SigningKey):
        return key
    if isinstance(key, bytes):
        return SigningKey.hmac(key)
    if isinstance(key, (str, os.PathLike)):
        return load_signing_key(key)
    raise TypeError(f"a key must be a SigningKey, bytes or a key file path, got "
                    f"{type(key).__name__}")


def _message(digest: str) -> bytes:
    return _MESSAGE_PREFIX + digest.encode("ascii")


def sign_digest(digest: str, key: SigningKey) -> dict[str, str]:
    """``{"scheme", "key_id", "value"}``: the signature of a certificate's content digest."""
    if not key.can_sign:
        raise KeyFileError(f"{key.source} is an Ed25519 public key: it verifies, it cannot "
                           "sign (sign with the private key)")
    if key.scheme == HMAC_SHA256:
        value = hmac.new(key.secret, _message(digest), hashlib.sha256).hexdigest()
    else:
        value = key.private.sign(_message(digest)).hex()
    return {"scheme": key.scheme, "key_id": key.key_id, "value": value}


def verify_digest(digest: str, signature: Any, key: SigningKey) -> None:
    """Raise :class:`CertificateError` unless ``signature`` signs ``digest`` under ``key``."""
    if not isinstance(signature, dict) or not {"scheme", "value"} <= set(signature):
        raise CertificateError(f"certificate signature is malformed: {signature!r:.120}")
    scheme, value = signature["scheme"], signature["value"]
    if scheme != key.scheme:
        raise CertificateError(f"certificate is signed with {scheme!r}, but the verify key "
                               f"{key.source} is an {key.scheme} key: refused")
    try:
        raw = bytes.fromhex(value)
    except (TypeError, ValueError):
        raise CertificateError(f"certificate signature value is not hex: {value!r:.80}") from None
    if key.scheme == HMAC_SHA256:
        expected = hmac.new(key.secret, _message(digest), hashlib.sha256).digest()
        ok = hmac.compare_digest(expected, raw)
    else:
        from cryptography.exceptions import InvalidSignature

        try:
            key.public.verify(raw, _message(digest))
            ok = True
        except InvalidSignature:
            ok = False
    if not ok:
        raise CertificateError(
            f"certificate signature does not verify with key {key.source} (key id "
            f"{key.key_id}; the certificate names key id {signature.get('key_id')!r}): it was "
            "edited after signing or signed with another key; refused")
