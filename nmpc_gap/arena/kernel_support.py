"""Which waypoint problems the compiled (numba) kernel may run: the built-in model only.

The kernel of :mod:`nmpc_gap.arena.numba_kernels` fuses the paper's unicycle rollout, its
barrier on the grid scene and ``S``: it is an accelerated form of the preset
:class:`~nmpc_gap.arena.waypoint.WaypointProblem` and nothing else. A subclass overriding a
method it replaces (:data:`KERNEL_METHODS`) or a scene it cannot represent runs the numpy path.
"""

from __future__ import annotations

import functools

from nmpc_gap.arena.scene import Scene
from nmpc_gap.arena.unicycle import ROBOT_RADIUS

__all__ = ["KERNEL_METHODS", "kernel_unsupported"]

KERNEL_METHODS = ("rollout", "feasible", "cost")
"""The :class:`~nmpc_gap.arena.waypoint.WaypointProblem` methods the numba kernel replaces."""


@functools.cache
def _overridden(cls: type, base: type) -> tuple[str, ...]:
    return tuple(f"{cls.__name__}.{name} overridden" for name in KERNEL_METHODS
                 if getattr(cls, name) is not getattr(base, name))


def kernel_unsupported(cls: type, base: type, scene: Scene) -> list[str]:
    """What the compiled kernel of the problem class ``base`` cannot represent in a ``cls``
    problem on ``scene`` (empty: the built-in model): an overridden :data:`KERNEL_METHODS`
    method, a scene of a subclass of :class:`Scene`, or one that is not a grid scene with the
    default radii (the kernel knows the paper's workspace, obstacle cells and barrier only)."""
    if cls is base and type(scene) is Scene and scene.is_grid and (
            scene.agent_radius == ROBOT_RADIUS and scene.other_radii in ((), (ROBOT_RADIUS,))):
        return []  # the common case, in a few attribute look-ups
    parts = list(_overridden(cls, base))
    if type(scene) is not Scene:
        parts.append(f"a scene of type {type(scene).__name__}")
    elif not (scene.is_grid and scene.has_default_radii):
        parts.append("a general scene geometry (workspace, shapes or radii)")
    return parts
