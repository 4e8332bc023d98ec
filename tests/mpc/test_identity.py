"""Fingerprints of what defines a step and a family: they change with the model, not the process."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from nmpc_gap import SamplingMPC, control_sequence_space
from nmpc_gap.families import BicycleCorridor
from nmpc_gap.families.doorway import Doorway
from nmpc_gap.mpc.identity import controller_fingerprint, family_fingerprint

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
sys.path.insert(0, str(HERE.parent / "calibration"))
from readme_family import GoalPastObstacle  # noqa: E402

DT = 0.1


def unicycle(X, U):
    """The README's unicycle."""
    th = X[:, 2]
    return X + DT * np.stack([U[:, 0] * np.cos(th), U[:, 0] * np.sin(th), U[:, 1]], axis=1)


def unicycle_slow(X, U):
    """Half the speed: another model."""
    th = X[:, 2]
    return X + DT * np.stack([0.5 * U[:, 0] * np.cos(th), U[:, 0] * np.sin(th), U[:, 1]], axis=1)


def cost(traj, Z):
    return np.linalg.norm(traj[:, 1:, :2] - 1.0, axis=2).mean(axis=1)


def clearance_factory(radius):
    def clearance(traj, Z):
        return np.linalg.norm(traj[:, 1:, :2] - 0.5, axis=2) - radius
    return clearance


def mpc(dynamics=unicycle, cost_fn=cost, radius=0.3, high=1.0, horizon=4):
    return SamplingMPC(dynamics, cost_fn, control_sequence_space([-1.0, -2.0], [high, 2.0],
                                                                 horizon),
                       horizon=horizon, constraints=[clearance_factory(radius)])


def digest(m):
    return controller_fingerprint(m)["step"]["digest"]


def test_same_definition_same_fingerprint():
    assert digest(mpc()) == digest(mpc())
    assert controller_fingerprint(mpc())["digest"] == controller_fingerprint(mpc())["digest"]


def test_changes_with_dynamics_cost_constraints_bounds_and_horizon():
    base = controller_fingerprint(mpc())["step"]
    changed = {
        "dynamics": mpc(dynamics=unicycle_slow),
        "cost": mpc(cost_fn=lambda traj, Z: cost(traj, Z) + 0.0 * Z[:, 0]),
        "constraints": mpc(radius=0.31),  # a closure's cell value
        "space": mpc(high=0.9),
        "horizon": mpc(horizon=5),
    }
    for field, m in changed.items():
        fp = controller_fingerprint(m)["step"]
        assert fp["digest"] != base["digest"], field
        assert fp[field] != base[field], field


def test_changes_with_a_global_the_model_reads(monkeypatch):
    before = digest(mpc())
    monkeypatch.setattr(sys.modules[__name__], "DT", 0.2)
    assert digest(mpc()) != before


def test_docstring_and_defaults_params():
    def cost_a(traj, Z):
        """One docstring."""
        return Z[:, 0] ** 2

    def cost_b(traj, Z):
        """Another docstring, same code."""
        return Z[:, 0] ** 2

    assert digest(mpc(cost_fn=cost_a)) == digest(mpc(cost_fn=cost_b))
    fam = BicycleCorridor()
    a = controller_fingerprint(fam.controller())
    b = controller_fingerprint(dataclasses.replace(fam, half_width=0.5).controller())
    assert a["step"]["digest"] == b["step"]["digest"] and a["params"] != b["params"]


def test_family_fingerprint_changes_with_fields_code_and_identity():
    base = family_fingerprint(Doorway())
    assert family_fingerprint(Doorway()) == base
    assert family_fingerprint(Doorway(radius=0.45))["digest"] != base["digest"]

    class WiderObstacles(GoalPastObstacle):  # same identity(), another scenario distribution
        def scenario(self, rng):
            x0, params = super().scenario(rng)
            params["obstacle"] = params["obstacle"] * 1.5
            return x0, params

    readme = family_fingerprint(GoalPastObstacle())
    wider = family_fingerprint(WiderObstacles())
    assert wider["identity"] == readme["identity"]
    assert wider["family"] != readme["family"] and wider["digest"] != readme["digest"]
    # the probe's step is the controller's step
    assert base["step"]["digest"] == controller_fingerprint(Doorway().controller())["step"][
        "digest"]


def test_equal_across_processes():
    code = textwrap.dedent("""
        import sys
        sys.path.insert(0, {calib!r})
        from nmpc_gap.families.doorway import Doorway
        from nmpc_gap.families import BicycleCorridor
        from nmpc_gap.mpc.identity import controller_fingerprint, family_fingerprint
        from readme_family import GoalPastObstacle
        print(family_fingerprint(Doorway())["digest"], family_fingerprint(GoalPastObstacle())[
            "digest"], controller_fingerprint(BicycleCorridor().controller())["digest"])
    """).format(calib=str(HERE.parent / "calibration"))
    outs = set()
    for seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             env=env, cwd=REPO, check=True).stdout.split()
        outs.add(tuple(out))
    here = (family_fingerprint(Doorway())["digest"], family_fingerprint(GoalPastObstacle())[
        "digest"], controller_fingerprint(BicycleCorridor().controller())["digest"])
    assert outs == {here}
