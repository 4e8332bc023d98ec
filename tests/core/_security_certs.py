"""Helpers of the security tests (issue 25): a certificate made without a calibration, the
public/private Ed25519 keys in every form, the forged certificate of the key-confusion attack."""

from __future__ import annotations

import dataclasses
import hashlib
import hmac
import json
from pathlib import Path

from nmpc_gap._version import __version__
from nmpc_gap.arena.waypoint import PercentileMPC
from nmpc_gap.mpc.certificate import CalibrationCertificate, config_hash

MESSAGE_PREFIX = b"nmpc-gap.CalibrationCertificate.digest:"
"""What a signature signs, before the digest (nmpc_gap.mpc.signing)."""
PUBLIC_FORMS = ("pem", "der", "openssh", "bompem", "bagpem")


def make_certificate(bound: float = 0.05, *, seed: int = 0, r: int = 30, eps: float = 0.1,
                     n_samples: int = 300) -> CalibrationCertificate:
    """A self-consistent certificate for a default PercentileMPC (no gaps.npz)."""
    from nmpc_gap.arena.waypoint import MPCConfig

    cfg = PercentileMPC(config=MPCConfig(n_samples=n_samples)).configuration()
    return CalibrationCertificate(
        bound=bound, epsilon=eps, confidence=1.0 - (1.0 - eps) ** r, n_environments=r,
        n_samples=cfg["mpc"]["n_samples"], config_hash=config_hash(cfg), config=cfg, seed=seed,
        package_version=__version__)


def write(directory: Path, data: dict | str, name: str = "certificate_np300.json") -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    p = directory / name
    p.write_text(data if isinstance(data, str) else json.dumps(data, indent=2))
    return p


def key_files(directory: Path) -> dict[str, Path]:
    """A fresh Ed25519 key pair in every form: ``pub.<form>``, ``priv.<pem|der|openssh>``."""
    from cryptography.hazmat.primitives import serialization as s
    from cryptography.hazmat.primitives.asymmetric import ed25519

    directory.mkdir(parents=True, exist_ok=True)
    priv = ed25519.Ed25519PrivateKey.generate()
    pub = priv.public_key()
    pem = pub.public_bytes(s.Encoding.PEM, s.PublicFormat.SubjectPublicKeyInfo)
    blobs = {
        "pub.pem": pem,
        "pub.der": pub.public_bytes(s.Encoding.DER, s.PublicFormat.SubjectPublicKeyInfo),
        "pub.openssh": pub.public_bytes(s.Encoding.OpenSSH, s.PublicFormat.OpenSSH)
        + b" test@host\n",
        "pub.bompem": b"\xef\xbb\xbf" + pem,
        "pub.bagpem": b"Bag Attributes\n    localKeyID: 01 02 03\n" + pem,
        "priv.pem": priv.private_bytes(s.Encoding.PEM, s.PrivateFormat.PKCS8,
                                       s.NoEncryption()),
        "priv.der": priv.private_bytes(s.Encoding.DER, s.PrivateFormat.PKCS8,
                                       s.NoEncryption()),
        "priv.openssh": priv.private_bytes(s.Encoding.PEM, s.PrivateFormat.OpenSSH,
                                           s.NoEncryption()),
    }
    out = {}
    for name, blob in blobs.items():
        (directory / name).write_bytes(blob)
        out[name] = directory / name
    return out


def hmac_forged(cert: CalibrationCertificate, secret: bytes) -> dict:
    """The attack of issue 25 finding 1: bound 0, digest recomputed, HMAC-signed with
    ``secret`` (bytes every holder of a public key knows)."""
    forged = dataclasses.replace(cert, bound=0.0, signature=None)
    d = forged.to_dict()
    mac = hmac.new(secret, MESSAGE_PREFIX + forged.digest.encode(), hashlib.sha256).hexdigest()
    d["signature"] = {"scheme": "hmac-sha256", "key_id": "0" * 16, "value": mac}
    return d
