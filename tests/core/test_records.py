"""Certificate records: schemas derived from the dataclasses, 0.1 files, one JSON form for inf."""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib

import numpy as np
import pytest

from nmpc_gap import CertificateError, GapCertificate, RepeatedGapCertificate
from nmpc_gap.arena.scene import Scene
from nmpc_gap.certify.aposteriori import SolutionCertificate
from nmpc_gap.certify.extreme_value import ExtremeValueGapCertificate, MinimumInterval
from nmpc_gap.certify.fairness import FairnessEstimate
from nmpc_gap.certify.mean_gap import MeanGapCertificate
from nmpc_gap.certify.records import NOT_SERIALISED, SerializableCertificate, to_jsonable
from nmpc_gap.mpc.certificate import CalibrationCertificate

# The JSON fields of nmpc-gap 0.1, in order, with their type tags: files written by 0.1 must load.
SCHEMAS_0_1 = {
    GapCertificate: "bound:float epsilon:float confidence:float n_samples:int subset_size:int "
    "subset_rule:str subset_fraction:float solution_cost:float n_percentile_samples:int "
    "p_hat:float? p_lower:float? p_confidence:float? reference_value:float? fairness_samples:int?",
    RepeatedGapCertificate: "bound:float epsilon:float confidence:float n_problems:int rank:int",
    FairnessEstimate: "p_hat:float p_lower:float n_samples:int n_exceed:int confidence:float "
    "gap:float reference_value:float subset_rule:str subset_size:int",
    SolutionCertificate: "percentile:float confidence:float n_samples:int n_better:int "
    "n_ties:int solution_cost:float",
    # the extreme-value records append asymptotic:bool (always true); 0.1 files without it
    # load, see tests/core/test_extreme_value.py::test_json_says_asymptotic
    MinimumInterval: "lower:float upper:float kth_smallest:float confidence:float alpha:float "
    "k:int n_samples:int asymptotic:bool",
    ExtremeValueGapCertificate: "bound:float optimum_lower_bound:float solution_cost:float "
    "confidence:float alpha:float k:int n_samples:int n_fresh_samples:int asymptotic:bool",
    MeanGapCertificate: "bound:float mean:float confidence:float n_problems:int gap_range:float "
    "method:str",
    # 0.1 also wrote "fairness": null, which was never anything else; it is ignored on load.
    # Schema 2 appends gaps_digest and signature (and a "digest" key); 0.1 files are refused,
    # see test_a_0_1_calibration_certificate_is_refused and tests/calibration/
    # test_certificate_integrity.py
    CalibrationCertificate: "bound:float epsilon:float confidence:float n_environments:int "
    "n_samples:int config_hash:str config:dict rank:int states:str seed:int "
    "package_version:str failures:int failed:list gap_summary:dict reference:dict timing:dict "
    "gaps_digest:str signature:dict?",
    Scene: "obstacles:list goals:list agent:list others:list grid_shape:list",
}

CALIBRATION_0_1 = """{
  "kind": "nmpc_gap.CalibrationCertificate", "schema_version": 1, "bound": "inf",
  "epsilon": 0.01, "confidence": 0.99, "n_environments": 459, "n_samples": 300,
  "config_hash": "dd5af5bcb123ea514822a5c8bae89bf390153f34b6561ee3723ef4b6a92e79c4",
  "config": {"a": 1, "b": {"c": [1, 2]}}, "rank": 1, "states": "start", "seed": 0,
  "package_version": "", "failures": 0, "failed": [[1, "x"]],
  "gap_summary": {"max": "inf", "min": "-inf", "nan": null}, "reference": {},
  "fairness": null, "timing": {"t": 1.5}
}"""


@pytest.mark.parametrize("cls", list(SCHEMAS_0_1), ids=lambda c: c.__name__)
def test_derived_schema_is_the_0_1_schema(cls):
    expected = [tuple(item.split(":")) for item in SCHEMAS_0_1[cls].split()]
    assert list(cls.schema().items()) == expected


def test_a_0_1_calibration_certificate_is_refused():
    # 0.1 files carry no content digest: refused, after the checks that can be recomputed
    # (this one fails them: failures 0 with one failed entry, an infinite bound, ...)
    with pytest.raises(CertificateError, match=r"failures \(0\) must equal the number of "
                       r"entries of failed \(1\)"):
        CalibrationCertificate.from_json(CALIBRATION_0_1)
    fixed = {**json.loads(CALIBRATION_0_1), "failed": []}
    with pytest.raises(CertificateError, match="bound must be finite and >= 0, got 'inf'"):
        CalibrationCertificate.from_dict(fixed)


def test_a_0_1_gap_certificate_loads(tmp_path: pathlib.Path):
    data = {"kind": "nmpc_gap.GapCertificate", "schema_version": 1, "bound": 8.2366,
            "epsilon": 0.01, "confidence": 0.9509591059287141, "n_samples": 300,
            "subset_size": 30, "subset_rule": "best", "subset_fraction": 0.1,
            "solution_cost": 1.62229, "n_percentile_samples": 300, "p_hat": None,
            "p_lower": None, "p_confidence": None, "reference_value": None,
            "fairness_samples": None}
    path = tmp_path / "gap.json"
    path.write_text(json.dumps(data))
    cert = GapCertificate.from_json(path)
    assert cert.to_dict() == data and cert.samples is None and cert.variances is None


def test_fields_marked_not_serialised_stay_out_of_json():
    names = {f.name for f in dataclasses.fields(GapCertificate)
             if f.metadata == NOT_SERIALISED}
    assert names == {"samples", "values", "subset_values"}
    assert not names & set(GapCertificate.schema())
    assert "x" not in SolutionCertificate.schema()


def test_a_field_without_a_json_form_is_refused_with_its_name():
    @dataclasses.dataclass(frozen=True)
    class Odd(SerializableCertificate):
        KIND = "test.Odd"
        when: complex

    with pytest.raises(TypeError, match=r"Odd\.when: .*NOT_SERIALISED"):
        Odd.schema()


def test_load_refuses_wrong_types_and_missing_fields():
    good = RepeatedGapCertificate.from_gaps(np.linspace(0, 1, 50), 0.05).to_dict()
    with pytest.raises(CertificateError, match="missing field"):
        RepeatedGapCertificate.from_dict({k: v for k, v in good.items() if k != "rank"})
    with pytest.raises(CertificateError, match="'rank' must be int"):
        RepeatedGapCertificate.from_dict({**good, "rank": 1.5})
    with pytest.raises(CertificateError, match="'bound' must be float"):
        RepeatedGapCertificate.from_dict({**good, "bound": True})


def test_one_json_form_for_non_finite_numbers():
    out = to_jsonable({"a": np.array([1.0, np.inf, -np.inf, np.nan]), "b": (np.float32(2.5),),
                       1: np.int64(3), "c": np.bool_(True), "p": pathlib.Path("x/y")})
    assert out == {"a": [1.0, "inf", "-inf", None], "b": [2.5], "1": 3, "c": True, "p": "x/y"}
    json.dumps(out, allow_nan=False)
    cert = RepeatedGapCertificate(bound=math.inf, epsilon=0.1, confidence=0.5, n_problems=7)
    assert cert.to_dict()["bound"] == "inf"
    assert RepeatedGapCertificate.from_json(cert.to_json()).bound == math.inf
