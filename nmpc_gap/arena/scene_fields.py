"""Validation of :class:`~nmpc_gap.arena.scene.Scene`'s fields and the barrier's radius term.

Each ``check_*`` returns the normalised value or raises naming the field (and the value).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from dataclasses import asdict
from typing import Any, ClassVar

import numpy as np

from nmpc_gap.arena import geometry
from nmpc_gap.arena.geometry import Rectangle, Shape, as_shape
from nmpc_gap.arena.grid import WORKSPACE_HIGH, WORKSPACE_LOW
from nmpc_gap.arena.unicycle import COLLISION_DISTANCE, ROBOT_RADIUS, TWO_PI, wrap_angle
from nmpc_gap.certify._validation import check_nonnegative_float

__all__ = [
    "check_pose",
    "check_workspace",
    "check_shapes",
    "check_radii",
    "check_general",
    "frozen_array",
    "reachable_cells",
    "goal_connected",
    "radius_excess",
    "geometry_dict",
    "geometry_kwargs",
    "distribution_dict",
]


def check_pose(
    name: str, value: Any, lo: np.ndarray = WORKSPACE_LOW, hi: np.ndarray = WORKSPACE_HIGH
) -> tuple[float, float, float]:
    if type(value) is tuple and len(value) == 3 and all(type(v) is float for v in value):
        x, y, th = value  # the common case: skip the type checks below
        if all(math.isfinite(v) for v in value) and lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]:
            th %= TWO_PI  # wrap_angle on one float: numpy's mod is Python's float %
            return x, y, 0.0 if th >= TWO_PI else th
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise TypeError(f"{name} must be a pose (x, y, heading), got {value!r:.80}")
    if len(value) != 3 or not all(
        isinstance(v, numbers.Real) and not isinstance(v, bool) for v in value
    ):
        raise TypeError(
            f"{name} must be a pose of three real numbers (x, y, heading), got {value!r}"
        )
    x, y, th = (float(v) for v in value)
    if not all(math.isfinite(v) for v in (x, y, th)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]):
        raise ValueError(
            f"{name} position ({x}, {y}) is outside the workspace "
            f"[{lo[0]}, {hi[0]}] x [{lo[1]}, {hi[1]}]"
        )
    return x, y, float(wrap_angle(th))


def check_workspace(value: Any) -> Rectangle | None:
    """``value`` (None, a Rectangle, its dict or a pair ``(low, high)``) as the workspace;
    the paper's ``W`` is returned as ``None``."""
    if value is None:
        return None
    if isinstance(value, dict):
        value = geometry.shape_from_dict(value)
    if not isinstance(value, Rectangle):
        if isinstance(value, Sequence) and not isinstance(value, str | bytes) and len(value) == 2:
            value = Rectangle(value[0], value[1])
        else:
            raise TypeError(f"workspace must be a Rectangle or (low, high), got {value!r:.80}")
    if value.low == tuple(WORKSPACE_LOW.tolist()) and value.high == tuple(WORKSPACE_HIGH.tolist()):
        return None
    return value


def check_shapes(
    name: str, value: Any, lo: np.ndarray, hi: np.ndarray, *, points: bool
) -> tuple[Shape, ...]:
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise TypeError(f"{name} must be a sequence of shapes, got {value!r:.80}")
    out = tuple(as_shape(f"{name}[{k}]", v, points=points) for k, v in enumerate(value))
    for k, sh in enumerate(out):
        if not geometry.overlaps(sh, lo, hi):
            raise ValueError(
                f"{name}[{k}] = {sh} lies outside the workspace "
                f"[{lo[0]}, {hi[0]}] x [{lo[1]}, {hi[1]}]"
            )
    return out


def check_radii(value: Any, m: int) -> tuple[float, ...]:
    if value is None:
        return (ROBOT_RADIUS,) * m
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise TypeError(f"other_radii must be a sequence of radii, got {value!r:.80}")
    radii = tuple(check_nonnegative_float(f"other_radii[{k}]", r) for k, r in enumerate(value))
    if len(radii) != m:
        raise ValueError(f"other_radii must have one radius per uncontrolled agent ({m}), "
                         f"got {len(radii)}")
    return radii


def radius_excess(agent_radius: float, other_radii: tuple[float, ...] | None, m: int) -> np.ndarray:
    """``(m,)``: ``r_a + r_o - 2 ROBOT_RADIUS`` per uncontrolled agent (all equal radii
    broadcast to any ``m``; otherwise ``m`` must be the scene's number of others)."""
    radii = np.array(other_radii or (ROBOT_RADIUS,), dtype=float)
    if radii.size != m:
        if radii.size and np.all(radii == radii[0]):
            radii = np.full(m, radii[0])
        else:
            raise ValueError(f"other_positions has {m} agents but the scene's other_radii has "
                             f"{radii.size} different radii")
    return agent_radius + radii - COLLISION_DISTANCE


def geometry_dict(scene: Any) -> dict[str, Any]:
    """The ``"geometry"`` entry of a general scene's ``to_dict``."""
    ws = scene.workspace
    return {
        "workspace": None if ws is None else ws.to_dict(),
        "obstacle_shapes": [s.to_dict() for s in scene.obstacle_shapes],
        "goal_shapes": [s.to_dict() for s in scene.goal_shapes],
        "agent_radius": scene.agent_radius,
        "other_radii": list(scene.other_radii or ()),
    }


def _lists(value: Any) -> Any:
    return [_lists(v) for v in value] if isinstance(value, tuple | list) else value


def distribution_dict(distribution: Any, kind: str) -> dict[str, Any]:
    """A scene distribution's ``to_dict``: ``kind`` then its fields, tuples as lists."""
    return {"kind": kind, **{k: _lists(v) for k, v in asdict(distribution).items()}}


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, tuple | list) else value


class DistributionDict:
    """``to_dict`` / ``from_dict`` of a scene distribution (a frozen dataclass whose ``KIND``
    names it in the dict): plain JSON for configuration hashes, and back."""

    KIND: ClassVar[str]

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON parameters (for configuration hashes): ``kind`` then the fields."""
        return distribution_dict(self, self.KIND)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Any:
        """The distribution of a :meth:`to_dict` (e.g. a certificate's ``scene_distribution``)."""
        return cls(**distribution_fields(data, cls.KIND))


def distribution_fields(data: Any, kind: str) -> dict[str, Any]:
    """The keyword arguments of a distribution from its ``to_dict`` (inverse of
    :func:`distribution_dict`): ``kind``, if present, must be ``kind``; lists become tuples."""
    if not isinstance(data, dict):
        raise TypeError(f"a scene distribution's dict must be a dict, got {type(data).__name__}")
    if data.get("kind", kind) != kind:
        raise ValueError(f"scene distribution kind {data.get('kind')!r} is not {kind!r}")
    return {k: _tuples(v) for k, v in data.items() if k != "kind"}


def geometry_kwargs(geo: Any) -> dict[str, Any]:
    """Scene keyword arguments from a ``"geometry"`` entry (inverse of :func:`geometry_dict`)."""
    if not isinstance(geo, dict):
        raise TypeError(f"geometry must be a dict, got {type(geo).__name__}")
    ws = geo.get("workspace")
    return {
        "workspace": None if ws is None else geometry.shape_from_dict(ws),
        "obstacle_shapes": tuple(geo.get("obstacle_shapes", ())),
        "goal_shapes": tuple(geo.get("goal_shapes", ())),
        "agent_radius": geo.get("agent_radius", ROBOT_RADIUS),
        "other_radii": geo.get("other_radii"),
    }


def check_general(scene: Any) -> None:
    """A general scene's extra rules: goals and agents outside the obstacles."""
    names = [f"goals[{k}]" for k in range(len(scene.goals))]
    names += [f"goal_shapes[{k}]" for k in range(len(scene.goal_shapes))]
    centres = np.array([geometry.centre_of(g) for g in scene.goal_regions]).reshape(-1, 2)
    inside = scene.in_obstacle(centres) if centres.size else np.zeros(0, dtype=bool)
    for name, c, bad in zip(names, centres.tolist(), inside.tolist(), strict=True):
        if bad:
            raise ValueError(f"{name} (centre {tuple(c)}) lies inside an obstacle")
    poses = np.array([scene.agent[:2], *[p[:2] for p in scene.others]]).reshape(-1, 2)
    for k, bad in enumerate(scene.in_obstacle(poses).tolist()):
        if bad:
            name = "agent" if k == 0 else f"others[{k - 1}]"
            raise ValueError(
                f"{name} starts inside an obstacle at {tuple(poses[k].tolist())}"
            )


def frozen_array(values: Any) -> np.ndarray:
    """``values`` as a read-only float array."""
    a = np.array(values, dtype=float)
    a.setflags(write=False)
    return a


def reachable_cells(passable: np.ndarray, r0: int, c0: int) -> np.ndarray:
    """Cells 4-connected to ``(r0, c0)`` within ``passable`` (empty if the start is blocked)."""
    from scipy import ndimage

    if not passable[r0, c0]:
        return np.zeros_like(passable)
    labels, _ = ndimage.label(passable)  # default structure = 4-connectivity in 2-D
    return labels == labels[r0, c0]


def goal_connected(kind: list[int], start: int, rows: int, cols: int) -> bool:
    """A 4-connected path of non-obstacle cells (``kind`` != 1, row-major) joins the flat cell
    ``start`` to a goal cell (``kind`` == 2): the component test of ``scipy.ndimage.label``'s
    default structure, as a search over the few cells."""
    seen = [False] * len(kind)
    seen[start] = True
    stack = [start]
    while stack:
        i = stack.pop()
        if kind[i] == 2:
            return True
        r, c = divmod(i, cols)
        for j, ok in ((i - cols, r > 0), (i + cols, r < rows - 1), (i - 1, c > 0),
                      (i + 1, c < cols - 1)):
            if ok and not seen[j] and kind[j] != 1:
                seen[j] = True
                stack.append(j)
    return False
