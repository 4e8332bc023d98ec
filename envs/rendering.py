"""Frames of the robot arena for the environment's ``render()``: arrays and a window.

The drawing itself is :func:`nmpc_gap.arena.drawing.draw_arena` (with the robot's trail of past
positions) under a legend strip (:func:`~nmpc_gap.arena.drawing.legend_handles`, entries for what
the frame shows); here it is put on a canvas:

- :class:`ArenaRenderer` owns a standalone :class:`matplotlib.figure.Figure` on a
  ``FigureCanvasAgg`` and turns frames into ``uint8`` arrays of shape ``(height, width, 3)``;
- :func:`render_arena` is the one-shot functional form of :class:`ArenaRenderer`;
- :class:`HumanWindow` is the only place that imports :mod:`matplotlib.pyplot`, and only when a
  frame is shown: a window needs a GUI backend. With a non-interactive backend (``Agg`` on a
  headless machine, ``MPLBACKEND=Agg`` in CI) it silently shows nothing.

Nothing here needs Gymnasium; matplotlib is imported inside the functions, so importing this
module (or :mod:`nmpc_gap.envs`) does not import matplotlib.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nmpc_gap.arena.drawing import COST_CMAP, draw_arena, legend_handles
from nmpc_gap.arena.scene import Scene

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "ArenaRenderer",
    "render_arena",
    "HumanWindow",
]


LEGEND_HEIGHT = 0.09
"""Share of the frame's height under the arena that holds the legend (two rows)."""


def _legend(figure: Figure, others: ArrayLike | None, waypoints: ArrayLike | None,
            chosen: ArrayLike | None, trail: ArrayLike | None, fontsize: float) -> None:
    """Replace the figure's legend by one for what this frame shows."""
    from matplotlib import colormaps

    for old in list(figure.legends):
        old.remove()
    handles = legend_handles(others=others is not None and np.size(others) > 0,
                             trail=trail is not None, samples=waypoints is not None,
                             chosen=chosen is not None,
                             cost_color=colormaps[COST_CMAP](0.5))
    figure.legend(handles=handles, loc="lower center", ncol=(len(handles) + 1) // 2,
                  fontsize=fontsize, frameon=False, borderaxespad=0.2, columnspacing=1.0,
                  handletextpad=0.4, labelspacing=0.2)


class ArenaRenderer:
    """Renders arena frames to ``uint8`` RGB arrays with a standalone Agg figure (no pyplot).

    The figure is created once and reused, so rendering many frames (a GIF) is cheap.

    Args:
        width: frame width in pixels.
        height: frame height in pixels.
        dpi: figure resolution (changes line widths / font sizes relative to the frame).
        legend: draw a legend strip under the arena (:data:`LEGEND_HEIGHT` of the frame).
    """

    def __init__(self, width: int = 640, height: int = 480, dpi: int = 100,
                 legend: bool = True) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        if int(width) <= 0 or int(height) <= 0:
            raise ValueError(f"width and height must be positive, got {width} x {height}")
        self.width = int(width)
        self.height = int(height)
        self.figure: Figure = Figure(figsize=(self.width / dpi, self.height / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.figure)
        self.legend = bool(legend)
        bottom = LEGEND_HEIGHT if self.legend else 0.0
        self.ax: Axes = self.figure.add_axes((0.0, bottom, 1.0, 1.0 - bottom))

    def render(self, scene: Scene, agent: ArrayLike, others: ArrayLike | None,
               waypoints: ArrayLike | None = None, costs: ArrayLike | None = None,
               chosen: ArrayLike | None = None, **kwargs: Any) -> NDArray[np.uint8]:
        """Draw one frame (arguments as :func:`draw_arena`, e.g. ``trail=`` past positions) and
        return it as ``(H, W, 3)`` uint8."""
        self.ax.clear()
        draw_arena(self.ax, scene, agent, others, waypoints, costs, chosen, **kwargs)
        self.ax.set_axis_off()
        if self.legend:
            _legend(self.figure, others, waypoints, chosen, kwargs.get("trail"),
                    fontsize=7 * min(1.0, self.height / 480))
        self.canvas.draw()
        rgba = np.asarray(self.canvas.buffer_rgba())
        return np.array(rgba[: self.height, : self.width, :3], dtype=np.uint8, copy=True)


def render_arena(scene: Scene, agent: ArrayLike, others: ArrayLike | None,
                 waypoints: ArrayLike | None = None, costs: ArrayLike | None = None,
                 chosen: ArrayLike | None = None, *, width: int = 640, height: int = 480,
                 legend: bool = True, **kwargs: Any) -> NDArray[np.uint8]:
    """One frame as a ``(height, width, 3)`` uint8 array (a throw-away :class:`ArenaRenderer`)."""
    return ArenaRenderer(width, height, legend=legend).render(scene, agent, others, waypoints,
                                                              costs, chosen, **kwargs)


_NON_INTERACTIVE = ("agg", "cairo", "pdf", "pgf", "ps", "svg", "template")


def _interactive_backend() -> bool:
    """Whether the current matplotlib backend can open windows."""
    import matplotlib

    backend = str(matplotlib.get_backend()).lower()
    non_interactive: Sequence[str] = _NON_INTERACTIVE
    try:  # matplotlib >= 3.9
        from matplotlib.backends import BackendFilter, backend_registry

        non_interactive = backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE)
    except ImportError:  # pragma: no cover - older matplotlib
        pass
    return backend not in {name.lower() for name in non_interactive}


class HumanWindow:
    """A pyplot window showing arena frames (render mode ``"human"``).

    This is the only user of :mod:`matplotlib.pyplot` in the package; it is imported on the first
    :meth:`show`. With a non-interactive backend nothing is shown and nothing is warned, so code
    written for ``render_mode="human"`` also runs headless.

    Args:
        fps: frames per second; each :meth:`show` pauses ``1 / fps`` seconds.
    """

    def __init__(self, fps: float = 30.0) -> None:
        self.fps = float(fps)
        self._figure: Figure | None = None
        self._ax: Axes | None = None

    def show(self, scene: Scene, agent: ArrayLike, others: ArrayLike | None,
             waypoints: ArrayLike | None = None, costs: ArrayLike | None = None,
             chosen: ArrayLike | None = None, **kwargs: Any) -> None:
        """Draw the frame (arguments as :func:`draw_arena`) into the window and let it refresh."""
        import matplotlib.pyplot as plt

        if not _interactive_backend():
            return
        if self._figure is None or not plt.fignum_exists(self._figure.number):
            self._figure, self._ax = plt.subplots(figsize=(6.4, 4.8))
            self._figure.subplots_adjust(0, LEGEND_HEIGHT, 1, 1)
            plt.show(block=False)
        assert self._ax is not None
        self._ax.clear()
        draw_arena(self._ax, scene, agent, others, waypoints, costs, chosen, **kwargs)
        self._ax.set_axis_off()
        _legend(self._figure, others, waypoints, chosen, kwargs.get("trail"), fontsize=7)
        self._figure.canvas.draw_idle()
        plt.pause(1.0 / self.fps)

    def close(self) -> None:
        """Close the window (safe to call repeatedly)."""
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
        self._figure = None
        self._ax = None
