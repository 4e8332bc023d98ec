"""Tamper-evident certificates (issue 14): every edit of the issue's list is refused, naming the
field, by the controller, ``validate`` and ``simulate``; the untouched certificate is accepted;
signatures; 0.1 certificates; forged checkpoints."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import pickle
import random
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from nmpc_gap.arena.waypoint import PercentileMPC
from nmpc_gap.calibration import CheckpointError, run_calibration, validate
from nmpc_gap.calibration.checkpoint import Checkpoint, canonical_json, key_hash, line_digest
from nmpc_gap.calibration.nlp import IpoptSettings
from nmpc_gap.calibration.reference import ReferenceSettings
from nmpc_gap.calibration.spec import DenseCheckSettings
from nmpc_gap.certify.records import CertificateError
from nmpc_gap.commands.main import main
from nmpc_gap.mpc.certificate import CalibrationCertificate, config_hash
from nmpc_gap.mpc.signing import KeyFileError, SigningKey, load_signing_key

R, N_P, EPS = 20, 50, 0.1
REF = ReferenceSettings(n_samples=400, rim_points=128, local_candidates=3, local_rounds=5,
                        local_samples=24, top_k=2, ipopt=IpoptSettings(max_iter=10))
VKW = {"progress": False, "workers": 1}
"""Options of a quick validation."""
KW = {"reference": REF, "dense_check": DenseCheckSettings(0.0), **VKW}
"""Options of a quick calibration."""
NAME = f"certificate_np{N_P}.json"


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """A small calibration saved with its gaps.npz: ``(directory, run)``."""
    out = tmp_path_factory.mktemp("cal")
    run = run_calibration(R, N_P, EPS, **KW)
    run.save(out, plot=False)
    return out, run


@pytest.fixture
def original(calibrated) -> dict:
    return json.loads((calibrated[0] / NAME).read_text())


def _write(directory: Path, data: dict, *, gaps_from: Path | None = None) -> Path:
    """``data`` as ``directory/certificate_np50.json`` (NaN written as JSON's NaN literal)."""
    directory.mkdir(parents=True, exist_ok=True)
    if gaps_from is not None:
        shutil.copy(gaps_from / "gaps.npz", directory / "gaps.npz")
    path = directory / NAME
    path.write_text(json.dumps(data, indent=2))
    return path


def _n_samples_10(d: dict) -> None:
    d["config"]["mpc"]["n_samples"] = 10
    d["config_hash"] = config_hash(d["config"])


# the edits: (field, value or editing function, gaps.npz beside?, expected message)
EDITS = [
    ("bound", 0.001, True, r"bound 0\.001 is not the rank-1 \(largest = 1\) gap of .*gaps\.npz"),
    ("bound", 0.001, False, "digest mismatch"),
    ("bound", 0.0, True, r"bound 0\.0 is not the rank-1"),
    ("bound", 0.0, False, "digest mismatch"),
    ("bound", -1.0, True, "bound must be finite and >= 0, got -1.0"),
    ("bound", "inf", True, "bound must be finite and >= 0, got 'inf'"),
    ("bound", math.nan, True, "bound must be finite and >= 0, got nan"),
    ("bound", None, True, "field 'bound' must be float"),
    ("confidence", 0.9999, True, r"confidence 0\.9999 does not match n_environments = 20"),
    ("confidence", 2.0, True, r"confidence must be in \[0, 1\], got 2\.0"),
    ("confidence", -5, True, r"confidence must be in \[0, 1\], got -5"),
    ("n_environments", 100000, True, "does not match n_environments = 100000"),
    ("n_environments", 0, True, "n_environments must be >= 1, got 0"),
    ("epsilon", 0.5, True, r"does not match n_environments = 20, epsilon = 0\.5,"),
    ("epsilon", 1e-6, True, r"does not match n_environments = 20, epsilon = 1e-06,"),
    ("epsilon", 1.0, True, r"epsilon must be in \(0, 1\), got 1\.0"),
    ("rank", 0, True, r"rank must be in 1\.\.n_environments \(= 20\), got 0"),
    ("rank", -3, True, r"rank must be in 1\.\.n_environments \(= 20\), got -3"),
    ("config", _n_samples_10, True, "n_samples 50 does not match config.mpc.n_samples 10"),
]


def _edited(original: dict, field: str, value) -> dict:
    d = json.loads(json.dumps(original))
    if callable(value):
        value(d)
    else:
        d[field] = value
    return d


@pytest.mark.parametrize(("field", "value", "with_gaps", "message"), EDITS,
                         ids=[f"{f}={v if not callable(v) else 'n_samples10'}-"
                              f"{'gaps' if g else 'nogaps'}" for f, v, g, _ in EDITS])
def test_every_edited_certificate_is_refused_naming_the_field(
        calibrated, original, tmp_path, capsys, field, value, with_gaps, message):
    path = _write(tmp_path / "edited", _edited(original, field, value),
                  gaps_from=calibrated[0] if with_gaps else None)
    with pytest.raises(CertificateError, match=message):
        PercentileMPC.from_certificate(path)
    with pytest.raises(CertificateError, match=message):
        PercentileMPC().attach(path)
    with pytest.raises(CertificateError, match=message):
        validate(path, 3, **VKW)
    capsys.readouterr()
    for argv in (["simulate", "--episodes", "1", "--max-steps", "3", "--certificate", str(path)],
                 ["validate", str(path), "--environments", "3", "--workers", "1"]):
        assert main([*argv, "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert re.search(message, err), err
    assert not (tmp_path / "edited" / "validation_checkpoint.jsonl").exists()


def test_gaps_npz_replaced_by_a_pickle_is_refused(calibrated, original, tmp_path):
    path = _write(tmp_path / "p", original)
    with (tmp_path / "p" / "gaps.npz").open("wb") as fh:
        pickle.dump({"gaps": np.zeros((1, R)), "n_samples": np.array([N_P])}, fh)
    with pytest.raises(CertificateError, match="cannot be read as the calibration's gaps "
                       "without pickle"):
        PercentileMPC.from_certificate(path)
    with pytest.raises(CertificateError, match="without pickle"):
        validate(path, 3, **VKW)


def test_gaps_npz_with_one_gap_changed_is_refused(calibrated, original, tmp_path):
    path = _write(tmp_path / "g", original)
    with np.load(calibrated[0] / "gaps.npz", allow_pickle=False) as z:
        arrays = dict(z)
    arrays["gaps"][0, 7] += 1e-9
    np.savez(tmp_path / "g" / "gaps.npz", **arrays)
    with pytest.raises(CertificateError, match="gaps_digest .* does not match the gaps for "
                       "n_samples = 50"):
        PercentileMPC.from_certificate(path)


def test_gaps_npz_without_this_n_samples_is_refused(calibrated, original, tmp_path):
    path = _write(tmp_path / "n", original)
    with np.load(calibrated[0] / "gaps.npz", allow_pickle=False) as z:
        arrays = dict(z)
    arrays["n_samples"] = np.array([300])
    np.savez(tmp_path / "n" / "gaps.npz", **arrays)
    with pytest.raises(CertificateError, match="holds no gaps for n_samples = 50"):
        PercentileMPC.from_certificate(path)


def test_the_untouched_certificate_is_accepted(calibrated, tmp_path, capsys):
    out, run = calibrated
    cert = run.certificate
    mpc = PercentileMPC.from_certificate(out / NAME)
    assert mpc.certificate.bound == cert.bound == float(np.max(run.gaps()))
    assert mpc.certificate.digest == cert.digest
    assert mpc.certificate.gaps_digest and mpc.certificate.confidence == pytest.approx(
        1 - (1 - EPS) ** R, rel=1e-12)
    res = validate(out / NAME, 3, **VKW)
    assert res.n_environments + res.failures == 3
    vout = tmp_path / "val"
    assert main(["validate", str(out / NAME), "--environments", "3", "--out", str(vout),
                 "--workers", "1", "--no-progress"]) in (0, 1)
    assert (vout / f"validation_np{N_P}.json").exists()
    capsys.readouterr()
    assert main(["simulate", "--episodes", "1", "--max-steps", "3", "--certificate",
                 str(out / NAME), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert f"per-step gap <= {cert.bound:.4g} m" in text and "<= nan" not in text


def test_rank_k_certificate_is_checked_against_the_binomial_form(calibrated, tmp_path):
    out, run = calibrated
    gaps = np.sort(run.gaps()[0])
    conf2 = float(stats.binom.sf(1, R, EPS))  # P[Bin(R, eps) >= 2]
    rank2 = dataclasses.replace(run.certificate, rank=2, bound=float(gaps[-2]),
                                confidence=conf2)
    path = _write(tmp_path / "r2", rank2.to_dict(), gaps_from=out)
    assert PercentileMPC.from_certificate(path).certificate.rank == 2
    wrong = dataclasses.replace(rank2, confidence=run.certificate.confidence)
    path = _write(tmp_path / "r2w", wrong.to_dict(), gaps_from=out)
    with pytest.raises(CertificateError, match=r"P\[Bin\(R, epsilon\) >= rank\]"):
        PercentileMPC.from_certificate(path)
    not_second = dataclasses.replace(rank2, bound=float(gaps[-1]))
    path = _write(tmp_path / "r2b", not_second.to_dict(), gaps_from=out)
    with pytest.raises(CertificateError, match="is not the rank-2"):
        PercentileMPC.from_certificate(path)


def test_an_edited_object_is_refused_on_attach(calibrated):
    cert = calibrated[1].certificate
    with pytest.raises(CertificateError, match="field 'bound' must be float"):  # NaN -> null
        PercentileMPC(config=PercentileMPC.from_certificate(calibrated[0] / NAME).config
                      ).attach(dataclasses.replace(cert, bound=math.nan))
    with pytest.raises(CertificateError, match="confidence"):
        validate(dataclasses.replace(cert, confidence=0.9999), 3, **VKW)


# ---------------------------------------------------------------------------- simulate / validate
def test_simulate_never_prints_a_nan_bound(calibrated, original, tmp_path, capsys):
    path = _write(tmp_path / "nan", _edited(original, "bound", math.nan))
    rc = main(["simulate", "--episodes", "1", "--max-steps", "3", "--certificate", str(path),
               "--no-progress"])
    captured = capsys.readouterr()
    assert rc == 2 and "<= nan" not in captured.out
    assert "bound must be finite and >= 0, got nan" in captured.err


def test_validate_checks_the_certificate_before_computing(calibrated, original, tmp_path,
                                                          capsys):
    path = _write(tmp_path / "c", _edited(original, "bound", math.nan))
    vout = tmp_path / "vout"
    rc = main(["validate", str(path), "--environments", "3", "--out", str(vout), "--workers",
               "1", "--no-progress"])
    assert rc == 2 and "bound must be finite" in capsys.readouterr().err
    assert not vout.exists()  # no checkpoint, nothing computed


def test_validate_keeps_its_results_when_saving_fails(calibrated, tmp_path, capsys):
    vout = tmp_path / "vout"
    (vout / f"validation_np{N_P}.json").mkdir(parents=True)  # the save will fail
    rc = main(["validate", str(calibrated[0] / NAME), "--environments", "3", "--out",
               str(vout), "--workers", "1", "--no-progress"])
    captured = capsys.readouterr()
    assert rc == 2 and "Clopper-Pearson" in captured.out
    assert "could not write the results to" in captured.err
    kept = Path(captured.err.split("they are kept in ")[1].split(" (")[0])
    d = json.loads((kept / f"validation_np{N_P}.json").read_text())
    assert d["n_environments"] + d["failures"] == 3
    shutil.rmtree(kept)


# ---------------------------------------------------------------------------- signatures
@pytest.fixture
def keys(tmp_path) -> dict[str, Path]:
    from cryptography.hazmat.primitives import serialization
    from cryptography.hazmat.primitives.asymmetric import ed25519

    private = ed25519.Ed25519PrivateKey.generate()
    paths = {"ed25519": tmp_path / "key.pem", "public": tmp_path / "key.pub.pem",
             "hex": tmp_path / "key.hex", "raw": tmp_path / "key.bin",
             "other_hex": tmp_path / "other.hex"}
    paths["ed25519"].write_bytes(private.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption()))
    paths["public"].write_bytes(private.public_key().public_bytes(
        serialization.Encoding.PEM, serialization.PublicFormat.SubjectPublicKeyInfo))
    paths["hex"].write_text("ab" * 32 + "\n")
    paths["raw"].write_text("hmac:" + bytes(range(40)).hex())  # explicit form (issue 25)
    paths["other_hex"].write_text("cd" * 32)
    return paths


def test_key_files(keys, tmp_path):
    assert load_signing_key(keys["hex"]).secret == bytes.fromhex("ab" * 32)
    assert load_signing_key(keys["raw"]).secret == bytes(range(40))
    arbitrary = tmp_path / "arbitrary.bin"
    arbitrary.write_bytes(bytes(range(40)))  # raw bytes are never an HMAC secret (issue 25)
    with pytest.raises(KeyFileError, match="is not a key"):
        load_signing_key(arbitrary)
    assert load_signing_key(keys["ed25519"]).can_sign
    assert not load_signing_key(keys["public"]).can_sign
    short = tmp_path / "short.key"
    short.write_bytes(b"hmac:" + b"ab" * 9)
    with pytest.raises(KeyFileError, match="is 9 bytes; use at least 32"):
        load_signing_key(short)


@pytest.mark.parametrize(("signer", "verifier"),
                         [("hex", "hex"), ("raw", "raw"), ("ed25519", "public"),
                          ("ed25519", "ed25519")])
def test_signed_certificate_verifies_and_an_edit_is_refused(calibrated, keys, tmp_path,
                                                            signer, verifier):
    out, run = calibrated
    signed = run.certificate.signed(keys[signer])
    path = _write(tmp_path / "s", signed.to_dict(), gaps_from=out)
    mpc = PercentileMPC.from_certificate(path, verify_key=keys[verifier])
    assert mpc.certificate.signature["scheme"] in ("hmac-sha256", "ed25519")
    PercentileMPC(config=mpc.config).attach(path, verify_key=keys[verifier])
    # one field edited and the digest recomputed: only the signature catches it
    forged = dataclasses.replace(signed, gap_summary={**signed.gap_summary, "max": 0.0})
    assert forged.to_dict()["digest"] != signed.to_dict()["digest"]
    path = _write(tmp_path / "f", forged.to_dict(), gaps_from=out)
    PercentileMPC.from_certificate(path)  # the digest alone cannot tell
    with pytest.raises(CertificateError, match="signature does not verify"):
        PercentileMPC.from_certificate(path, verify_key=keys[verifier])
    with pytest.raises(CertificateError, match="signature does not verify"):
        validate(path, 3, verify_key=keys[verifier], **VKW)


def test_wrong_key_scheme_and_unsigned_are_refused(calibrated, keys, tmp_path):
    out, run = calibrated
    path = _write(tmp_path / "s", run.certificate.signed(keys["hex"]).to_dict())
    with pytest.raises(CertificateError, match="signature does not verify"):
        PercentileMPC.from_certificate(path, verify_key=keys["other_hex"])
    with pytest.raises(CertificateError, match="signed with 'hmac-sha256'.*ed25519 key"):
        PercentileMPC.from_certificate(path, verify_key=keys["public"])
    with pytest.raises(CertificateError, match="not signed, but a verify key"):
        PercentileMPC.from_certificate(out / NAME, verify_key=keys["hex"])
    with pytest.raises(KeyFileError, match="public key: it verifies, it cannot sign"):
        run.certificate.signed(keys["public"])
    with pytest.raises(CertificateError, match="not signed"):
        PercentileMPC().attach(run.certificate, verify_key=SigningKey.hmac(b"k" * 32))


def test_cli_sign_and_verify(keys, tmp_path, capsys):
    out = tmp_path / "cal"
    common = ["--environments", "3", "--samples", "50", "--out", str(out), "--workers", "1",
              "--reference-samples", "300", "--top-k", "1", "--dense-check", "0",
              "--no-progress"]
    assert main(["calibrate", *common, "--sign-key", str(keys["public"])]) == 2
    assert "cannot sign" in capsys.readouterr().err and not out.exists()
    assert main(["calibrate", *common, "--sign-key", str(keys["ed25519"])]) == 0
    assert "signed ed25519" in capsys.readouterr().out
    cert = out / NAME
    assert json.loads(cert.read_text())["signature"]["scheme"] == "ed25519"
    assert main(["simulate", "--episodes", "1", "--max-steps", "3", "--certificate", str(cert),
                 "--verify-key", str(keys["public"]), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["simulate", "--episodes", "1", "--max-steps", "3", "--certificate", str(cert),
                 "--verify-key", str(keys["hex"]), "--no-progress"]) == 2
    assert "signed with 'ed25519'" in capsys.readouterr().err
    assert main(["validate", str(cert), "--environments", "2", "--out", str(tmp_path / "v"),
                 "--workers", "1", "--no-progress", "--verify-key",
                 str(keys["public"])]) in (0, 1)
    d = json.loads(cert.read_text())
    assert d["bound"] > 0
    d["bound"] = d["bound"] / 2
    d["digest"] = CalibrationCertificate(**{
        k: d[k] for k in CalibrationCertificate.schema()}).digest
    (out / "gaps.npz").unlink()
    cert.write_text(json.dumps(d))
    capsys.readouterr()
    assert main(["validate", str(cert), "--environments", "2", "--out", str(tmp_path / "v2"),
                 "--workers", "1", "--no-progress", "--verify-key", str(keys["public"])]) == 2
    assert "signature does not verify" in capsys.readouterr().err


# ---------------------------------------------------------------------------- nmpc-gap 0.1 files
def _certificate_0_1(run) -> dict:
    """What nmpc-gap 0.1 wrote for this run: its 16 fields, schema 1, no digest."""
    d = run.certificate.to_dict()
    fields = ("bound epsilon confidence n_environments n_samples config_hash config rank "
              "states seed package_version failures failed gap_summary reference timing").split()
    return {"kind": d["kind"], "schema_version": 1, **{k: d[k] for k in fields},
            "fairness": None}


def test_an_untouched_0_1_certificate_is_refused_with_the_recalibrate_command(calibrated,
                                                                              tmp_path):
    path = _write(tmp_path / "old", _certificate_0_1(calibrated[1]))
    with pytest.raises(CertificateError, match="written by nmpc-gap 0.1 .* Recalibrate: "
                       "nmpc-gap calibrate --environments 20 --samples 50 --epsilon 0.1 "
                       "--seed 0 --out DIR"):
        PercentileMPC.from_certificate(path)


def test_an_edited_0_1_certificate_is_refused_naming_the_field(calibrated, tmp_path):
    old = {**_certificate_0_1(calibrated[1]), "confidence": 0.9999}
    path = _write(tmp_path / "old", old)
    with pytest.raises(CertificateError, match=r"confidence 0\.9999 does not match"):
        PercentileMPC.from_certificate(path)


# ---------------------------------------------------------------------------- checkpoints
def _forge(path: Path, *, chain: bool) -> None:
    """Set every gap of the checkpoint to 0 and re-hash (as format 2 does when ``chain``)."""
    lines = path.read_text().splitlines()
    header = json.loads(lines[0])
    previous = header["key_hash"]
    out = [lines[0]]
    for line in lines[1:]:
        entry = json.loads(line)
        for rec in entry["records"]:
            rec["gap"] = [0.0 for _ in rec["gap"]]
            rec["percentile_cost"] = list(rec["reference"])
        entry["sha256"] = (line_digest(previous, entry["indices"], entry["records"]) if chain
                           else hashlib.sha256(
                               canonical_json(entry["records"]).encode()).hexdigest())
        previous = entry["sha256"]
        out.append(canonical_json(entry))
    path.write_text("\n".join(out) + "\n")


def test_a_forged_and_rehashed_checkpoint_does_not_resume_to_bound_0(tmp_path):
    ckpt = tmp_path / "checkpoint.jsonl"
    run = run_calibration(6, N_P, EPS, checkpoint=ckpt, batch_size=2, **KW)
    assert (run.gaps() > 0).all()  # so every spot-checked record differs from its forgery
    _forge(ckpt, chain=False)  # the records' hashes of format 1, recomputed
    with pytest.raises(CheckpointError, match="corrupted at line 2: batch hash mismatch"):
        run_calibration(6, N_P, EPS, checkpoint=ckpt, **KW)
    _forge(ckpt, chain=True)  # a consistent forgery: every hash of the chain recomputed
    with pytest.raises(CheckpointError, match=r"spot check failed: environment \d+, recomputed, "
                       r"differs from its record in \['gap', 'percentile_cost'\]"):
        run_calibration(6, N_P, EPS, checkpoint=ckpt, **KW)


def test_an_edit_of_one_line_rehashed_alone_breaks_the_chain(tmp_path):
    ckpt = tmp_path / "checkpoint.jsonl"
    run_calibration(6, N_P, EPS, checkpoint=ckpt, batch_size=2, **KW)
    lines = ckpt.read_text().splitlines()
    header, entry = json.loads(lines[0]), json.loads(lines[1])
    entry["records"][0]["gap"] = [0.0]
    entry["sha256"] = line_digest(header["key_hash"], entry["indices"], entry["records"])
    lines[1] = canonical_json(entry)
    ckpt.write_text("\n".join(lines) + "\n")
    with pytest.raises(CheckpointError, match="corrupted at line 3: batch hash mismatch"):
        run_calibration(6, N_P, EPS, checkpoint=ckpt, **KW)


def test_spot_check_recomputes_and_compares(tmp_path):
    key = {"run": 1}
    ck = Checkpoint(tmp_path / "c.jsonl", key, 4)
    ck.append([{"index": i, "ok": True, "gap": [0.1 * i], "seconds": 1.0} for i in range(3)])
    ck.append([{"index": 3, "ok": False, "reason": "x", "seconds": 1.0}])
    assert json.loads((tmp_path / "c.jsonl").read_text().splitlines()[0])["key_hash"] == \
        key_hash(key)
    seen = []

    def honest(indices):
        seen.extend(indices)
        return [{"index": i, "ok": True, "gap": [0.1 * i], "seconds": 9.0} for i in indices]

    again = Checkpoint(tmp_path / "c.jsonl", key, 4)
    assert again.spot_check(honest, n=2, rng=random.Random(1)) == sorted(seen)
    assert len(seen) == 2 and 3 not in seen  # failed records are not spot-checked
    with pytest.raises(CheckpointError, match=r"environment 0, recomputed, differs .*\['gap'\]"):
        again.spot_check(lambda idx: [{"index": i, "ok": True, "gap": [0.5], "seconds": 0}
                                      for i in idx], n=3)
