"""Matplotlib drawing of the robot arena: grid, cells, robots, path, annulus, sampled waypoints.

:func:`draw_arena` draws one frame onto any matplotlib ``Axes``, :func:`legend_handles` gives the
matching legend entries and :func:`metre_axes` puts metre ticks and labels on the axes; the
environment's renderer (:mod:`nmpc_gap.envs.rendering`), the episode GIF writer
(:mod:`nmpc_gap.arena.animation`) and user figures share them and the colours below. matplotlib
is imported inside the functions, so importing this module does not import it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nmpc_gap.arena.geometry import Circle, Point, Rectangle
from nmpc_gap.arena.grid import WORKSPACE_HIGH, WORKSPACE_LOW
from nmpc_gap.arena.scene import Scene
from nmpc_gap.arena.unicycle import ROBOT_RADIUS

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from matplotlib.colors import Normalize

__all__ = [
    "AGENT_COLOR",
    "OTHER_COLOR",
    "OBSTACLE_COLOR",
    "GOAL_COLOR",
    "CHOSEN_COLOR",
    "INFEASIBLE_COLOR",
    "COST_CMAP",
    "PATH_COLOR",
    "ANNULUS_COLOR",
    "draw_arena",
    "draw_cells",
    "draw_state",
    "legend_handles",
    "metre_axes",
]

AGENT_COLOR = "#1f77b4"
"""Fill colour of the controlled robot (blue)."""
OTHER_COLOR = "#d62728"
"""Fill colour of the uncontrolled robots (red)."""
OBSTACLE_COLOR = "#3c3c3c"
"""Fill colour of static-obstacle cells (dark grey)."""
GOAL_COLOR = "#5cb85c"
"""Fill colour of goal cells (green)."""
CHOSEN_COLOR = "#ff00ff"
"""Colour of the chosen waypoint (magenta star)."""
INFEASIBLE_COLOR = "#9a9a9a"
"""Colour of waypoints whose cost is at or above ``infeasible_cost`` (grey crosses)."""
COST_CMAP = "viridis"
"""Colour map of the feasible waypoints' costs (low = dark)."""
PATH_COLOR = "#ff7f0e"
"""Colour of the controlled robot's path (orange)."""
ANNULUS_COLOR = "#c51b7d"
"""Colour of the waypoint annulus' boundary circles (dark pink, dashed)."""

_PAD = np.array([0.04, 0.03])  # 4:3 like the workspace, so an equal-aspect frame has no bars


def _poses(poses: ArrayLike | None, name: str) -> NDArray[np.float64]:
    """Return ``poses`` as a float ``(m, 3)`` array (``None`` -> ``(0, 3)``)."""
    if poses is None:
        return np.zeros((0, 3))
    arr = np.asarray(poses, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must be poses (x, y, heading) of shape (3,) or (m, 3), got shape "
                         f"{np.shape(poses)}")
    return arr


def _draw_robots(ax: Axes, poses: NDArray[np.float64], color: str, zorder: float,
                 label: str | None, radii: Any = None) -> None:
    from matplotlib.patches import Circle

    size = np.broadcast_to(ROBOT_RADIUS if radii is None else np.asarray(radii, float),
                           (poses.shape[0],))
    for k, (x, y, heading) in enumerate(poses):
        r = float(size[k])
        ax.add_patch(Circle((x, y), r, facecolor=color, edgecolor="black",
                            linewidth=1.0, zorder=zorder, label=label if k == 0 else None))
        tip = np.array([x, y]) + 1.6 * r * np.array([np.cos(heading), np.sin(heading)])
        ax.plot([x, tip[0]], [y, tip[1]], color="black", linewidth=2.0, zorder=zorder + 0.1,
                solid_capstyle="round")


def draw_arena(
    ax: Axes,
    scene: Scene,
    agent: ArrayLike,
    others: ArrayLike | None,
    waypoints: ArrayLike | None = None,
    costs: ArrayLike | None = None,
    chosen: ArrayLike | None = None,
    *,
    infeasible_cost: float | None = None,
    norm: Normalize | None = None,
    text: str | None = None,
    trail: ArrayLike | None = None,
    annulus: tuple[float, float] | None = None,
) -> Axes:
    """Draw the arena of ``scene`` with the robots at the given poses onto ``ax``.

    Draws the 5 x 8 grid over the workspace W, static-obstacle cells (dark grey), goal cells
    (green), the controlled robot (blue disc of radius ``ROBOT_RADIUS`` with a heading tick), the
    uncontrolled robots (red discs with heading ticks) and, when given, the robot's path
    (orange), the waypoint annulus (dashed circles), the sampled waypoints coloured by cost
    (viridis, low = dark) and the chosen waypoint (magenta star). The axes are limited to W plus
    a small margin with equal aspect; nothing else about ``ax`` (ticks, title) is changed, and
    ``ax`` is not cleared. It is :func:`draw_cells` followed by :func:`draw_state`.

    Args:
        ax: matplotlib axes to draw on.
        scene: the :class:`~nmpc_gap.arena.scene.Scene` (its cells; its poses are not drawn).
        agent: controlled robot pose ``(x, y, heading)``.
        others: uncontrolled robot poses ``(m, 3)`` (``None`` for none).
        waypoints: sampled waypoints ``(n, 2)`` (optional).
        costs: their costs ``(n,)``; without costs the waypoints are drawn in one colour.
        chosen: the chosen waypoint ``(2,)`` (optional).
        infeasible_cost: waypoints with ``cost >= infeasible_cost`` (e.g. the MPC's penalty
            cost of 100) are drawn as grey crosses and left out of the colour scale.
        norm: the colour scale of the costs (default: their range in this frame).
        text: a short caption drawn in the top-left corner (e.g. time and distance to goal).
        trail: the controlled robot's past positions ``(n, 2)``, drawn as an orange line.
        annulus: radii ``(r_min, r_max)`` of the waypoint annulus, drawn as two dashed circles
            around the controlled robot.

    Returns:
        ``ax``.
    """
    draw_cells(ax, scene)
    draw_state(ax, agent, others, waypoints, costs, chosen, infeasible_cost=infeasible_cost,
               norm=norm, text=text, trail=trail, annulus=annulus,
               workspace=None if scene.is_grid else (scene.workspace_low, scene.workspace_high),
               radii=None if scene.has_default_radii else (scene.agent_radius,
                                                           scene.other_radii))
    return ax


def draw_cells(ax: Axes, scene: Scene) -> Axes:
    """The static part of :func:`draw_arena`: cells, grid lines, the border of W, the limits.

    A general scene draws its obstacle and goal cells, then its shapes: rectangles, circles and
    goal points (a disc of the point's tolerance with a cross at the point), over its own
    workspace."""
    from matplotlib.patches import Rectangle

    rows, cols = scene.grid_shape
    low = np.asarray(scene.workspace_low, dtype=float)
    size = np.array(scene.cell_size)
    high = low + size * np.array([cols, rows])

    for cells, color in ((scene.obstacles, OBSTACLE_COLOR), (scene.goals, GOAL_COLOR)):
        for r, c in cells:
            corner = low + size * np.array([c, r])
            ax.add_patch(Rectangle(tuple(corner), size[0], size[1], facecolor=color,
                                   edgecolor="none", zorder=1))
    _draw_shapes(ax, scene.obstacle_shapes, OBSTACLE_COLOR)
    _draw_shapes(ax, scene.goal_shapes, GOAL_COLOR)
    ax.vlines(low[0] + size[0] * np.arange(1, cols), low[1], high[1], colors="#c8c8c8",
              linewidth=0.8, zorder=2)
    ax.hlines(low[1] + size[1] * np.arange(1, rows), low[0], high[0], colors="#c8c8c8",
              linewidth=0.8, zorder=2)
    ax.add_patch(Rectangle(tuple(low), *(high - low), facecolor="none", edgecolor="black",
                           linewidth=1.5, zorder=2.5))
    ax.set_xlim(low[0] - _PAD[0], high[0] + _PAD[0])
    ax.set_ylim(low[1] - _PAD[1], high[1] + _PAD[1])
    ax.set_aspect("equal")
    return ax


def _draw_shapes(ax: Axes, shapes: Any, color: str) -> None:
    """Patches for the :mod:`~nmpc_gap.arena.geometry` shapes (under the grid lines)."""
    from matplotlib.patches import Circle as CirclePatch
    from matplotlib.patches import Rectangle as RectanglePatch

    for shape in shapes:
        if isinstance(shape, Rectangle):
            (x0, y0), (x1, y1) = shape.low, shape.high
            ax.add_patch(RectanglePatch((x0, y0), x1 - x0, y1 - y0, facecolor=color,
                                        edgecolor="none", zorder=1))
        elif isinstance(shape, Circle):
            ax.add_patch(CirclePatch(shape.centre, shape.radius, facecolor=color,
                                     edgecolor="none", zorder=1))
        elif isinstance(shape, Point):
            ax.add_patch(CirclePatch(shape.position, shape.tolerance, facecolor=color,
                                     edgecolor="black", linewidth=0.6, zorder=1))
            ax.plot(*shape.position, marker="x", color="black", ms=5, zorder=1.5)


def draw_state(
    ax: Axes,
    agent: ArrayLike,
    others: ArrayLike | None,
    waypoints: ArrayLike | None = None,
    costs: ArrayLike | None = None,
    chosen: ArrayLike | None = None,
    *,
    infeasible_cost: float | None = None,
    norm: Normalize | None = None,
    text: str | None = None,
    trail: ArrayLike | None = None,
    annulus: tuple[float, float] | None = None,
    workspace: tuple[ArrayLike, ArrayLike] | None = None,
    radii: tuple[float, ArrayLike] | None = None,
) -> list[Artist]:
    """The moving part of :func:`draw_arena` (same arguments); returns the artists it added,
    so that a caller can redraw or remove just these (as the episode GIF writer does).
    ``workspace``: ``(low, high)`` corners for the caption's place (default ``W``);
    ``radii``: ``(agent radius, others' radii)`` of the discs (default ``ROBOT_RADIUS``)."""
    pose = _poses(agent, "agent")[:1]
    other_poses = _poses(others, "others")
    before = set(ax.get_children())
    if waypoints is not None:
        points = np.asarray(waypoints, dtype=float).reshape(-1, 2)
        if costs is None:
            ax.scatter(points[:, 0], points[:, 1], s=6, color="#7f7f7f", zorder=3, linewidths=0)
        else:
            values = np.asarray(costs, dtype=float).reshape(-1)
            if values.shape[0] != points.shape[0]:
                raise ValueError(f"costs must have one entry per waypoint ({points.shape[0]}), "
                                 f"got {values.shape[0]}")
            bad = ~np.isfinite(values)
            if infeasible_cost is not None:
                bad |= values >= infeasible_cost
            if np.any(bad):
                ax.scatter(points[bad, 0], points[bad, 1], s=8, marker="x", linewidths=0.6,
                           color=INFEASIBLE_COLOR, zorder=3)
            if np.any(~bad):
                ax.scatter(points[~bad, 0], points[~bad, 1], s=8, c=values[~bad],
                           cmap=COST_CMAP, norm=norm, zorder=3.1, linewidths=0)

    if trail is not None:
        path = np.asarray(trail, dtype=float).reshape(-1, 2)
        ax.plot(path[:, 0], path[:, 1], color=PATH_COLOR, lw=2.0, zorder=3.6,
                solid_capstyle="round", solid_joinstyle="round")
    if annulus is not None:
        from matplotlib.patches import Circle

        for radius in annulus:
            ax.add_patch(Circle(tuple(pose[0, :2]), float(radius), facecolor="none",
                                edgecolor=ANNULUS_COLOR, linestyle=(0, (4, 2)),
                                linewidth=1.5, zorder=3.7))
    _draw_robots(ax, other_poses, OTHER_COLOR, zorder=4, label="others",
                 radii=None if radii is None or len(other_poses) != len(radii[1]) else radii[1])
    _draw_robots(ax, pose, AGENT_COLOR, zorder=5, label="agent",
                 radii=None if radii is None else radii[0])

    if chosen is not None:
        point = np.asarray(chosen, dtype=float).reshape(2)
        ax.scatter([point[0]], [point[1]], s=140, marker="*", color=CHOSEN_COLOR,
                   edgecolors="black", linewidths=0.6, zorder=6)

    if text:
        low, high = (np.asarray(WORKSPACE_LOW, float), np.asarray(WORKSPACE_HIGH, float)) \
            if workspace is None else (np.asarray(workspace[0], float),
                                       np.asarray(workspace[1], float))
        ax.text(low[0] + 0.03, high[1] - 0.03, text, ha="left", va="top", fontsize=9, zorder=7,
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none", "pad": 2})
    return [a for a in ax.get_children() if a not in before]


def legend_handles(*, others: bool = True, trail: bool = False, annulus: bool = False,
                   samples: bool = False, chosen: bool = False,
                   cost_color: Any = None) -> list[Any]:
    """Legend entries for what :func:`draw_arena` drew (robots and cells always; the path, the
    annulus, the feasible / infeasible samples and the chosen waypoint when asked)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    def marker(shape: str, label: str, **style: Any) -> Any:
        return Line2D([], [], marker=shape, ls="none", label=label, **style)

    handles = [marker("o", "robot", mfc=AGENT_COLOR, mec="black", ms=8)]
    if others:
        handles.append(marker("o", "other robots", mfc=OTHER_COLOR, mec="black", ms=8))
    handles += [Patch(facecolor=OBSTACLE_COLOR, label="obstacle"),
                Patch(facecolor=GOAL_COLOR, label="goal")]
    if trail:
        handles.append(Line2D([], [], color=PATH_COLOR, lw=2.0, label="path driven"))
    if annulus:
        handles.append(Line2D([], [], color=ANNULUS_COLOR, lw=1.5, ls=(0, (4, 2)),
                              label="waypoint annulus"))
    if samples:
        handles += [marker("o", "feasible sample",
                           color=cost_color if cost_color is not None else "#7f7f7f", ms=4),
                    marker("x", "infeasible sample", color=INFEASIBLE_COLOR, ms=5)]
    if chosen:
        handles.append(marker("*", "chosen waypoint", mfc=CHOSEN_COLOR, mec="black", ms=11))
    return handles


def metre_axes(ax: Axes, *, step: float = 0.4, fontsize: float = 7) -> Axes:
    """Metre ticks every ``step`` over the workspace and ``x [m]`` / ``y [m]`` labels on ``ax``."""
    low, high = np.asarray(WORKSPACE_LOW, float), np.asarray(WORKSPACE_HIGH, float)
    for axis, lo, hi in ((ax.xaxis, low[0], high[0]), (ax.yaxis, low[1], high[1])):
        first = np.ceil(lo / step - 1e-9) * step
        axis.set_ticks(np.round(np.arange(first, hi + 1e-9, step), 6))
    ax.set_xlabel("x [m]", fontsize=fontsize + 1, labelpad=1)
    ax.set_ylabel("y [m]", fontsize=fontsize + 1, labelpad=1)
    ax.tick_params(labelsize=fontsize, length=2, pad=1)
    return ax
