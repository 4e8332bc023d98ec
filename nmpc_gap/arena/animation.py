"""Animated GIFs of closed-loop episodes (:func:`save_episode_gif`) and single frames.

Each frame shows the arena (obstacle and goal cells) with metre ticks on the cell edges (the 0.4
m columns and 0.48 m rows of the 5 x 8 grid), the controlled robot with its heading, the
waypoint annulus around it (two dashed circles), the path driven so far (solid; revealed as it
is driven, nothing of the future is drawn), the start, the uncontrolled robots with their paths
so far (thin, in their colour), the step's sampled waypoints coloured by their cost ``S(w)``
(feasible ones; one colour-bar range for the whole episode, from every step's feasible costs),
infeasible samples as grey crosses and the chosen waypoint (magenta star). The figure title
names the episode, its seed and how it ended; the axes title gives the step, time, distance to
the goal, "FALLBACK" on fallback steps and, when the controller carried a calibration
certificate, its gap bound. On the final frame a marker shows where the goal was reached or the
collision happened (the legend names the step), and that frame is held longer.

:func:`choose_episode` is the default choice of ``nmpc-gap simulate --gif``: the longest
successful episode, or the first failed one when none succeeded.

The figure is a standalone :class:`matplotlib.figure.Figure` on an Agg canvas (no ``pyplot``);
frames are drawn with :func:`nmpc_gap.arena.drawing.draw_arena`, rendered once each and written
with Pillow. matplotlib and Pillow are imported inside the functions.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nmpc_gap.arena.drawing import (
    AGENT_COLOR,
    ANNULUS_COLOR,
    CHOSEN_COLOR,
    COST_CMAP,
    GOAL_COLOR,
    INFEASIBLE_COLOR,
    OBSTACLE_COLOR,
    OTHER_COLOR,
    PATH_COLOR,
    draw_cells,
    draw_state,
    legend_handles,
    metre_axes,
)
from nmpc_gap.arena.episodes import EpisodeRecording, EpisodeResult

__all__ = ["save_episode_gif", "draw_episode_frame", "frame_indices", "choose_episode",
           "cost_range", "cell_ticks"]

_GOAL_MARK = "#0b6e0b"
_COLLISION_MARK = "#ffd700"
_DRAWING_COLORS = (AGENT_COLOR, ANNULUS_COLOR, CHOSEN_COLOR, GOAL_COLOR, INFEASIBLE_COLOR,
                   OBSTACLE_COLOR, OTHER_COLOR, PATH_COLOR, _GOAL_MARK, _COLLISION_MARK)
_OTHER_TRAIL_WIDTH = 1.3
_OUTCOMES = {"goal": "goal reached", "obstacle": "collision with an obstacle",
             "workspace": "left the workspace", "agent": "collision with another robot",
             "truncated": "time limit reached"}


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


def choose_episode(results: Sequence[EpisodeResult]) -> tuple[int, str]:
    """The episode to animate by default, and why: ``(index, reason)``.

    The longest successful episode (ties: the lowest index); when none succeeded, the first
    failed one. ``index`` is :attr:`EpisodeResult.index` (the position in ``results`` when it is
    None).
    """
    if len(results) == 0:
        raise ValueError("results must contain at least one episode, got none")

    def index(k: int) -> int:
        return int(results[k].index) if results[k].index is not None else k

    wins = [k for k, r in enumerate(results) if r.success]
    if wins:
        k = max(wins, key=lambda j: (results[j].steps, -index(j)))
        return index(k), (f"the longest successful episode ({results[k].steps} steps, of "
                          f"{len(wins)} successful)")
    k = min(range(len(results)), key=index)
    r = results[k]
    return index(k), (f"no episode succeeded; the first failed one "
                      f"({_OUTCOMES.get(str(r.termination), str(r.termination))} at step "
                      f"{r.steps})")


def cost_range(rec: EpisodeRecording) -> tuple[float, float]:
    """The colour-bar range of an episode: min and max of every step's feasible costs."""
    costs = np.asarray(rec.costs, dtype=float)
    good = costs[np.isfinite(costs) & (costs < rec.infeasible_cost)]
    if good.size == 0:
        return 0.0, 1.0
    lo, hi = float(good.min()), float(good.max())
    return lo, (hi if hi > lo else lo + 1e-3)


@dataclass(frozen=True)
class _Episode:
    """A recording with what the titles say about it."""

    rec: EpisodeRecording
    index: int | None
    seed: Any
    termination: str | None


def _episode(episode: EpisodeResult | EpisodeRecording, index: int | None, seed: Any,
             termination: str | None) -> _Episode:
    if isinstance(episode, EpisodeRecording):
        return _Episode(episode, index, seed, termination)
    if isinstance(episode, EpisodeResult):
        if episode.recording is None:
            raise ValueError("the episode was run without recording; use "
                             "run_episode(..., record=True)")
        return _Episode(episode.recording, episode.index if index is None else index, seed,
                        episode.termination if termination is None else termination)
    raise TypeError(f"episode must be an EpisodeResult or EpisodeRecording, got "
                    f"{type(episode).__name__}")


def _event_style(termination: str | None) -> dict[str, Any] | None:
    """Marker of the episode's end at the final frame (None: nothing happened)."""
    if termination == "goal":
        return {"marker": "o", "ms": 24, "mfc": "none", "mec": _GOAL_MARK, "mew": 3.0}
    if termination in ("obstacle", "workspace", "agent"):
        return {"marker": "X", "ms": 20, "mfc": _COLLISION_MARK, "mec": "black", "mew": 1.2}
    return None


def _suptitle(ep: _Episode) -> str:
    rec = ep.rec
    name = "episode" if ep.index is None else f"episode {ep.index}"
    if ep.seed is not None:
        name += f" (seed {ep.seed})"
    outcome = _OUTCOMES.get(str(ep.termination), "ended")
    return f"{name}: {outcome} at step {rec.n_steps} (t = {rec.n_steps * rec.dt:.2f} s)"


def _certificate_line(rec: EpisodeRecording) -> str:
    """The axes title's second line: the certified per-step gap (empty without a certificate)."""
    if rec.gap_bound is None:
        return ""
    line = f"\ncertified per-step gap <= {rec.gap_bound:.3g} m"
    if rec.epsilon is not None and rec.confidence is not None:
        line += f" w.p. >= {1 - rec.epsilon:.3g} (confidence {rec.confidence:.3g})"
    return line


def _figure(ep: _Episode, figsize: tuple[float, float], dpi: float) -> tuple[Any, Any, Any]:
    """A standalone Agg figure: the arena axes, the episode's colour bar, legend and title."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.07, 0.175, 0.70, 0.70))
    cax = fig.add_axes((0.80, 0.22, 0.022, 0.61))
    norm = Normalize(*cost_range(ep.rec))
    mappable = ScalarMappable(norm=norm, cmap=COST_CMAP)
    colorbar = fig.colorbar(mappable, cax=cax)
    colorbar.set_label("cost S(w) of feasible samples [m]\n(one range for the episode)",
                       fontsize=8)
    colorbar.ax.tick_params(labelsize=7)
    has_others = ep.rec.others.shape[1] > 0
    handles = legend_handles(others=has_others, trail=True,
                             annulus=ep.rec.annulus is not None, samples=True, chosen=True,
                             cost_color=mappable.cmap(0.5))
    if has_others:
        after_path = 1 + [h.get_label() for h in handles].index("path driven")
        handles.insert(after_path, Line2D([], [], color=OTHER_COLOR, lw=_OTHER_TRAIL_WIDTH,
                                          label="other robots' paths"))
    handles.insert(1, Line2D([], [], marker="o", ls="none", mfc="white", mec=AGENT_COLOR,
                             mew=1.5, ms=7, label="start"))
    event = _event_style(ep.termination)
    if event is not None:
        handles.append(Line2D([], [], ls="none", label=f"{_OUTCOMES[str(ep.termination)]} "
                              f"(step {ep.rec.n_steps})", **{**event, "ms": 10}))
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=7, frameon=False,
               bbox_to_anchor=(0.45, 0.0), columnspacing=1.2, handletextpad=0.4)
    fig.suptitle(_suptitle(ep), fontsize=10, y=0.99)
    return fig, ax, norm


def cell_ticks(ax: Any, scene: Any) -> None:
    """Ticks on the cell edges of ``scene``: every column (0.4 m) on x, every row (0.48 m) on
    y, from the workspace's lower corner, labelled in metres."""
    low, high = np.asarray(scene.workspace_low, float), np.asarray(scene.workspace_high, float)
    for axis, lo, hi, size in zip((ax.xaxis, ax.yaxis), low, high, scene.cell_size,
                                  strict=True):
        n = int(round((hi - lo) / size))
        ticks = np.round(lo + size * np.arange(n + 1), 6)
        axis.set_ticks(ticks, labels=[f"{t:g}" for t in ticks])


def _draw_background(ax: Any, ep: _Episode) -> None:
    """What every frame shares: cells, metre ticks on the cell edges and the start (nothing of
    the path: it is revealed as it is driven)."""
    rec = ep.rec
    draw_cells(ax, rec.scene)
    metre_axes(ax)
    cell_ticks(ax, rec.scene)
    ax.plot(rec.agent[0, 0], rec.agent[0, 1], marker="o", ms=7, mfc="white", mec=AGENT_COLOR,
            mew=1.5, zorder=3.56)


def _draw_frame(ax: Any, norm: Any, ep: _Episode, k: int, cert_line: str) -> list[Any]:
    """Frame ``k`` over the background: the robots, the path so far, step ``k``'s samples and
    annulus, the end marker and the axes title; returns the artists added."""
    rec = ep.rec
    step = k < rec.n_steps
    points = costs = chosen = None
    if step:
        points, costs, chosen = rec.waypoints[k], rec.costs[k].astype(float), rec.chosen[k]
    added = draw_state(ax, rec.agent[k], rec.others[k], points, costs, chosen,
                       infeasible_cost=rec.infeasible_cost, norm=norm,
                       trail=rec.agent[: k + 1, :2], annulus=rec.annulus if step else None)
    for j in range(rec.others.shape[1]):  # every other robot's path so far
        added += ax.plot(rec.others[: k + 1, j, 0], rec.others[: k + 1, j, 1],
                         color=OTHER_COLOR, lw=_OTHER_TRAIL_WIDTH, zorder=3.55,
                         solid_capstyle="round")
    event = _event_style(ep.termination)
    status = ""
    if step and rec.fallback[k]:
        status = "   FALLBACK (no feasible waypoint)"
    elif not step:
        status = "   " + _OUTCOMES.get(str(ep.termination), "end").upper()
        if event is not None:
            added += ax.plot(rec.agent[k, 0], rec.agent[k, 1], ls="none", zorder=8, **event)
    ax.set_title(f"step {k}/{rec.n_steps}   t = {k * rec.dt:5.2f} s   "
                 f"S = {rec.distance[k]:.2f} m{status}{cert_line}", fontsize=9)
    return added


def _palette(background: Any) -> Any:
    """A 256-colour palette image: the drawing's colours exactly (robots, cells, path, annulus,
    samples, 32 steps of the cost colour map), the rest from the background by median cut."""
    from matplotlib import colormaps
    from matplotlib.colors import to_rgb
    from PIL import Image

    exact = [to_rgb(c) for c in (*_DRAWING_COLORS, "black", "white", "#c8c8c8")]
    exact += [tuple(c[:3]) for c in colormaps[COST_CMAP](np.linspace(0.0, 1.0, 32))]
    rest = background.quantize(256 - len(exact), method=Image.Quantize.MEDIANCUT)
    colours = [round(255 * v) for c in exact for v in c]
    colours += rest.getpalette()[: 3 * (256 - len(exact))]
    palette = Image.new("P", (1, 1))
    palette.putpalette(colours + [0] * (768 - len(colours)))
    return palette


def _rgb_image(canvas: Any) -> Any:
    """The canvas as a Pillow RGB image."""
    from PIL import Image

    return Image.fromarray(np.ascontiguousarray(np.asarray(canvas.buffer_rgba())[..., :3]))


def draw_episode_frame(
    episode: EpisodeResult | EpisodeRecording,
    k: int | None = None,
    *,
    seed: Any = None,
    index: int | None = None,
    termination: str | None = None,
    dpi: float = 100,
    figsize: tuple[float, float] = (8.0, 6.0),
) -> Any:
    """Frame ``k`` (default: the final frame) of the episode's GIF as a standalone figure.

    Arguments as for :func:`save_episode_gif`; returns the :class:`~matplotlib.figure.Figure`
    (``fig.savefig("frame.png")``).
    """
    ep = _episode(episode, index, seed, termination)
    k = ep.rec.n_steps if k is None else int(k)
    if not 0 <= k <= ep.rec.n_steps:
        raise ValueError(f"k must be a frame in [0, {ep.rec.n_steps}], got {k}")
    fig, ax, norm = _figure(ep, figsize, dpi)
    _draw_background(ax, ep)
    _draw_frame(ax, norm, ep, k, _certificate_line(ep.rec))
    return fig


def save_episode_gif(
    episode: EpisodeResult | EpisodeRecording,
    path: str | os.PathLike[str],
    *,
    fps: float | None = None,
    every: int = 3,
    max_frames: int = 300,
    dpi: float = 80,
    figsize: tuple[float, float] = (8.0, 6.0),
    seed: Any = None,
    index: int | None = None,
    termination: str | None = None,
    hold: float = 1.5,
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
        Figure resolution and size in inches (default 640 x 480 pixels).
    seed, index, termination
        For the title: the root seed of the run, the episode index (default: the result's) and
        how it ended (default: the result's ``termination``; ``"goal"``, ``"obstacle"``,
        ``"workspace"`` and ``"agent"`` get a marker on the final frame).
    hold : float
        Seconds the final frame is shown.
    """
    from PIL import Image

    ep = _episode(episode, index, seed, termination)
    rec = ep.rec
    frames = frame_indices(rec.n_steps, every, max_frames)
    stride = int(frames[1] - frames[0]) if frames.size > 1 else 1
    if fps is None:
        fps = float(np.clip(1.0 / (stride * rec.dt), 2.0, 30.0))
    if not (isinstance(fps, int | float) and math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be finite and > 0, got {fps!r}")
    if not (isinstance(hold, int | float) and math.isfinite(hold) and hold >= 0):
        raise ValueError(f"hold must be finite and >= 0, got {hold!r}")
    fig, ax, norm = _figure(ep, figsize, dpi)
    cert_line = _certificate_line(rec)
    # blitting: the background (cells, ticks, legend, colour bar, figure title) is rendered
    # once; each frame restores it and draws only its own artists and the axes title
    _draw_background(ax, ep)
    ax.set_title("")
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    # one palette for every frame, from the background (its colour bar and legend hold every
    # colour a frame uses): no flicker between frames, and mapping to it is fast
    palette = _palette(_rgb_image(canvas))
    images = []
    for k in frames:
        canvas.restore_region(background)
        added = _draw_frame(ax, norm, ep, int(k), cert_line)
        for artist in sorted(added, key=lambda a: a.get_zorder()):
            ax.draw_artist(artist)
        ax.draw_artist(ax.title)
        images.append(_rgb_image(canvas).quantize(palette=palette, dither=Image.Dither.NONE))
        for artist in added:
            artist.remove()
    target = os.fspath(path)
    parent = os.path.dirname(target)
    if parent:
        os.makedirs(parent, exist_ok=True)
    durations = [round(1000.0 / fps)] * len(images)
    durations[-1] = max(durations[-1], round(1000.0 * hold))
    images[0].save(target, format="GIF", save_all=True, append_images=images[1:],
                   duration=durations, loop=0)
    return int(frames.size)
