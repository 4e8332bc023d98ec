"""``examples/quadrotor.py`` (README, "Choosing the decision"; issue 27 finding 6): a waypoint
tracked by a feedback law flies the open-loop-unstable quadrotor, sampled thrust sequences tilt
it far over; and the file is a family module ``nmpc-gap calibrate --family quad:QuadObstacle``
finds in the working folder."""

from __future__ import annotations

import importlib.util
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "quadrotor.py"


@pytest.fixture(scope="module")
def quad():
    spec = importlib.util.spec_from_file_location("example_quadrotor", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # a dataclass needs its module registered
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop(spec.name, None)


def test_the_waypoint_decision_flies_level_to_the_goal(quad):
    for seed in (0, 1):
        out = quad.main(steps=90, n_samples=100, seed=seed, verbose=False)
        assert out["reached"] and not out["collided"], out
        assert out["max_tilt_deg"] < 25.0 and out["steps_without_feasible_sample"] == 0, out


def test_sampled_thrust_sequences_tilt_the_quadrotor_far_over(quad):
    # measured (README): median 78 deg over 10 seeds at H = 10, N_p = 300; here 3 seeds, 40
    # steps and a wide margin, so that no CPU's rounding can turn it around
    tilts = [quad.main(steps=40, n_samples=100, seed=s, decision="sequence", horizon=10,
                       verbose=False)["max_tilt_deg"] for s in range(3)]
    assert np.median(tilts) > 45.0, tilts


def test_the_family_contract(quad):
    from nmpc_gap.calibration.family import FamilySpec

    fam = quad.QuadObstacle()
    spec = FamilySpec.of(fam)
    assert spec.configuration == {"horizon": 15, "infeasible_cost": 100.0}
    problem = fam.sample(np.random.default_rng(0))
    costs = problem.cost(problem.space.sample(50, np.random.default_rng(1)))
    assert costs.shape == (50,) and np.all(costs <= fam.infeasible_cost)
    seq = quad.QuadObstacle(decision="sequence").sample(np.random.default_rng(0))
    assert seq.space.dim == 30 and problem.space.dim == 2


def test_calibrate_the_family_from_its_working_folder(tmp_path, monkeypatch, capsys):
    from nmpc_gap.commands.main import main

    shutil.copy(EXAMPLE, tmp_path / "quad.py")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    monkeypatch.delitem(sys.modules, "quad", raising=False)
    try:
        rc = main(["calibrate", "--family", "quad:QuadObstacle", "--environments", "4",
                   "--samples", "50", "--workers", "1", "--reference-samples", "200",
                   "--top-k", "1", "--dense-check", "0", "--batch-size", "2"])
    finally:
        sys.modules.pop("quad", None)
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "estimate for all 4: about" in err
    assert " m with probability" in out and "(paper)" not in out
    cert = json.loads((tmp_path / "nmpc-gap-calibration" / "certificate_np50.json").read_text())
    assert cert["family"] == "planar-quadrotor-circle" and cert["config"]["units"] == "m"
