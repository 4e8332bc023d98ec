"""Keys are what they say (issue 25, finding 1): parsed by type with ``cryptography``, a public
key only ever verifies, an HMAC secret only from an explicit form, every loader refuses the
key-confusion attack with a DER, OpenSSH, BOM-PEM, Bag-Attributes PEM or bytes public key."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from _security_certs import PUBLIC_FORMS, hmac_forged, key_files, make_certificate, write

from nmpc_gap.arena.waypoint import PercentileMPC
from nmpc_gap.certify.records import CertificateError
from nmpc_gap.commands.main import main
from nmpc_gap.mpc.certificate import CalibrationCertificate
from nmpc_gap.mpc.signing import (
    ED25519,
    HMAC_SHA256,
    MAX_KEY_FILE_BYTES,
    KeyFileError,
    SigningKey,
    as_signing_key,
    load_signing_key,
)

README = Path(__file__).resolve().parents[2] / "README.md"


@pytest.fixture(scope="module")
def keys(tmp_path_factory) -> dict[str, Path]:
    return key_files(tmp_path_factory.mktemp("keys"))


@pytest.mark.parametrize("form", PUBLIC_FORMS)
def test_every_public_form_is_an_ed25519_verify_key(keys, form):
    key = load_signing_key(keys[f"pub.{form}"])
    assert key.scheme == ED25519 and not key.can_sign
    assert key.key_id == load_signing_key(keys["priv.pem"]).key_id  # the same key
    from_bytes = as_signing_key(keys[f"pub.{form}"].read_bytes())
    assert from_bytes.scheme == ED25519 and from_bytes.key_id == key.key_id


@pytest.mark.parametrize("form", ["pem", "der", "openssh"])
def test_every_private_form_signs_ed25519(keys, form):
    key = load_signing_key(keys[f"priv.{form}"])
    assert key.scheme == ED25519 and key.can_sign


def _loaders(path: Path, key):
    cert_obj = CalibrationCertificate.from_dict(__import__("json").loads(path.read_text()))
    return {
        "from_json": lambda: CalibrationCertificate.from_json(path, verify_key=key),
        "from_certificate": lambda: PercentileMPC.from_certificate(path, verify_key=key),
        "attach(path)": lambda: PercentileMPC().attach(path, verify_key=key),
        "attach(object)": lambda: PercentileMPC().attach(cert_obj, verify_key=key),
        "validate": lambda: __import__("nmpc_gap.calibration", fromlist=["validate"]).validate(
            path, 1, verify_key=key, progress=False, workers=1),
        "build_controller": lambda: __import__(
            "nmpc_gap.envs.simulation", fromlist=["build_controller"]).build_controller(
                None, path, {}, verify_key=key),
    }


@pytest.mark.parametrize("form", [*PUBLIC_FORMS, "bytes"])
def test_key_confusion_attack_is_refused_by_every_loader(keys, tmp_path, form):
    """A bound-0 certificate HMAC-signed with the public key's bytes (what the old loader took
    as the "secret") is refused: the public key is an Ed25519 key, the scheme differs."""
    raw = keys[f"pub.{'pem' if form == 'bytes' else form}"].read_bytes()
    path = write(tmp_path / "forged", hmac_forged(make_certificate(), raw))
    key = raw if form == "bytes" else keys[f"pub.{form}"]
    for name, load in _loaders(path, key).items():
        with pytest.raises(CertificateError, match="signed with 'hmac-sha256'.*ed25519 key"):
            load()
        assert name  # every loader refused
    if form != "bytes":
        for argv in (["simulate", "--episodes", "1", "--max-steps", "2", "--no-progress",
                      "--certificate", str(path), "--verify-key", str(key)],
                     ["validate", str(path), "--environments", "1", "--workers", "1",
                      "--no-progress", "--out", str(tmp_path / "v"), "--verify-key", str(key)]):
            assert main(argv) == 2


@pytest.mark.parametrize("form", PUBLIC_FORMS)
def test_a_genuine_signature_verifies_with_every_public_form(keys, tmp_path, form):
    cert = make_certificate().signed(keys["priv.pem"])
    path = write(tmp_path / "s", cert.to_dict())
    assert CalibrationCertificate.from_json(path, verify_key=keys[f"pub.{form}"]).bound == 0.05
    assert PercentileMPC.from_certificate(path, verify_key=keys[f"pub.{form}"]).certificate
    # the private key in DER or OpenSSH form signs the same way
    for priv in ("priv.der", "priv.openssh"):
        again = make_certificate().signed(keys[priv])
        assert again.signature["scheme"] == ED25519
        CalibrationCertificate.from_json(write(tmp_path / priv, again.to_dict()),
                                         verify_key=keys[f"pub.{form}"])


def test_hmac_only_from_an_explicit_form(tmp_path):
    secret = os.urandom(32)
    (tmp_path / "k.hmac").write_text("hmac:" + secret.hex() + "\n")
    (tmp_path / "k.hex").write_text(secret.hex())
    for name in ("k.hmac", "k.hex"):
        key = load_signing_key(tmp_path / name)
        assert key.scheme == HMAC_SHA256 and key.secret == secret
    assert as_signing_key(b"hmac:" + secret.hex().encode()).secret == secret
    assert SigningKey.hmac(secret).scheme == HMAC_SHA256  # the Python API for raw secrets
    (tmp_path / "raw.bin").write_bytes(secret + b"\x01" * 8)  # raw bytes: never a secret
    with pytest.raises(KeyFileError, match="is not a key"):
        load_signing_key(tmp_path / "raw.bin")
    with pytest.raises(KeyFileError, match="is not a key"):
        as_signing_key(secret + b"\x01" * 8)
    with pytest.raises(KeyFileError, match="is not a key"):
        load_signing_key(README)
    (tmp_path / "short.hex").write_text("ab" * 16)
    with pytest.raises(KeyFileError, match="16 bytes of hex; use at least 32"):
        load_signing_key(tmp_path / "short.hex")
    (tmp_path / "bad.hmac").write_text("hmac:xyz")
    with pytest.raises(KeyFileError, match="hex digits"):
        load_signing_key(tmp_path / "bad.hmac")


def test_the_expected_scheme_can_be_pinned(keys, tmp_path):
    (tmp_path / "k.hex").write_text("ab" * 32)
    with pytest.raises(KeyFileError, match="is an hmac-sha256 key, but an ed25519 key"):
        load_signing_key(tmp_path / "k.hex", scheme=ED25519)
    assert as_signing_key(keys["pub.der"], scheme=ED25519).scheme == ED25519
    with pytest.raises(ValueError, match="scheme must be one of"):
        as_signing_key(keys["pub.der"], scheme="rsa")


def test_other_algorithms_encrypted_and_multi_block_keys_are_refused(keys, tmp_path):
    from cryptography.hazmat.primitives import serialization as s
    from cryptography.hazmat.primitives.asymmetric import ec, ed25519

    ec_key = ec.generate_private_key(ec.SECP256R1())
    (tmp_path / "ec.pem").write_bytes(ec_key.private_bytes(
        s.Encoding.PEM, s.PrivateFormat.PKCS8, s.NoEncryption()))
    (tmp_path / "ec.der").write_bytes(ec_key.public_key().public_bytes(
        s.Encoding.DER, s.PublicFormat.SubjectPublicKeyInfo))
    for name in ("ec.pem", "ec.der"):
        with pytest.raises(KeyFileError, match="only Ed25519 keys"):
            load_signing_key(tmp_path / name)
    (tmp_path / "enc.pem").write_bytes(ed25519.Ed25519PrivateKey.generate().private_bytes(
        s.Encoding.PEM, s.PrivateFormat.PKCS8, s.BestAvailableEncryption(b"pw")))
    with pytest.raises(KeyFileError, match="encrypted keys are not supported"):
        load_signing_key(tmp_path / "enc.pem")
    (tmp_path / "two.pem").write_bytes(keys["pub.pem"].read_bytes() * 2)
    with pytest.raises(KeyFileError, match="2 PEM blocks"):
        load_signing_key(tmp_path / "two.pem")


def test_fifo_device_and_huge_key_files_are_refused_without_blocking(tmp_path):
    fifo = tmp_path / "key.fifo"
    os.mkfifo(fifo)
    big = tmp_path / "big.hex"
    big.write_text("ab" * MAX_KEY_FILE_BYTES)
    t0 = time.perf_counter()
    for path, match in ((fifo, "not a regular file"), (Path("/dev/zero"), "not a regular file"),
                        (big, "more than the")):
        with pytest.raises(KeyFileError, match=match):
            load_signing_key(path)
    assert time.perf_counter() - t0 < 1.0


CALIBRATE = ["calibrate", "--environments", "2", "--samples", "50", "--workers", "1",
             "--no-progress"]


@pytest.mark.parametrize("which", ["README", "pub.der", "pub.openssh", "pub.pem", "fifo"])
def test_sign_key_refuses_a_public_key_or_a_file_that_is_no_key(keys, tmp_path, capsys, which):
    if which == "README":
        path = README
    elif which == "fifo":
        path = tmp_path / "k.fifo"
        os.mkfifo(path)
    else:
        path = keys[which]
    out = tmp_path / "out"
    t0 = time.perf_counter()
    assert main([*CALIBRATE, "--out", str(out), "--sign-key", str(path)]) == 2
    assert time.perf_counter() - t0 < 5
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("nmpc-gap calibrate: error: --sign-key")
    assert not out.exists()  # refused before anything is made
