"""Calibrations and validations recorded before the one-pipeline redesign (issue 23).

``data/pipeline_reference.json`` holds, for every case of :data:`CASES`, what
:func:`record` returned with the code *before* the arena and the families were merged into one
calibration path (commit 54c601d): each certificate's content (every field but ``timing``)
and digest, and the per-environment gaps, percentile costs and references as exact floats.
``test_pipeline_unchanged.py`` records the same cases with the current code and compares them:
floats within a stated tolerance (any CPU), discrete fields exactly, and the digest whenever the
floats reproduce bit for bit (the same machine). Regenerate only for an intended change::

    python tests/calibration/pipeline_reference.py
"""

from __future__ import annotations

import json
import pathlib
from typing import Any

import numpy as np

FIXTURE = pathlib.Path(__file__).parent / "data" / "pipeline_reference.json"


def _cases() -> dict[str, dict[str, Any]]:
    from nmpc_gap.calibration import ClosedLoopSettings, FamilyReferenceSettings
    from nmpc_gap.families import BicycleCorridor, DoubleIntegratorObstacles

    return {
        "arena_start": {"R": 30, "n_samples": [200, 300], "options": {"seed": 11}},
        "arena_paper": {"R": 16, "n_samples": [300], "options": {
            "seed": 5, "config": _paper_config()}},
        "arena_closed_loop": {"R": 5, "n_samples": [300], "options": {
            "seed": 3, "states": "closed_loop",
            "closed_loop": ClosedLoopSettings(max_steps=120)}},
        "bicycle": {"R": 10, "n_samples": [100, 300], "options": {
            "seed": 2, "family": BicycleCorridor(),
            "reference": FamilyReferenceSettings()}},
        "double_integrator": {"R": 10, "n_samples": [300], "options": {
            "seed": 4, "family": DoubleIntegratorObstacles(),
            "reference": FamilyReferenceSettings()}},
    }


def _paper_config() -> Any:
    from nmpc_gap import MPCConfig

    return MPCConfig(line_of_sight=False)


CASES = ("arena_start", "arena_paper", "arena_closed_loop", "bicycle", "double_integrator")
VALIDATIONS = {"arena_start": 12, "bicycle": 6}
"""Cases whose largest-``N_p`` certificate is also validated, on this many environments."""


def _floats(records: Any, key: str) -> list[list[float]]:
    return [list(map(float, r[key])) for r in records]


def record(case: str) -> dict[str, Any]:
    """The certificates (content and digest), per-environment values and validation gaps."""
    from nmpc_gap.calibration import run_calibration, validate

    spec = _cases()[case]
    run = run_calibration(spec["R"], spec["n_samples"], 0.01, workers=1, progress=False,
                          dense_check=0.2, **spec["options"])
    out: dict[str, Any] = {"certificates": {}, "records": {}}
    for n, cert in run.certificates.items():
        content = cert.content()
        out["certificates"][str(n)] = {"content": content, "digest": cert.digest}
    recs = [r for r in run.records]
    assert all(r["ok"] for r in recs), [r["reason"] for r in recs if not r["ok"]]
    for key in ("gap", "percentile_cost", "reference", "search_value", "best_sample"):
        out["records"][key] = _floats(recs, key)
    if case in VALIDATIONS:
        n = max(run.certificates)
        family = spec["options"].get("family")
        res = validate(run.certificates[n], VALIDATIONS[case], workers=1, progress=False,
                       family=family)
        out["validation"] = {"n_samples": n, "gaps": [float(g) for g in res.gaps],
                             "fraction_under": res.fraction_under}
    return json.loads(json.dumps(out))


def write_fixture(path: pathlib.Path = FIXTURE) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {case: record(case) for case in CASES}
    path.write_text(json.dumps(data, sort_keys=True, indent=0) + "\n")


if __name__ == "__main__":
    write_fixture()
    print(f"wrote {FIXTURE} ({FIXTURE.stat().st_size} bytes)")
    _ = np  # numpy is imported for the test module's helpers
