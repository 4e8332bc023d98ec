"""The closed loop in MuJoCo itself: ``mj_step`` at the model's timestep, the controller at its
own rate (one solve per ``steps_per_control`` steps), and a GIF by ``mujoco.Renderer``.

:func:`run_closed_loop` places the scenario's obstacle and target (mocap bodies) in the
simulation's ``MjData`` (the planner's rollouts never see the obstacle: its constraint keeps
the arm clear), then alternates ``controller.solve(state)`` and ``steps_per_control``
``mj_step`` calls, recording every step's contacts (``data.ncon``). Success: the fingertip
within ``tolerance`` of the target with no contact on the way.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from nmpc_gap.mujoco.rollout import FULLPHYSICS

__all__ = ["ClosedLoopResult", "place_scene", "run_closed_loop", "render_gif", "gl_available"]


@dataclass
class ClosedLoopResult:
    """One episode: per control step the state, the control, the fingertip distance to the
    target and the solve time; the largest contact count of any ``mj_step``."""

    states: list[np.ndarray] = field(default_factory=list)
    controls: list[np.ndarray] = field(default_factory=list)
    distances: list[float] = field(default_factory=list)
    solve_seconds: list[float] = field(default_factory=list)
    max_contacts: int = 0
    reached: bool = False
    frames_qpos: list[np.ndarray] = field(default_factory=list)

    @property
    def success(self) -> bool:
        """Reached the target and never touched anything."""
        return self.reached and self.max_contacts == 0

    @property
    def task_cost(self) -> float:
        """Mean fingertip distance to the target over the episode's control steps (m)."""
        return float(np.mean(self.distances)) if self.distances else float("nan")


def place_scene(model: mujoco.MjModel, data: mujoco.MjData, x0: np.ndarray,
                params: dict[str, Any]) -> None:
    """Set ``data`` to state ``x0`` with the obstacle and target mocap bodies at ``params``."""
    mujoco.mj_resetData(model, data)
    mujoco.mj_setState(model, data, np.asarray(x0, dtype=float), FULLPHYSICS)
    for name in ("obstacle", "target"):
        mocap = model.body(name).mocapid[0]
        data.mocap_pos[mocap] = [*params[name], 0.0]
    mujoco.mj_forward(model, data)


def run_closed_loop(solve: Any, model: mujoco.MjModel, x0: np.ndarray, params: dict[str, Any],
                    *, steps_per_control: int, max_controls: int = 100, tolerance: float = 0.03,
                    record_frames: bool = False) -> ClosedLoopResult:
    """Drive the arm with ``solve(state, params) -> control`` until the fingertip is within
    ``tolerance`` of ``params["target"]`` (or ``max_controls`` solves)."""
    data = mujoco.MjData(model)
    place_scene(model, data, x0, params)
    tip = model.site("tip").id
    res = ClosedLoopResult()
    x = np.empty(mujoco.mj_stateSize(model, FULLPHYSICS))
    for _ in range(max_controls):
        mujoco.mj_getState(model, data, x, FULLPHYSICS)
        t0 = time.perf_counter()
        u = np.asarray(solve(x.copy(), params), dtype=float)
        res.solve_seconds.append(time.perf_counter() - t0)
        res.states.append(x.copy())
        res.controls.append(u)
        data.ctrl[:] = u
        for _ in range(steps_per_control):
            mujoco.mj_step(model, data)
            res.max_contacts = max(res.max_contacts, int(data.ncon))
            if record_frames:
                res.frames_qpos.append(data.qpos.copy())
        d = float(np.linalg.norm(data.site_xpos[tip, :2] - params["target"]))
        res.distances.append(d)
        if d <= tolerance:
            res.reached = True
            break
    return res


def gl_available() -> tuple[bool, str]:
    """Whether ``mujoco.Renderer`` can open a GL context here, and why not."""
    try:
        r = mujoco.Renderer(mujoco.MjModel.from_xml_string(
            "<mujoco><worldbody><geom size='.1'/></worldbody></mujoco>"), 16, 16)
        r.close()
        return True, f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '(default)')}"
    except Exception as exc:  # noqa: BLE001 - any GL failure means: no GIF here
        return False, f"no GL context (MUJOCO_GL={os.environ.get('MUJOCO_GL', '(default)')}): " \
                      f"{type(exc).__name__}: {exc}"


def render_gif(model: mujoco.MjModel, x0: np.ndarray, params: dict[str, Any],
               frames_qpos: list[np.ndarray], path: str | os.PathLike[str], *,
               every: int = 3, size: int = 240, fps: int = 33) -> Path:
    """Render ``frames_qpos`` (every ``every``-th) from above with ``mujoco.Renderer`` into a
    GIF at ``path`` (Pillow)."""
    import copy

    from PIL import Image

    model = copy.copy(model)  # drawn larger and brighter in the picture only
    target = model.geom("target").id
    model.geom_size[target, 0] = 0.03
    model.geom_rgba[target] = [0.1, 0.9, 0.2, 1.0]
    data = mujoco.MjData(model)
    place_scene(model, data, x0, params)
    cam = mujoco.MjvCamera()
    cam.lookat[:] = [0.0, 0.0, 0.0]
    cam.distance, cam.elevation, cam.azimuth = 1.45, -90.0, 90.0
    images = []
    with mujoco.Renderer(model, size, size) as renderer:
        for q in frames_qpos[::every]:
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam)
            images.append(Image.fromarray(renderer.render()))
    out = Path(path)
    images[0].save(out, save_all=True, append_images=images[1:], duration=int(1000 / fps),
                   loop=0)
    return out
