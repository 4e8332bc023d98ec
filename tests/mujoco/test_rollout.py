"""MujocoRollout against a plain mj_step loop, and SamplingMPC(rollout=...)."""

from __future__ import annotations

import pickle
import subprocess
import sys

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from nmpc_gap import SamplingMPC, control_sequence_space  # noqa: E402
from nmpc_gap.mujoco import FULLPHYSICS, MujocoRollout, arm_xml  # noqa: E402
from nmpc_gap.mujoco.arm import fingertip  # noqa: E402

# a box on a plane pushed by two slide motors: contacts, friction and a constraint solver, so
# the comparison covers MuJoCo's warmstart handling too
CONTACT_XML = """
<mujoco>
  <option timestep="0.005"/>
  <worldbody>
    <geom type="plane" size="2 2 .1"/>
    <body pos="0 0 .1">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="z" type="slide" axis="0 0 1"/>
      <geom type="box" size=".1 .1 .1" mass="1"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="x" ctrlrange="-5 5"/>
    <motor joint="y" ctrlrange="-5 5"/>
  </actuator>
  <sensor><jointpos joint="x"/><jointvel joint="y"/></sensor>
</mujoco>
"""


def mj_step_loop(model, x0, Z, k=1):
    """The reference: mj_resetData, mj_setState, then one mj_step per control (held k)."""
    nu = model.nu
    n, H = Z.shape[0], Z.shape[1] // nu
    nstate = mujoco.mj_stateSize(model, FULLPHYSICS)
    out = np.empty((n, H + 1, nstate))
    d = mujoco.MjData(model)
    for i in range(n):
        mujoco.mj_resetData(model, d)
        mujoco.mj_setState(model, d, x0, FULLPHYSICS)
        out[i, 0] = x0
        for j in range(H):
            d.ctrl[:] = Z[i, j * nu:(j + 1) * nu]
            for _ in range(k):
                mujoco.mj_step(model, d)
            mujoco.mj_getState(model, d, out[i, j + 1], FULLPHYSICS)
    return out


@pytest.mark.parametrize("xml", [CONTACT_XML, arm_xml()], ids=["contact", "arm"])
@pytest.mark.parametrize("k", [1, 3])
def test_equals_an_mj_step_loop(xml, k):
    r = MujocoRollout(xml, nthread=2, steps_per_control=k)
    d = mujoco.MjData(r.model)
    d.qvel[:2] = [0.3, -0.2]
    for _ in range(7):  # a state with time, velocity and (for the box) contact
        mujoco.mj_step(r.model, d)
    x0 = r.initial_state(d)
    Z = np.random.default_rng(0).uniform(-1, 1, (13, 6 * r.nu))
    traj = r(x0, Z)
    ref = mj_step_loop(r.model, x0, Z, k)
    assert traj.shape == (13, 7, r.nstate)
    assert np.array_equal(traj[:, 0], np.broadcast_to(x0, (13, r.nstate)))
    # same arithmetic in the same order, so equal up to rounding; 1e-9 is the contract
    assert np.abs(traj - ref).max() <= 1e-9
    assert r(x0, Z).tobytes() == traj.tobytes()  # reused data and pool: same again
    assert np.abs(r(x0, Z[:5]) - ref[:5]).max() <= 1e-9


def test_step_and_sensors_and_bounds():
    r = MujocoRollout(arm_xml(), nthread=2)
    assert isinstance(r.model, mujoco.MjModel)
    x0 = r.initial_state()
    x0[r.slices["qpos"]] = [0.4, -1.1]
    Z = np.random.default_rng(1).uniform(-1, 1, (9, 4 * r.nu))
    traj = r(x0, Z)
    # the framepos sensor of step j was computed at x_j: the forward kinematics of its qpos
    assert r.sensordata.shape == (9, 4, 3)
    assert np.abs(r.sensordata[:, :, :2] - fingertip(traj[:, :-1])).max() < 1e-9
    nxt = r.step(np.repeat(x0[None], 9, axis=0), Z[:, :2])
    assert np.abs(nxt - traj[:, 1]).max() <= 1e-12
    low, high = r.control_bounds()
    assert np.array_equal(low, [-1, -1]) and np.array_equal(high, [1, 1])
    with pytest.raises(ValueError, match=r"x0 must be a full physics state of shape \(5,\)"):
        r(x0[:3], Z)
    with pytest.raises(ValueError, match="nu = 2"):
        r(x0, Z[:, :5])
    with pytest.raises(ValueError, match="nthread"):
        MujocoRollout(arm_xml(), nthread=-1)
    with pytest.raises(ValueError, match="no file"):
        MujocoRollout("no/such/model.xml")
    with pytest.raises(TypeError, match="cannot be pickled"):
        pickle.dumps(r)
    r.close()
    with pytest.raises(RuntimeError, match="closed"):
        r(x0, Z)


def test_sampling_mpc_takes_a_whole_horizon_rollout():
    r = MujocoRollout(CONTACT_XML, nthread=2)
    x0 = r.initial_state()
    H = 10

    def cost(traj, Z):  # push the box to x = 0.2 (sensors: the jointpos of x)
        assert r.sensordata.shape == (Z.shape[0], H, 2)
        return np.abs(traj[:, -1, r.slices["qpos"]][:, 0] - 0.2)

    def stay_left(traj, Z):
        return 0.5 - traj[:, 1:, r.slices["qpos"].start]

    mpc = SamplingMPC(rollout=r, cost=cost, space=control_sequence_space(*r.control_bounds(), H),
                      horizon=H, constraints=[stay_left], rng=0, n_samples=64)
    sol = mpc.solve(x0)
    assert sol.feasible and sol.control.shape == (2,)
    # the default space is the model's actuator_ctrlrange
    dflt = SamplingMPC(rollout=r, cost=cost, horizon=H, rng=0, n_samples=64)
    box = dflt.problem(x0).space
    assert np.array_equal(box.low, np.full(2 * H, -5.0)) and box.dim == 2 * H
    assert np.array_equal(dflt.solve(x0).decision, SamplingMPC(
        rollout=r, cost=cost, space=box, horizon=H, rng=0, n_samples=64).solve(x0).decision)
    with pytest.raises(TypeError, match="exactly one of dynamics"):
        SamplingMPC(lambda X, U: X, cost, box, horizon=H, rollout=r)
    with pytest.raises(TypeError, match="no policy"):
        SamplingMPC(rollout=r, cost=cost, horizon=H, policy=lambda X, Z, j: Z)
    with pytest.raises(ValueError, match=r"rollout must return an array of shape \(64, 11, "):
        SamplingMPC(rollout=lambda x0, Z: np.zeros((len(Z), H, x0.size)), cost=cost,
                    space=box, horizon=H, n_samples=64).solve(x0)
    with pytest.raises(TypeError, match="space is required"):
        SamplingMPC(rollout=lambda x0, Z: None, cost=cost, horizon=H)


def test_import_nmpc_gap_does_not_import_mujoco():
    code = ("import sys, nmpc_gap, nmpc_gap.mpc, nmpc_gap.families; "
            "print('mujoco' in sys.modules, 'nmpc_gap.mujoco' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "False"]


_SHARED: list = []


def _in_child(x0, Z):
    return _SHARED[0](x0, Z)


def test_a_forked_child_starts_its_own_pool():
    import multiprocessing as mp

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("no fork start method here")
    r = MujocoRollout(arm_xml(), nthread=2)
    x0 = r.initial_state()
    Z = np.random.default_rng(2).uniform(-1, 1, (40, 8))
    want = r(x0, Z)  # the parent's pool has run; the child inherits r by fork, no pickling
    _SHARED[:] = [r]
    with mp.get_context("fork").Pool(1) as pool:
        got = pool.apply_async(_in_child, (x0, Z)).get(timeout=60)
    assert np.abs(got - want).max() <= 1e-12
