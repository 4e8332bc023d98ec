"""The one-pipeline redesign (issue 23) left every certificate's numbers as they were.

:mod:`pipeline_reference` recorded calibrations (arena at start poses, the paper's problem,
closed loop; two families) and validations with the code before the arena and the families
shared one path. Here the same cases run through the current code and are compared:

* floats (gaps, percentile costs, references, the certificate's figures) within
  ``rtol = 1e-9, atol = 1e-12``: the recorded values came from a few hundred float operations per
  environment (rollouts, shortest-path interpolation, IPOPT from the same start), and numpy's
  SIMD kernels differ per CPU in the last bit; a refactor that changes any step moves them by far
  more (a different sample changes a gap by ~1e-3);
* everything discrete (ranks, counts, sources, statuses, configuration, index lists) exactly;
* the digest only where every float reproduced bit for bit (the recording machine), with the
  package version of the fixture substituted.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pipeline_reference as ref
import pytest

from nmpc_gap._version import __version__
from nmpc_gap.mpc.certificate import config_hash

pytestmark = pytest.mark.golden
RTOL, ATOL = 1e-9, 1e-12
FIXTURE = json.loads(ref.FIXTURE.read_text())
ANY = object()
ADDED = {"reference.closed_loop": {"weighting": "episode"},
         "config.family": {"fingerprint": ANY}}
"""Fields added on purpose after the recording (path in the content -> the added items, which
must be exactly these; ``ANY``: any value): the closed-loop certificate now states how steps
are weighted, a family's certificate records its code's fingerprint (issue 24). Where an item
was added to ``config``, the recorded ``config_hash`` must be the hash of the config without
it."""


def _without_added(content: dict) -> dict:
    out = json.loads(json.dumps(content))
    for path, items in ADDED.items():
        node = out
        *parents, last = path.split(".")
        for key in parents:
            node = node.get(key, {})
        target = node.get(last)
        if isinstance(target, dict) and all(k in target for k in items):
            assert all(v is ANY or target[k] == v for k, v in items.items()), path
            for k in items:
                target.pop(k)
            out.pop("digest", None)  # the digest covers the added fields
            if path.startswith("config"):
                out["config_hash"] = config_hash(out["config"])
    return out


def _compare(recorded: Any, actual: Any, path: str, exact: list[bool]) -> None:
    if isinstance(recorded, dict):
        assert isinstance(actual, dict), path
        assert sorted(recorded) == sorted(actual), \
            f"{path}: keys {sorted(recorded)} vs {sorted(actual)}"
        for k in recorded:
            _compare(recorded[k], actual[k], f"{path}.{k}", exact)
    elif isinstance(recorded, list):
        assert isinstance(actual, list) and len(recorded) == len(actual), path
        for i, (a, b) in enumerate(zip(recorded, actual, strict=True)):
            _compare(a, b, f"{path}[{i}]", exact)
    elif isinstance(recorded, float) and not isinstance(recorded, bool):
        assert isinstance(actual, (float, int)), path
        if recorded != actual:
            exact[0] = False
        assert math.isclose(recorded, actual, rel_tol=RTOL, abs_tol=ATOL), \
            f"{path}: recorded {recorded!r}, now {actual!r}"
    else:
        assert recorded == actual, f"{path}: recorded {recorded!r}, now {actual!r}"


@pytest.mark.parametrize("case", ref.CASES)
def test_pipeline_gives_the_recorded_numbers(case):
    recorded = FIXTURE[case]
    actual = ref.record(case)
    exact = [True]
    old_version = None
    for n, cert in recorded["certificates"].items():
        old_version = cert["content"]["package_version"]
        content = _without_added(json.loads(json.dumps(
            actual["certificates"][n]["content"]).replace(json.dumps(__version__),
                                                          json.dumps(old_version))))
        recorded_content = dict(cert["content"])
        if "digest" not in content:
            recorded_content.pop("digest")
        _compare(recorded_content, content, f"{case}.certificate[{n}]", exact)
    _compare(recorded["records"], actual["records"], f"{case}.records", exact)
    if "validation" in recorded:
        _compare(recorded["validation"], actual["validation"], f"{case}.validation", exact)
    added = any(_without_added(actual["certificates"][n]["content"]) !=
                actual["certificates"][n]["content"] for n in recorded["certificates"])
    if exact[0] and old_version == __version__ and not added:  # same machine: the same bytes
        for n, cert in recorded["certificates"].items():
            assert actual["certificates"][n]["digest"] == cert["digest"], n
    assert np.isfinite([g for row in actual["records"]["gap"] for g in row]).all()
