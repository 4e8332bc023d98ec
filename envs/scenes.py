"""Scenes for ``nmpc_gap/UnicycleGrid-v0``: a custom scene distribution and a reset scene.

The environment's observation space is fixed when it is built (number of uncontrolled robots,
mask grid, position bounds), so a scene distribution is asked once for what its scenes look
like (:func:`scene_template`) and every scene an episode starts from is checked against that
(:func:`check_scene`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from nmpc_gap.arena.scene import Scene, SceneDistribution

__all__ = ["SceneTemplate", "scene_template", "check_scene"]


@dataclass(frozen=True)
class SceneTemplate:
    """What the observation space needs to know about every scene of a distribution."""

    n_others: int
    grid_shape: tuple[int, int]
    low: np.ndarray
    high: np.ndarray


def scene_template(distribution: Any) -> SceneTemplate:
    """The template of ``distribution``'s scenes.

    A :class:`SceneDistribution` states it (the paper's workspace); any other object with
    ``sample(rng) -> Scene`` is sampled once with ``numpy.random.default_rng(0)`` (its own
    generator; the environment's ``np_random`` is not touched).
    """
    if isinstance(distribution, SceneDistribution):
        probe = Scene(obstacles=(), goals=(), agent=(0.0, 0.0, 0.0),
                      grid_shape=distribution.grid_shape)
        return SceneTemplate(int(distribution.n_others), distribution.grid_shape,
                             probe.workspace_low.copy(), probe.workspace_high.copy())
    if not callable(getattr(distribution, "sample", None)):
        raise TypeError(f"scene_distribution must have a sample(rng) -> Scene method, got "
                        f"{type(distribution).__name__}")
    scene = distribution.sample(np.random.default_rng(0))
    if not isinstance(scene, Scene):
        raise TypeError(f"scene_distribution.sample(rng) must return a Scene, got "
                        f"{type(scene).__name__}")
    return SceneTemplate(len(scene.others), tuple(scene.grid_shape),
                         scene.workspace_low.copy(), scene.workspace_high.copy())


def check_scene(scene: Any, template: SceneTemplate, name: str = "options['scene']") -> Scene:
    """``scene`` (a :class:`Scene` or its ``to_dict()``) if it fits ``template``, else a
    ValueError naming what differs."""
    if isinstance(scene, Mapping):
        scene = Scene.from_dict(dict(scene))
    if not isinstance(scene, Scene):
        raise ValueError(f"{name} must be a Scene or its to_dict(), got {type(scene).__name__}")
    if tuple(scene.grid_shape) != template.grid_shape:
        raise ValueError(f"{name} has grid_shape {tuple(scene.grid_shape)}, the environment "
                         f"{template.grid_shape}")
    if len(scene.others) != template.n_others:
        raise ValueError(f"{name} has {len(scene.others)} uncontrolled robots, the "
                         f"environment's observation space n_others={template.n_others}")
    if not (np.array_equal(scene.workspace_low, template.low)
            and np.array_equal(scene.workspace_high, template.high)):
        raise ValueError(
            f"{name} has the workspace {scene.workspace_low.tolist()} .. "
            f"{scene.workspace_high.tolist()}, the environment's observation space "
            f"{template.low.tolist()} .. {template.high.tolist()}; build the environment with "
            "a scene_distribution whose scenes have this workspace"
        )
    others = np.asarray(scene.others, dtype=np.float64).reshape(-1, 3)
    if others.shape[0] and (not np.all(scene.in_workspace(others[:, :2]))
                            or np.any(scene.in_obstacle(others[:, :2]))):
        raise ValueError(f"{name} places an uncontrolled robot outside W or in an obstacle "
                         "cell")
    return scene
