"""Animated GIFs of closed-loop episodes (:func:`save_episode_gif`).

Each frame shows the arena (obstacle and goal cells), the controlled robot with its heading and
the path driven so far, the uncontrolled robots, the step's sampled waypoints coloured by their
cost ``S(w)`` (feasible ones; the colour bar is rescaled to each frame's range so the
gradient inside the 0.2 m annulus is visible), infeasible samples as grey crosses, and the chosen
waypoint (magenta star). The title gives the step, time, distance to the goal, "FALLBACK" on
fallback steps and, when the controller carried a calibration certificate, its gap bound.

The figure is a standalone :class:`matplotlib.figure.Figure` on an Agg canvas (no ``pyplot``), the
frames are drawn with :func:`nmpc_gap.arena.drawing.draw_arena` and written by matplotlib's
:class:`~matplotlib.animation.PillowWriter` (its ``saving`` / ``grab_frame`` loop, which renders
each frame once; ``FuncAnimation.save`` would render it twice on a non-interactive canvas).
matplotlib is imported inside the function.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from nmpc_gap.arena.drawing import (
    AGENT_COLOR,
    CHOSEN_COLOR,
    COST_CMAP,
    GOAL_COLOR,
    INFEASIBLE_COLOR,
    OBSTACLE_COLOR,
    OTHER_COLOR,
    draw_arena,
)
from nmpc_gap.arena.episodes import EpisodeRecording, EpisodeResult

__all__ = ["save_episode_gif", "frame_indices"]


def frame_indices(n_steps: int, every: int = 3, max_frames: int = 300) -> np.ndarray:
    """Frames to draw for an episode of ``n_steps`` steps (frames ``0..n_steps``).

    Every ``every``-th frame, with ``every`` increased until at most ``max_frames`` frames are
    left; the final frame (the end state) is always included.
    """
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise ValueError(f"every must be a positive integer, got {every!r}")
    if isinstance(max_frames, bool) or not isinstance(max_frames, int) or max_frames < 2:
        raise ValueError(f"max_frames must be an integer >= 2, got {max_frames!r}")
    last = int(n_steps)
    step = max(every, math.ceil(last / (max_frames - 1))) if last > 0 else 1
    idx = np.arange(0, last + 1, step)
    if idx[-1] != last:
        idx = np.append(idx, last)
    return idx


def _recording(episode: EpisodeResult | EpisodeRecording) -> EpisodeRecording:
    if isinstance(episode, EpisodeRecording):
        return episode
    if isinstance(episode, EpisodeResult):
        if episode.recording is None:
            raise ValueError("the episode was run without recording; use "
                             "run_episode(..., record=True)")
        return episode.recording
    raise TypeError(f"episode must be an EpisodeResult or EpisodeRecording, got "
                    f"{type(episode).__name__}")


def _legend_handles(cost_color: Any) -> list[Any]:
    """Legend entries of the GIF (robots, cells, samples, chosen waypoint)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    def marker(shape: str, label: str, **style: Any) -> Any:
        return Line2D([], [], marker=shape, ls="none", label=label, **style)

    return [
        marker("o", "robot", mfc=AGENT_COLOR, mec="black", ms=8),
        marker("o", "other robots", mfc=OTHER_COLOR, mec="black", ms=8),
        Patch(facecolor=OBSTACLE_COLOR, label="obstacle"),
        Patch(facecolor=GOAL_COLOR, label="goal"),
        marker("o", "feasible sample", color=cost_color, ms=4),
        marker("x", "infeasible sample", color=INFEASIBLE_COLOR, ms=5),
        marker("*", "chosen waypoint", mfc=CHOSEN_COLOR, mec="black", ms=11),
    ]


def _figure(figsize: tuple[float, float], dpi: int) -> tuple[Any, Any, Any]:
    """A standalone Agg figure: the arena axes, a cost colour bar and the legend."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.01, 0.13, 0.84, 0.77))
    cax = fig.add_axes((0.87, 0.2, 0.025, 0.62))
    mappable = ScalarMappable(norm=Normalize(0.0, 1.0), cmap=COST_CMAP)
    colorbar = fig.colorbar(mappable, cax=cax)
    colorbar.set_label("S(w) of feasible samples [m]", fontsize=8)
    colorbar.ax.tick_params(labelsize=7)
    fig.legend(handles=_legend_handles(mappable.cmap(0.5)), loc="lower center", ncol=4,
               fontsize=7, frameon=False)
    return fig, ax, mappable


def _certificate_line(rec: EpisodeRecording) -> str:
    """The title's second line: the certified per-step gap (empty without a certificate)."""
    if rec.gap_bound is None:
        return ""
    line = f"\ncertified per-step gap <= {rec.gap_bound:.3g} m"
    if rec.epsilon is not None and rec.confidence is not None:
        line += f" w.p. >= {1 - rec.epsilon:.3g} (confidence {rec.confidence:.3g})"
    return line


def _draw_frame(ax: Any, mappable: Any, rec: EpisodeRecording, k: int, cert_line: str) -> None:
    """Frame ``k``: the arena, the path so far, step ``k``'s samples (colour bar rescaled to
    their feasible costs) and the title."""
    ax.clear()
    step = k < rec.n_steps
    points = costs = chosen = None
    if step:
        points, costs, chosen = rec.waypoints[k], rec.costs[k].astype(float), rec.chosen[k]
        good = costs[np.isfinite(costs) & (costs < rec.infeasible_cost)]
        if good.size:
            lo, hi = float(np.min(good)), float(np.max(good))
            mappable.set_clim(lo, hi if hi > lo else lo + 1e-3)
    draw_arena(ax, rec.scene, rec.agent[k], rec.others[k], points, costs, chosen,
               infeasible_cost=rec.infeasible_cost, norm=mappable.norm)
    ax.plot(rec.agent[: k + 1, 0], rec.agent[: k + 1, 1], color=AGENT_COLOR, lw=1.0,
            alpha=0.6, zorder=3.5)
    ax.set_axis_off()
    status = ""
    if step and rec.fallback[k]:
        status = "   FALLBACK (stop and turn)"
    elif not step:
        status = "   (end)"
    ax.set_title(f"step {k}/{rec.n_steps}   t = {k * rec.dt:5.2f} s   "
                 f"S = {rec.distance[k]:.2f} m{status}{cert_line}", fontsize=9)


def save_episode_gif(
    episode: EpisodeResult | EpisodeRecording,
    path: str | os.PathLike[str],
    *,
    fps: float | None = None,
    every: int = 3,
    max_frames: int = 300,
    dpi: int = 80,
    figsize: tuple[float, float] = (7.2, 5.2),
) -> int:
    """Write an animated GIF of a recorded episode; returns the number of frames.

    Parameters
    ----------
    episode : EpisodeResult or EpisodeRecording
        From :func:`nmpc_gap.envs.simulation.run_episode` with ``record=True``.
    path : path-like
        Output file (``.gif``); parent directories are created.
    fps : float, optional
        Frames per second; default: real time (``1 / (every * dt)``, clipped to [2, 30]).
    every : int
        Draw every ``every``-th step (increased automatically to respect ``max_frames``).
    max_frames : int
        Upper bound on the number of frames (keeps the GIF small).
    dpi, figsize
        Figure resolution and size in inches (default 576 x 416 pixels).
    """
    from matplotlib.animation import PillowWriter

    rec = _recording(episode)
    frames = frame_indices(rec.n_steps, every, max_frames)
    stride = int(frames[1] - frames[0]) if frames.size > 1 else 1
    if fps is None:
        fps = float(np.clip(1.0 / (stride * rec.dt), 2.0, 30.0))
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be finite and > 0, got {fps!r}")
    fig, ax, mappable = _figure(figsize, dpi)
    cert_line = _certificate_line(rec)
    target = os.fspath(path)
    parent = os.path.dirname(target)
    if parent:
        os.makedirs(parent, exist_ok=True)
    # The writer's own frame loop: FuncAnimation.save would render every frame twice on a
    # non-interactive canvas (draw_idle after the update, then grab_frame's savefig).
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, target, dpi):
        for k in frames:
            _draw_frame(ax, mappable, rec, int(k), cert_line)
            writer.grab_frame()
    return int(frames.size)
