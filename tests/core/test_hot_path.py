"""The hot paths of the core (issue 16) skip work only where the result cannot change.

``certified_minimize`` / ``bound_gap`` take a shortcut past their argument checks for plain
``int`` / ``float`` arguments strictly inside their ranges; anything else must still go through
the full checks (same errors, same normalised values). Certificates are filled without the
dataclass ``__init__``, so every field must still be set. Theorem 1's confidence and
``|D|`` are cached per arguments. Bit-identity with the code before is
``test_results_unchanged.py``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nmpc_gap import (
    GapCertificate,
    PercentileResult,
    bound_gap,
    certified_minimize,
    percentile_minimize,
)
from nmpc_gap.certify.sample_size import confidence_unchecked
from nmpc_gap.certify.subsets import subset_size
from nmpc_gap.experiments.functions import get_benchmark

F = get_benchmark("rastrigin2")


def _both(**kw):
    """``certified_minimize`` and ``bound_gap`` with the same keyword arguments."""
    n_p = kw.pop("n_samples", 40)
    n_v = kw.pop("n_verify", 30)
    kw.setdefault("rng", 0)
    yield lambda: certified_minimize(F.cost, F.space, n_p, n_v, **kw)
    res = percentile_minimize(F.cost, F.space, 40, rng=0)
    yield lambda: bound_gap(F.cost, F.space, res, n_v, **kw)


BAD = [
    ({"n_verify": 0}, ValueError, r"(n_verify|n_samples) must be >= 1, got 0"),
    ({"n_verify": 3.0}, TypeError, r"(n_verify|n_samples) must be an integer, got 3.0"),
    ({"n_verify": True}, TypeError, r"(n_verify|n_samples) must be an integer, got True"),
    ({"subset": 0.0}, ValueError, r"subset must be in \(0, 1\], got 0.0"),
    ({"subset": 1.5}, ValueError, r"subset must be in \(0, 1\], got 1.5"),
    ({"subset": np.nan}, ValueError, r"subset must be in \(0, 1\], got nan"),
    ({"subset": "0.1"}, TypeError, r"subset must be a real number, got '0.1'"),
    ({"subset_rule": "bestest"}, ValueError, r"subset_rule must be one of"),
    ({"epsilon": 0.0}, ValueError, r"epsilon must be in \(0, 1\], got 0.0"),
    ({"epsilon": -0.01}, ValueError, r"epsilon must be in \(0, 1\], got -0.01"),
    ({"epsilon": True}, TypeError, r"epsilon must be a real number, got True"),
    ({"nan_policy": "ignore"}, ValueError, r"nan_policy must be one of"),
    ({"rng": "seed"}, TypeError, r"rng must be an int, a numpy Generator or None"),
]


@pytest.mark.parametrize(("kw", "exc", "message"), BAD)
def test_bad_arguments_still_raise_the_named_error(kw, exc, message):
    for call in _both(**kw):
        with pytest.raises(exc, match=message):
            call()


def test_certified_minimize_checks_n_samples_first():
    with pytest.raises(ValueError, match="n_samples must be >= 1, got 0"):
        certified_minimize(F.cost, F.space, 0, 0, subset=2.0, epsilon=0.0)
    with pytest.raises(TypeError, match="n_samples must be an integer, got 300.0"):
        certified_minimize(F.cost, F.space, 300.0, 300)
    with pytest.raises(TypeError, match="space must be a Space"):
        certified_minimize(F.cost, object(), 30, 30)


@pytest.mark.parametrize(
    "kw",
    [
        {"subset": 1, "epsilon": 1},
        {"subset": np.float64(0.1), "epsilon": np.float32(0.25)},
        {"subset": 1.0, "epsilon": 1.0},
        {"n_samples": np.int64(40), "n_verify": np.int32(30)},
    ],
)
def test_non_plain_arguments_are_normalised_as_before(kw):
    """Values the shortcut does not take are converted by the full checks (float / int)."""
    n_p, n_v = kw.pop("n_samples", 40), kw.pop("n_verify", 30)
    res, cert = certified_minimize(F.cost, F.space, n_p, n_v, rng=3, **kw)
    assert type(cert.subset_fraction) is float and type(cert.epsilon) is float
    assert type(cert.n_samples) is int and type(cert.n_percentile_samples) is int
    assert type(res.n_samples) is int and type(res.index) is int and type(res.cost) is float
    ref_res, ref = certified_minimize(F.cost, F.space, int(n_p), int(n_v), rng=3,
                                      **{k: float(v) for k, v in kw.items()})
    assert cert.to_dict() == ref.to_dict()
    np.testing.assert_array_equal(res.samples, ref_res.samples)
    np.testing.assert_array_equal(cert.values, ref.values)


def test_fast_certificates_set_every_field():
    res, cert = certified_minimize(F.cost, F.space, 50, 40, rng=1)
    two = bound_gap(F.cost, F.space, res, 40, rng=2)
    for obj, cls in ((cert, GapCertificate), (two, GapCertificate), (res, PercentileResult)):
        names = [f.name for f in dataclasses.fields(cls)]
        assert list(vars(obj))[: len(names)] == names
        rebuilt = cls(**{n: getattr(obj, n) for n in names})
        for n in names:
            assert getattr(rebuilt, n) is getattr(obj, n)


def test_confidence_and_subset_size_are_cached_per_typed_arguments():
    confidence_unchecked.cache_clear()
    subset_size.cache_clear()
    certified_minimize(F.cost, F.space, 60, 70, epsilon=0.0123, rng=0)
    certified_minimize(F.cost, F.space, 60, 70, epsilon=0.0123, rng=1)
    assert confidence_unchecked.cache_info().hits >= 1
    assert subset_size.cache_info().hits >= 1
    # an int and a float of the same value are different keys (they round differently)
    big = 2**60 + 1
    assert confidence_unchecked(big, 1e-18) == confidence_unchecked(big, 1e-18)
    assert confidence_unchecked.cache_info().currsize >= 2
    before = confidence_unchecked.cache_info().currsize
    confidence_unchecked(float(big), 1e-18)
    assert confidence_unchecked.cache_info().currsize == before + 1
