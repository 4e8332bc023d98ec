"""Whole-horizon MuJoCo rollouts for sampling MPC (constraints (a), (b), (d) of eq. NMPC-A).

:class:`MujocoRollout` wraps :class:`mujoco.rollout.Rollout` (MuJoCo's threaded C rollout): it
owns the ``MjModel``, one ``MjData`` per thread and a persistent thread pool, reused by every
call. ``rollout(x0, Z)`` rolls ``n`` control sequences from one full physics state ``x0``
(``mujoco.mj_getState(m, d, x0, mujoco.mjtState.mjSTATE_FULLPHYSICS)``) and returns the
trajectories ``(n, H + 1, nstate)`` with ``x0`` first, exactly what a plain ``mj_step`` loop
gives (each rollout starts from ``mj_resetData`` and the state, as ``mujoco.rollout`` does).

``Z`` is read as the control sequence: ``U_j = Z[:, j*nu:(j+1)*nu]``; each control is held for
``steps_per_control`` ``mj_step`` calls (default 1: one control per ``mj_step``), and ``traj``
records the state after each control's last step.
"""

from __future__ import annotations

import os
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from nmpc_gap.certify._validation import check_positive_int

__all__ = ["MujocoRollout", "load_model", "FULLPHYSICS", "state_slices"]

FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS
_INHERITED: list[Any] = []
"""Pools a forked child inherited (kept alive: destroying one would join absent threads)."""
_PARTS = ("TIME", "QPOS", "QVEL", "ACT", "HISTORY", "PLUGIN", "PLASTIC")
"""The components of ``mjSTATE_FULLPHYSICS``, in MuJoCo's (ascending bit) order."""


def load_model(model: Any) -> mujoco.MjModel:
    """``model`` as an ``MjModel``: an ``MjModel``, an XML string or a path to an XML file."""
    if isinstance(model, mujoco.MjModel):
        return model
    if isinstance(model, os.PathLike) or (isinstance(model, str) and "<mujoco" not in model):
        path = os.fspath(model)
        if not os.path.isfile(path):
            raise ValueError(f"model must be an MjModel, an XML string or an XML file path; "
                             f"{path!r} is no file")
        return mujoco.MjModel.from_xml_path(path)
    if isinstance(model, str):
        return mujoco.MjModel.from_xml_string(model)
    raise TypeError(f"model must be an MjModel, an XML string or a path, got "
                    f"{type(model).__name__}")


def state_slices(model: mujoco.MjModel) -> dict[str, slice]:
    """Where each component (``"time"``, ``"qpos"``, ``"qvel"``, ``"act"``, ...) sits in a
    full physics state of ``model``."""
    out, start = {}, 0
    for part in _PARTS:
        size = mujoco.mj_stateSize(model, getattr(mujoco.mjtState, f"mjSTATE_{part}"))
        out[part.lower()] = slice(start, start + size)
        start += size
    assert start == mujoco.mj_stateSize(model, FULLPHYSICS)
    return out


class MujocoRollout:
    """``rollout(x0, Z) -> traj``: ``n`` MuJoCo rollouts of control sequences from one state.

    Parameters
    ----------
    model : MjModel, XML string or path
        The model (``rollout.model`` is the ``MjModel``).
    nthread : int, optional
        Threads of the persistent pool (default ``os.cpu_count()``; 0 or 1: the calling thread).
    steps_per_control : int
        ``mj_step`` calls each control is held for (default 1).
    chunk_size : int, optional
        Rollouts per pool task (default MuJoCo's ``max(1, n / (10 nthread))``).

    Attributes
    ----------
    model : MjModel
    nstate, nu, nsensordata : int
    ctrl_low, ctrl_high : ndarray (nu,)
        The control bounds: ``actuator_ctrlrange`` where ``ctrllimited``, else ``-inf``/``inf``.
    slices : dict
        :func:`state_slices` of the model (``traj[..., rollout.slices["qpos"]]``).
    sensordata : ndarray (n, H, nsensordata) or None
        The sensors of the latest call: ``sensordata[:, j]`` is what MuJoCo computed during the
        ``j``-th control's last step (at the state before it, with that control). A cost called
        on that call's ``traj`` (as :class:`~nmpc_gap.SamplingMPC` does) may read it.

    Examples
    --------
    >>> import mujoco, numpy as np
    >>> from nmpc_gap.mujoco import MujocoRollout
    >>> xml = ('<mujoco><worldbody><body><joint name="j" type="slide" axis="1 0 0"/>'
    ...        '<geom size=".1" mass="1"/></body></worldbody>'
    ...        '<actuator><motor joint="j" ctrlrange="-1 1"/></actuator></mujoco>')
    >>> r = MujocoRollout(xml, nthread=2)
    >>> traj = r(r.initial_state(), np.ones((4, 3)))
    >>> traj.shape == (4, 4, r.nstate)
    True
    """

    def __init__(self, model: Any, *, nthread: int | None = None, steps_per_control: int = 1,
                 chunk_size: int | None = None) -> None:
        self.model = load_model(model)
        if nthread is None:
            nthread = os.cpu_count() or 1
        if isinstance(nthread, bool) or not isinstance(nthread, (int, np.integer)) or nthread < 0:
            raise ValueError(f"nthread must be a non-negative int, got {nthread!r}")
        self.nthread = int(nthread)
        self.steps_per_control = check_positive_int("steps_per_control", steps_per_control)
        self.chunk_size = None if chunk_size is None else check_positive_int("chunk_size",
                                                                             chunk_size)
        m = self.model
        self.nstate = mujoco.mj_stateSize(m, FULLPHYSICS)
        self.nu, self.nsensordata = m.nu, m.nsensordata
        if self.nu == 0:
            raise ValueError("model has no actuators (nu = 0): nothing to control")
        limited = m.actuator_ctrllimited.astype(bool)
        self.ctrl_low = np.where(limited, m.actuator_ctrlrange[:, 0], -np.inf)
        self.ctrl_high = np.where(limited, m.actuator_ctrlrange[:, 1], np.inf)
        self.slices = state_slices(m)
        self._pool_threads = self.nthread if self.nthread > 1 else 0
        self._pool: mj_rollout.Rollout | None = None
        self._start()
        self.sensordata: np.ndarray | None = None

    def _start(self) -> None:
        """One MjData per thread and the pool, owned by this process (a forked child, whose
        copy of the pool has no threads, starts its own on its first call)."""
        self._data = [mujoco.MjData(self.model) for _ in range(max(1, self._pool_threads))]
        self._pool = mj_rollout.Rollout(nthread=self._pool_threads)
        self._pid = os.getpid()

    # ------------------------------------------------------------------ state
    def initial_state(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """The full physics state of ``data`` (default: the model's reset state), (nstate,)."""
        if data is None:
            data = mujoco.MjData(self.model)
        x = np.empty(self.nstate)
        mujoco.mj_getState(self.model, data, x, FULLPHYSICS)
        return x

    def part(self, traj: np.ndarray, name: str) -> np.ndarray:
        """``traj[..., slices[name]]``, e.g. ``part(traj, "qpos")``."""
        return traj[..., self.slices[name]]

    def control_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` (nu,): the model's ``actuator_ctrlrange``; an error if unbounded."""
        if not (np.all(np.isfinite(self.ctrl_low)) and np.all(np.isfinite(self.ctrl_high))):
            raise ValueError("the model's actuators are not all ctrllimited: give the space "
                             "(control_sequence_space(low, high, horizon)) explicitly")
        return self.ctrl_low.copy(), self.ctrl_high.copy()

    # ---------------------------------------------------------------- rollout
    def _run(self, X0: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States and sensors ``(n, nstep, .)`` after each ``mj_step`` of controls ``U``
        (n, nstep, nu) from states ``X0`` (n, nstate)."""
        if self._pool is None:
            raise RuntimeError("MujocoRollout was closed")
        if self._pid != os.getpid():
            _INHERITED.append(self._pool)  # its threads are the parent's: never shut it down
            self._start()
        n, nstep = U.shape[0], U.shape[1]
        state = np.empty((n, nstep, self.nstate))
        sensors = np.empty((n, nstep, self.nsensordata))
        self._pool.rollout([self.model] * n, self._data, np.ascontiguousarray(X0),
                           np.ascontiguousarray(U), skip_checks=True, nstep=nstep,
                           state=state, sensordata=sensors, chunk_size=self.chunk_size,
                           control_spec=mujoco.mjtState.mjSTATE_CTRL.value)
        return state, sensors

    def _controls(self, Z: Any, n_expected: int | None = None) -> np.ndarray:
        z = np.asarray(Z, dtype=float)
        if z.ndim != 2 or z.shape[1] == 0 or z.shape[1] % self.nu:
            raise ValueError(f"Z must be control sequences of shape (n, H * nu) with nu = "
                             f"{self.nu}, got shape {z.shape}")
        if n_expected is not None and z.shape[0] != n_expected:
            raise ValueError(f"U must have {n_expected} rows (one per state), got {z.shape[0]}")
        if not np.all(np.isfinite(z)):
            raise ValueError("Z must be finite")
        U = z.reshape(z.shape[0], -1, self.nu)
        k = self.steps_per_control
        return np.repeat(U, k, axis=1) if k > 1 else U

    def __call__(self, x0: Any, Z: Any) -> np.ndarray:
        """Trajectories ``x_0 .. x_H`` (n, H + 1, nstate) of control sequences ``Z``
        (n, H * nu) from the full physics state ``x0`` (nstate,)."""
        x = np.asarray(x0, dtype=float)
        if x.shape != (self.nstate,):
            raise ValueError(f"x0 must be a full physics state of shape ({self.nstate},) "
                             f"(mj_getState with mjSTATE_FULLPHYSICS), got shape {x.shape}")
        U = self._controls(Z)
        n, k = U.shape[0], self.steps_per_control
        state, sensors = self._run(np.broadcast_to(x, (n, self.nstate)), U)
        traj = np.empty((n, U.shape[1] // k + 1, self.nstate))
        traj[:, 0] = x
        traj[:, 1:] = state[:, k - 1 :: k]
        self.sensordata = sensors[:, k - 1 :: k]
        return traj

    def step(self, X: Any, U: Any) -> np.ndarray:
        """One control (``steps_per_control`` ``mj_step`` calls) from each of ``n`` states:
        ``X`` (n, nstate), ``U`` (n, nu) -> ``X_next`` (n, nstate); the one-step ``dynamics``."""
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.nstate:
            raise ValueError(f"X must be states of shape (n, {self.nstate}), got {X.shape}")
        Uk = self._controls(U, X.shape[0])
        state, _ = self._run(X, Uk)
        return state[:, -1]

    def close(self) -> None:
        """Shut the thread pool down (later calls raise)."""
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __getstate__(self) -> dict[str, Any]:
        raise TypeError("a MujocoRollout holds a thread pool and cannot be pickled; pickle what "
                        "builds it (the XML and settings)")

    def __repr__(self) -> str:
        return (f"MujocoRollout(nu={self.nu}, nstate={self.nstate}, nthread={self.nthread}, "
                f"steps_per_control={self.steps_per_control})")
