"""Signatures of calibration certificates: Ed25519 or HMAC-SHA256 (standard library).

A certificate's content digest (:attr:`CalibrationCertificate.digest`) catches mistakes and
partial edits, but anyone can recompute it after a deliberate edit. A signature over the digest
cannot be recomputed without the key. Two schemes; a key's *type*, never a guess, decides:

* **Ed25519** — a private key signs (``openssl genpkey -algorithm ed25519 -out key.pem``), its
  public key verifies (``openssl pkey -in key.pem -pubout -out key.pub.pem``). Keys are parsed
  with the ``cryptography`` package's loaders (``pip install "nmpc-gap[sign]"``): PEM (a
  UTF-8 byte-order mark and the ``Bag Attributes`` lines that PKCS#12 exports put before the
  block are skipped), DER, and OpenSSH (``ssh-ed25519 AAAA...`` / ``-----BEGIN OPENSSH PRIVATE
  KEY-----``). Material that parses as a public key is only ever a verify key; a key of another
  algorithm, an encrypted key or a file holding several PEM blocks is refused.
* **HMAC-SHA256** — a shared secret, only from an explicit form: a file ``hmac:<hex>`` or a file
  that is all hex (stripped), at least :data:`MIN_HMAC_KEY_BYTES` bytes either way
  (``python -c "import secrets; print('hmac:' + secrets.token_hex(32))" > key.hmac``), or
  :meth:`SigningKey.hmac` in Python. Arbitrary bytes (a README, a DER public key, a PEM with a
  BOM) are never an HMAC secret: such a "secret" could be known to every holder of a public key.
  The same secret signs and verifies, so whoever can verify can also sign.

The verifier's key, never the certificate, chooses the scheme: a certificate signed with the
other scheme is refused. ``scheme=`` (:func:`load_signing_key`, :func:`as_signing_key`) pins the
scheme a caller expects, refusing a key of the other one. Key files are read as regular files
only, at most :data:`MAX_KEY_FILE_BYTES` (a FIFO or ``/dev/zero`` is refused without blocking).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import re
import string
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nmpc_gap.certify.records import CertificateError, read_regular_file

__all__ = [
    "HMAC_SHA256",
    "ED25519",
    "MIN_HMAC_KEY_BYTES",
    "MAX_KEY_FILE_BYTES",
    "SCHEMES",
    "KeyFileError",
    "SigningKey",
    "load_signing_key",
    "as_signing_key",
    "parse_key",
    "sign_digest",
    "verify_digest",
]

HMAC_SHA256 = "hmac-sha256"
ED25519 = "ed25519"
SCHEMES = (ED25519, HMAC_SHA256)
MIN_HMAC_KEY_BYTES = 32
"""Shortest accepted HMAC secret (32 random bytes: 64 hex digits)."""
MAX_KEY_FILE_BYTES = 64 * 1024
"""Largest key file read (an Ed25519 PEM is ~120 bytes, an OpenSSH private key ~400)."""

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


_BOM = b"\xef\xbb\xbf"
_PEM_LINE = re.compile(rb"(?m)^-----BEGIN ")  # a PEM block starts a line
_HMAC_PREFIX = b"hmac:"
_NOT_A_KEY = ("is not a key: expected an Ed25519 key (PEM, DER or OpenSSH) or an HMAC secret in "
              "an explicit form (a file 'hmac:<hex>' or all hex, >= "
              f"{MIN_HMAC_KEY_BYTES} bytes)")


def _crypto() -> tuple[Any, Any]:
    try:
        from cryptography.hazmat.primitives import serialization
        from cryptography.hazmat.primitives.asymmetric import ed25519
    except ImportError:  # pragma: no cover - cryptography is a core dependency
        raise KeyFileError("Ed25519 keys need the cryptography package "
                           "(pip install \"nmpc-gap[sign]\")") from None
    return serialization, ed25519


def _hex_secret(text: bytes, source: str) -> SigningKey:
    body = re.sub(rb"\s+", b"", text)
    if not body or len(body) % 2 or not set(body) <= _HEX:
        raise KeyFileError(f"HMAC key {source}: after 'hmac:' expected an even number of hex "
                           "digits")
    return SigningKey.hmac(bytes.fromhex(body.decode()), source)


def _from_key_object(key: Any, source: str, ed25519: Any) -> SigningKey:
    if isinstance(key, ed25519.Ed25519PrivateKey):
        return SigningKey(scheme=ED25519, source=source, private=key, public=key.public_key())
    if isinstance(key, ed25519.Ed25519PublicKey):
        return SigningKey(scheme=ED25519, source=source, public=key)
    raise KeyFileError(f"{source}: only Ed25519 keys are supported, got {type(key).__name__}")


def _parse_pem(data: bytes, source: str) -> Any:
    serialization, _ = _crypto()
    starts = [m.start() for m in _PEM_LINE.finditer(data)]
    if len(starts) != 1:
        raise KeyFileError(f"{source}: holds {len(starts)} PEM blocks; give a file with "
                           "exactly one key")
    block = data[starts[0]:]
    label = block.split(b"\n", 1)[0]
    if b"OPENSSH PRIVATE KEY" in label:
        return serialization.load_ssh_private_key(block, password=None)
    if b"PRIVATE KEY" in label:
        return serialization.load_pem_private_key(block, password=None)
    if b"PUBLIC KEY" in label:
        return serialization.load_pem_public_key(block)
    raise KeyFileError(f"{source}: a PEM block {label.decode(errors='replace')!r:.60} is no "
                       "private or public key")


def parse_key(data: bytes, source: str = "<bytes>") -> SigningKey:
    """A key from its bytes, by type (module docstring); anything else raises KeyFileError."""
    if not isinstance(data, bytes):
        raise TypeError(f"key material must be bytes, got {type(data).__name__}")
    body = data[len(_BOM):] if data.startswith(_BOM) else data
    stripped = body.strip()
    if stripped.startswith(_HMAC_PREFIX):
        return _hex_secret(stripped[len(_HMAC_PREFIX):], source)
    if stripped and set(stripped) <= _HEX:
        if len(stripped) % 2 == 0 and len(stripped) >= 2 * MIN_HMAC_KEY_BYTES:
            return SigningKey.hmac(bytes.fromhex(stripped.decode()), source)
        raise KeyFileError(f"HMAC key {source} is {len(stripped) / 2:g} bytes of hex; use at "
                           f"least {MIN_HMAC_KEY_BYTES} (64 hex digits)")
    serialization, ed25519 = _crypto()
    try:
        if _PEM_LINE.search(body):
            key = _parse_pem(body, source)
        elif stripped.startswith((b"ssh-", b"ecdsa-", b"sk-")):
            key = serialization.load_ssh_public_key(stripped.split(b"\n", 1)[0])
        else:
            key = _parse_der(body, serialization)
            if key is None:
                raise KeyFileError(f"{source} {_NOT_A_KEY}")
    except KeyFileError:
        raise
    except TypeError as exc:  # encrypted without a password
        raise KeyFileError(f"{source}: not a usable key ({exc}); encrypted keys are not "
                           "supported") from None
    except Exception as exc:  # noqa: BLE001 - the loaders raise ValueError / UnsupportedAlgorithm
        raise KeyFileError(f"{source}: not a usable key ({type(exc).__name__}: {exc})") from None
    return _from_key_object(key, source, ed25519)


def _parse_der(data: bytes, serialization: Any) -> Any:
    """A DER private or public key, or None when the bytes are neither."""
    if not data.startswith(b"\x30"):  # a DER key is an ASN.1 SEQUENCE
        return None
    for load in (lambda: serialization.load_der_private_key(data, password=None),
                 lambda: serialization.load_der_public_key(data)):
        try:
            return load()
        except TypeError:
            raise
        except Exception:  # noqa: BLE001 - not this form
            continue
    return None


def _check_scheme(key: SigningKey, scheme: str | None) -> SigningKey:
    if scheme is not None:
        if scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {SCHEMES}, got {scheme!r}")
        if key.scheme != scheme:
            raise KeyFileError(f"{key.source} is an {key.scheme} key, but an {scheme} key is "
                               "expected: refused")
    return key


def load_signing_key(path: str | os.PathLike[str], *, scheme: str | None = None) -> SigningKey:
    """Read a key file (a regular file of at most :data:`MAX_KEY_FILE_BYTES`): an Ed25519 key
    by its type, or an explicit HMAC secret (module docstring); ``scheme``: the one expected."""
    p = Path(path)
    try:
        data = read_regular_file(p, "key file", MAX_KEY_FILE_BYTES)
    except OSError as exc:
        raise KeyFileError(str(exc)) from None
    except ValueError as exc:
        raise KeyFileError(str(exc)) from None
    return _check_scheme(parse_key(data, str(p)), scheme)


def as_signing_key(key: SigningKey | bytes | str | os.PathLike[str], *,
                   scheme: str | None = None) -> SigningKey:
    """``key`` itself, the key in those bytes (parsed as a file's contents: never raw bytes as
    an HMAC secret; use :meth:`SigningKey.hmac` for that), or the key in the file at that path.
    ``scheme``: the scheme expected (another is refused)."""
    if isinstance(key, SigningKey):
        return _check_scheme(key, scheme)
    if isinstance(key, bytes):
        if len(key) > MAX_KEY_FILE_BYTES:
            raise KeyFileError(f"key bytes: {len(key)} bytes, more than the "
                               f"{MAX_KEY_FILE_BYTES} accepted")
        return _check_scheme(parse_key(key), scheme)
    if isinstance(key, (str, os.PathLike)):
        return load_signing_key(key, scheme=scheme)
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
