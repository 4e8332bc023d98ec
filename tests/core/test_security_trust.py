"""A certificate cannot quietly retune the controller (issue 25, finding 2 and the JSON items of
8-9): a loaded certificate without a verified signature warns, ``require_signature`` refuses
it; duplicate keys, deep nesting, huge integers, FIFOs and oversized files are refused by name."""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import time
import warnings

import numpy as np
import pytest
from _security_certs import key_files, make_certificate, write

from nmpc_gap.arena.waypoint import PercentileMPC
from nmpc_gap.certify import records
from nmpc_gap.certify.records import CertificateError
from nmpc_gap.commands.main import main
from nmpc_gap.mpc.certificate import CalibrationCertificate, config_hash
from nmpc_gap.mpc.trust import UntrustedCertificateWarning

SIMULATE = ["simulate", "--episodes", "1", "--max-steps", "2", "--no-progress"]


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    return key_files(tmp_path_factory.mktemp("keys"))


def _retuned() -> CalibrationCertificate:
    """Finding 2's edit: barrier margin 0 (collisions), both hashes recomputed, unsigned."""
    cert = make_certificate()
    config = copy.deepcopy(cert.config)
    config["mpc"]["barrier_margin"] = 0.0
    return dataclasses.replace(cert, config=config, config_hash=config_hash(config))


def test_an_unsigned_loaded_certificate_warns_and_require_signature_refuses(tmp_path):
    path = write(tmp_path / "c", _retuned().to_dict())
    with pytest.warns(UntrustedCertificateWarning, match="unsigned"):
        mpc = PercentileMPC.from_certificate(path)
    assert mpc.config.barrier_margin == 0.0  # what the warning is about
    with pytest.warns(UntrustedCertificateWarning, match="unsigned"):
        PercentileMPC(config=mpc.config).attach(path)
    with pytest.raises(CertificateError, match="require_signature: the certificate is unsigned"):
        PercentileMPC.from_certificate(path, require_signature=True)
    with pytest.raises(CertificateError, match="require_signature"):
        PercentileMPC(config=mpc.config).attach(path, require_signature=True)


def test_a_signed_certificate_loaded_without_a_key_warns(keys, tmp_path):
    path = write(tmp_path / "c", make_certificate().signed(keys["priv.pem"]).to_dict())
    with pytest.warns(UntrustedCertificateWarning, match="signed .*without a verify key"):
        PercentileMPC.from_certificate(path)
    with pytest.raises(CertificateError, match="require_signature"):
        PercentileMPC.from_certificate(path, require_signature=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # verified: no warning at all
        mpc = PercentileMPC.from_certificate(path, verify_key=keys["pub.der"],
                                             require_signature=True)
        loaded = CalibrationCertificate.from_json(path, verify_key=keys["pub.openssh"])
        PercentileMPC().attach(loaded, require_signature=True)
    # an edit after verification is no longer the verified certificate
    edited = dataclasses.replace(mpc.certificate, bound=0.0)
    edited_dict = edited.to_dict()
    with pytest.raises(CertificateError, match="signature does not verify"):
        CalibrationCertificate.from_dict(edited_dict, verify_key=keys["pub.pem"])


def test_a_certificate_made_in_this_process_is_not_warned_about():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        PercentileMPC().attach(make_certificate())


def test_simulate_warns_in_one_line_and_require_signature_refuses(tmp_path, capsys, keys):
    path = write(tmp_path / "c", make_certificate().to_dict())
    assert main([*SIMULATE, "--certificate", str(path)]) == 0
    err = [ln for ln in capsys.readouterr().err.splitlines() if "warning" in ln]
    assert len(err) == 1 and err[0].startswith("nmpc-gap simulate: warning: the certificate "
                                               "is unsigned")
    assert main([*SIMULATE, "--certificate", str(path), "--require-signature"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == [lines[0]] and "--require-signature: the certificate is unsigned" in lines[0]
    signed = write(tmp_path / "s", make_certificate().signed(keys["priv.pem"]).to_dict())
    assert main([*SIMULATE, "--certificate", str(signed), "--require-signature",
                 "--verify-key", str(keys["pub.der"])]) == 0
    assert "warning" not in capsys.readouterr().err


def test_a_duplicated_key_is_refused_even_when_the_signature_would_verify(keys, tmp_path):
    """``json`` keeps the last of two ``"bound"`` keys, a first-wins reader the other: such a
    file is refused whatever its signature says."""
    text = json.dumps(make_certificate().signed(keys["priv.pem"]).to_dict(), indent=2)
    path = write(tmp_path / "d", text.replace("{", '{\n  "bound": 0.0,', 1))
    with pytest.raises(CertificateError, match="duplicate key 'bound'"):
        CalibrationCertificate.from_json(path, verify_key=keys["pub.pem"])
    with pytest.raises(CertificateError, match="duplicate key 'bound'"):
        CalibrationCertificate.from_json(path.read_text())


def test_huge_integers_and_deep_json_are_refused_by_name(tmp_path, capsys):
    d = make_certificate().to_dict()
    text = json.dumps(d).replace(f'"bound": {d["bound"]}', '"bound": ' + "9" * 400)
    big = write(tmp_path / "big", text)
    with pytest.raises(CertificateError, match="field 'bound' is an integer of 400 digits"):
        CalibrationCertificate.from_json(big)
    with pytest.raises(CertificateError, match="'bound' is an integer of 400 digits"):
        CalibrationCertificate.from_dict({**d, "bound": 10**399})
    deep = write(tmp_path / "deep", json.dumps(d)[:-1] + ', "x": ' + "[" * 100_000
                 + "]" * 100_000 + "}")
    with pytest.raises(CertificateError, match="nested too deeply"):
        CalibrationCertificate.from_json(deep)
    nested = write(tmp_path / "nested", json.dumps({**d, "reference": {"a": [[[[[[[[]]]]]]]]}})
                   .replace("[[[[[[[[]]]]]]]]", "[" * 70 + "]" * 70))
    with pytest.raises(CertificateError, match="nested deeper than 64 levels at reference.a"):
        CalibrationCertificate.from_json(nested)
    for path in (big, deep):
        assert main([*SIMULATE, "--certificate", str(path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "Traceback" not in err[0]


def test_fifo_and_oversized_certificates_and_gaps_are_refused_without_blocking(
        tmp_path, monkeypatch, capsys):
    fifo = tmp_path / "cert.json"
    os.mkfifo(fifo)
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="not a regular file"):
        CalibrationCertificate.from_json(fifo)
    assert main([*SIMULATE, "--certificate", str(fifo)]) == 2
    assert "--certificate: not a regular file" in capsys.readouterr().err
    beside = write(tmp_path / "g", make_certificate().to_dict())
    os.mkfifo(beside.parent / "gaps.npz")
    with pytest.raises(CertificateError, match="gaps.npz is not a regular file"):
        CalibrationCertificate.from_json(beside)
    assert time.perf_counter() - t0 < 2.0
    monkeypatch.setattr(records, "MAX_JSON_BYTES", 1000)
    with pytest.raises(ValueError, match="more than the 1000 accepted"):
        CalibrationCertificate.from_json(write(tmp_path / "big", make_certificate().to_dict()))


def test_gaps_npz_larger_than_the_cap_is_refused(tmp_path, monkeypatch):
    from nmpc_gap.mpc import certificate as certificate_module

    path = write(tmp_path / "c", make_certificate().to_dict())
    np.savez(path.parent / "gaps.npz", n_samples=np.array([300]), gaps=np.zeros((1, 30)))
    monkeypatch.setattr(certificate_module, "MAX_GAPS_BYTES", 100)
    with pytest.raises(CertificateError, match="gaps.npz is .* bytes, more than the 100"):
        CalibrationCertificate.from_json(path)
