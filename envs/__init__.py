"""Gymnasium environments of nmpc-gap (installed as ``nmpc_gap.envs``).

Importing this package registers ``nmpc_gap/UnicycleGrid-v0`` (the paper's Robotarium arena,
:class:`~nmpc_gap.envs.unicycle_grid.UnicycleGridEnv`) with Gymnasium by a string entry point, so
the import is cheap: the environment module is loaded by ``gymnasium.make`` or on first access of
:class:`UnicycleGridEnv`, and matplotlib only when a frame is rendered. Registration is
idempotent (re-importing or reloading the package neither warns nor fails)::

    import gymnasium as gym
    import nmpc_gap.envs  # noqa: F401  (registers the environment)

    env = gym.make("nmpc_gap/UnicycleGrid-v0")
    # or, without the import: gym.make("nmpc_gap.envs:nmpc_gap/UnicycleGrid-v0")

:mod:`nmpc_gap.envs.simulation` runs the percentile MPC in it (``nmpc-gap simulate``).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from gymnasium.envs.registration import register, registry

if TYPE_CHECKING:  # pragma: no cover - typing only
    from nmpc_gap.arena.drawing import draw_arena
    from nmpc_gap.envs.rendering import ArenaRenderer, render_arena
    from nmpc_gap.envs.unicycle_grid import UnicycleGridEnv

__all__ = [
    "UNICYCLE_GRID_ID",
    "UnicycleGridEnv",
    "draw_arena",
    "render_arena",
    "ArenaRenderer",
]

UNICYCLE_GRID_ID = "nmpc_gap/UnicycleGrid-v0"
"""Gymnasium id of :class:`UnicycleGridEnv`."""

if UNICYCLE_GRID_ID not in registry:
    register(
        id=UNICYCLE_GRID_ID,
        entry_point="nmpc_gap.envs.unicycle_grid:UnicycleGridEnv",
        max_episode_steps=1500,
    )

_LAZY = {
    "UnicycleGridEnv": "nmpc_gap.envs.unicycle_grid",
    "draw_arena": "nmpc_gap.arena.drawing",
    "render_arena": "nmpc_gap.envs.rendering",
    "ArenaRenderer": "nmpc_gap.envs.rendering",
}
"""Module of each name loaded on first access."""


def __getattr__(name: str) -> Any:
    """Load the environment class and the drawing helpers on first access."""
    if name in _LAZY:
        module = importlib.import_module(_LAZY[name])
        value = getattr(module, name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
